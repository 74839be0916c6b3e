"""Compiled nested objectives of the slider dyads (PR and RP): ``f``, its gradient and the
nearest points in one call.

``slider_exact(rp, params (4,), q (N, 4)) -> (f, grad (4,), joints (N, 2), sign (N,), D (N, 4),
sqdist (N,))`` is :meth:`solver.synthesis.task.Problem.fun_grad` of a ``planar_pr`` (``rp``
False) or ``planar_rp`` task in the refined mode, written as scalar loops for numba: the
frames ``M = G+(g) H-(h)`` and ``dM`` (:func:`solver.chains.protocol.frame_matrices` of
:class:`solver.chains.slider.family.SliderFamily`), the exact nearest points of
:mod:`solver.chains.slider.exact` and the envelope gradient ``2 sum_i r_i . dM_p d'_i``
(``d'`` holds no design parameter).

With the slide eliminated, ``f(psi) = |r|^2 - w^2 / S`` and the stationarity condition
``P(psi) = (w alpha' + S r') . (w alpha + S r)`` is a trigonometric polynomial of degree 6,
like the planar RR dyad's: its 16 samples give the degree-12 polynomial in
``t = tan((psi - SIGMA_OFFSET)/2)``, whose real roots (and numerically double ones) are
isolated by :func:`solver.chains.rotary.exact_kernels._sigma_roots`, the planar RR kernel's
root finder, instead of the reference's companion eigenvalues; a complex root's real part,
which the reference also tries, is never stationary, so the best candidate agrees to
rounding.  Each candidate is polished by the RR kernel's safeguarded Newton step
(:func:`solver.chains.rotary.exact_kernels._polish`, compiled again here with this
module's reduced ``f`` bound to it, :func:`solver.jit.jit_bound`), and the best one more.

The outer loop descends this exact objective (a function of the design alone), so the
compiled descent (:mod:`solver.descent.compiled`) and the Python driver evaluate the same
function and take the same steps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from solver.chains.kernels import DyadKernels
from solver.chains.rotary import exact_kernels
from solver.chains.rotary.exact import P_SAMPLES, POLISH_STEPS, SAMPLES
from solver.chains.rotary.exact_kernels import _COS, _Q, _SIN, DEGREE, _frames, _sigma_roots
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.jit import jit, jit_bound
from solver.shared import Array


@jit
def _line_frame(alpha: float, l: float) -> tuple[Array, Array]:
    """:func:`solver.chains.slider.family.line_frame`: ``x(l n(alpha)) z(alpha)`` (4,) and its
    derivative (2, 4) in ``(alpha, l)``."""
    c, s = np.cos(alpha / 2), np.sin(alpha / 2)
    g = np.array([-l / 2 * s, l / 2 * c, s, c])
    dg = np.zeros((2, 4))
    dg[0, 0], dg[0, 1], dg[0, 2], dg[0, 3] = -l / 4 * c, -l / 4 * s, c / 2, -s / 2
    dg[1, 0], dg[1, 1] = -s / 2, c / 2
    return g, dg


@jit
def _point_frame(x: float, y: float) -> tuple[Array, Array]:
    """The planar family's frame ``(x/2, y/2, 0, 1)`` (4,) of a point and its derivative (2, 4)."""
    dg = np.zeros((2, 4))
    dg[0, 0], dg[1, 1] = 0.5, 0.5
    return np.array([x / 2, y / 2, 0.0, 1.0]), dg


@jit
def _slider_frames(rp: bool, p: Array) -> tuple[Array, Array]:
    """``M`` (4, 4) and ``dM`` (4, 4, 4) of a PR dyad (``g`` the line frame of ``p[0:2]``,
    ``h = (p2/2, p3/2, 0, 1)``) or an RP dyad (``g = (p0/2, p1/2, 0, 1)``, ``h`` the line
    frame of ``p[2:4]`` conjugated)."""
    at_line, at_point = (2, 0) if rp else (0, 2)
    point, dpoint = _point_frame(p[at_point], p[at_point + 1])
    line, dline = _line_frame(p[at_line], p[at_line + 1])
    if rp:
        conj = np.array([-1.0, -1.0, -1.0, 1.0])
        M, dM = _frames(point, dpoint, line * conj, dline * conj, True)
    else:
        M, dM = _frames(line, dline, point, dpoint, True)
    return M, dM[:4]  # _frames' fifth row is the RR dyad's link, zero


@jit
def _columns(M: Array, kappa: float) -> Array:
    """``(ac, an, bc, bn)`` (16,): ``alpha = c ac + n an`` and ``r = c bc + n bn - q``
    (:class:`solver.chains.slider.exact._ReducedSlider`)."""
    b = np.empty(16)
    for i in range(4):
        b[i] = M[i, 0] / 2
        b[4 + i] = kappa * M[i, 1] / 2
        b[8 + i] = M[i, 3]
        b[12 + i] = M[i, 2]
    return b


@jit
def _reduced(psi: float, b: Array, q: Array, h: float, L2: float) -> tuple[float, float, float, float, float]:
    """``f``, ``f'``, ``f''``, the slide ``s*`` and ``S = |alpha|^2`` of
    :meth:`solver.chains.slider.exact._ReducedSlider.f` at one ``psi``; ``b`` from
    :func:`_columns`, ``q`` (4,) one location (``h`` and ``L2`` are the RR kernel's
    interface, unused)."""
    c, n = np.cos(psi), np.sin(psi)
    S = wr = 0.0
    alpha, dalpha, r, dr = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    for i in range(4):
        alpha[i] = c * b[i] + n * b[4 + i]
        dalpha[i] = c * b[4 + i] - n * b[i]
        r[i] = c * b[8 + i] + n * b[12 + i] - q[i]
        dr[i] = c * b[12 + i] - n * b[8 + i]
        S += alpha[i] * alpha[i]
        wr += alpha[i] * r[i]
    s = -wr / S
    f = df = F_sp = tt = eq = 0.0
    for i in range(4):
        e = s * alpha[i] + r[i]
        t = s * dalpha[i] + dr[i]
        f += e * e
        df += t * e
        F_sp += dalpha[i] * e + alpha[i] * t
        tt += t * t
        eq += (e + q[i]) * e
    F_sp *= 2
    return f, 2 * df, 2 * (tt - eq) - F_sp * F_sp / (2 * S), s, S


_polish = jit_bound(getattr(exact_kernels._polish, "py_func", exact_kernels._polish), "slider", _reduced=_reduced)
"""The RR kernel's safeguarded Newton steps on this module's :func:`_reduced`."""

_SAMPLE = float(SAMPLES[0])


@jit
def _candidates(b: Array, q: Array, out: Array) -> int:
    """Every stationary point of ``f(psi)`` at one location ``q`` (4,), written to ``out``:
    the real roots of ``P`` (module docstring); returns how many."""
    coef = np.zeros(DEGREE + 1)
    alpha, dalpha, r, dr = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    for j in range(P_SAMPLES):
        n, c = _SIN[j], _COS[j]
        S = w = 0.0
        for i in range(4):
            alpha[i] = c * b[i] + n * b[4 + i]
            dalpha[i] = c * b[4 + i] - n * b[i]
            r[i] = c * b[8 + i] + n * b[12 + i] - q[i]
            dr[i] = c * b[12 + i] - n * b[8 + i]
            S += alpha[i] * alpha[i]
            w -= alpha[i] * r[i]
        P = 0.0
        for i in range(4):
            P += (w * dalpha[i] + S * dr[i]) * (w * alpha[i] + S * r[i])
        for i in range(DEGREE + 1):
            coef[i] += P * _Q[j, i]
    k = _sigma_roots(coef, out)
    if k == 0:  # f is periodic, so P has real roots; this only guards against rounding
        out[0] = _SAMPLE
        k = 1
    return k


@jit
def slider_exact(rp: bool, params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """``(f, grad (4,), joints (N, 2), sign (N,), D (N, 4), sqdist (N,))`` of a PR dyad (joints
    ``(s, phi)``) or (``rp``) an RP dyad (joints ``(theta, s)``) at the task ``q`` (N, 4), from
    the exact nearest points (:func:`solver.chains.slider.exact.slider_nearest`)."""
    kappa = 1.0 if rp else -1.0
    M, dM = _slider_frames(rp, params)
    b = _columns(M, kappa)
    N = q.shape[0]
    joints, sign = np.empty((N, 2)), np.empty(N)
    out_D, sq = np.empty((N, 4)), np.zeros(N)
    grad = np.zeros(4)
    f = 0.0
    cand = np.empty(4 * DEGREE)  # per half: roots and double roots
    state, best_state = np.empty(5), np.empty(5)
    d, D, res = np.empty(4), np.empty(4), np.empty(4)
    for row in range(N):
        qn = q[row]
        k = _candidates(b, qn, cand)
        best, best_f, psi = 0.0, np.inf, 0.0
        # Pass k takes the best candidate one more step (candidates in one basin tie in f to
        # rounding; f' tells them apart), as the reference does.
        for i in range(k + 1):
            if i < k:
                x = cand[i]
                t = _reduced(x, b, qn, 0.0, 0.0)
                for j in range(5):
                    state[j] = t[j]
            else:
                x = best
                state[:] = best_state
            x = _polish(x, state, b, qn, 0.0, 0.0, POLISH_STEPS if i < k else 1)
            if i == k:
                psi = x
            elif i == 0 or state[0] < best_f or (np.isnan(state[0]) and not np.isnan(best_f)):
                best, best_f = x, state[0]  # np.argmin's choice: the first least, or first NaN
                best_state[:] = state
        s = state[3]
        angle = (2 * psi) % (2 * np.pi)
        if rp:
            joints[row, 0], joints[row, 1] = angle, s
        else:
            joints[row, 0], joints[row, 1] = s, angle
        c, n = np.cos(angle / 2), np.sin(angle / 2)
        d[0], d[1], d[2], d[3] = s * c / 2, kappa * s * n / 2, n, c
        dot = 0.0
        for i in range(4):
            D[i] = M[i, 0] * d[0] + M[i, 1] * d[1] + M[i, 2] * d[2] + M[i, 3] * d[3]
            dot += D[i] * qn[i]
        sg = 1.0 if dot >= 0 else -1.0
        sign[row] = sg
        for i in range(4):
            res[i] = D[i] - sg * qn[i]
            sq[row] += res[i] * res[i]
            out_D[row, i] = D[i]
        f += sq[row]
        for p in range(4):
            acc = 0.0
            for i in range(4):
                acc += res[i] * (dM[p, i, 0] * d[0] + dM[p, i, 1] * d[1] + dM[p, i, 2] * d[2] + dM[p, i, 3] * d[3])
            grad[p] += 2 * acc
    return f, grad, joints, sign, out_D, sq


@jit
def planar_pr_exact(params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """:func:`slider_exact` of a PR dyad."""
    return slider_exact(False, params, q)


@jit
def planar_rp_exact(params: Array, q: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """:func:`slider_exact` of an RP dyad."""
    return slider_exact(True, params, q)


@jit
def planar_pr_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                             best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The PR dyad's loop objective (:mod:`solver.descent.compiled`): its exact nearest points
    (no warm start)."""
    return slider_exact(False, params, q)


@jit
def planar_rp_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                             best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The RP dyad's loop objective: its exact nearest points (no warm start)."""
    return slider_exact(True, params, q)


_P4, _Q4 = np.array([0.1, 0.2, 0.3, 0.4]), np.array([[0.1, 0.2, 0.3, 0.9]])

WARM_UP = ((slider_exact, (False, _P4, _Q4)), (slider_exact, (True, _P4, _Q4)))
"""The kernels both dyads share, with tiny arguments (:mod:`solver.warmup`)."""


def _record(exact: Callable[[Array, Array], Any], loop: Callable[..., Any], name: str) -> DyadKernels:
    """A slider dyad's record: its exact objective, descended by the compiled loop too."""
    descent = descent_kernel(loop, name)
    return DyadKernels(
        exact=exact, exact_in_loop=True, descent=descent,
        warm_up=(*WARM_UP, (exact, (_P4, _Q4)), descent_warm_up(descent, _P4, _Q4, 2)),
    )


PR_KERNELS = _record(planar_pr_exact, planar_pr_loop_objective, "planar_pr")
"""The PR dyad's compiled kernels (:class:`solver.chains.kernels.DyadKernels`)."""

RP_KERNELS = _record(planar_rp_exact, planar_rp_loop_objective, "planar_rp")
"""The RP dyad's compiled kernels."""
