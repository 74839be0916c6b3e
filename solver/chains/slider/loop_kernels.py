"""Compiled kernels of the slider four-bars (``planar_rrrp``, ``planar_rrpr``): the 4R's.

A slider four-bar's closure is the 4R's ``F = d'^T K d' - c`` with the crank's ``d'``
(:mod:`solver.chains.slider.loop`): only the driven dyad's quadric ``Q = N2^T P N2``
differs, ``P`` the slide's ``e1 e3 - kappa e2 e4`` (:attr:`SliderFamily.link_P
<solver.chains.slider.family.SliderFamily.link_P>`) with ``c = 0``, and that dyad has four
parameters (its line and its pivot) and no link.  So the 4R's compiled inner problem serves
them unchanged (:class:`solver.chains.rotary.loop_kernels.RotaryLoopKernels`: the crank Newton
and circuit walk, the grid, the closure's coefficients and circuits), and so does its whole
loop objective (:func:`solver.chains.rotary.loop_objective.rotary_4r_objective`), compiled
again here with the driven dyad's matrices (``_follower``) and ``P`` (``_LINK_P``) bound to
the slider's (:func:`solver.jit.jit_bound`).  The 4R's Lagrange gradient has a slot for the
follower's link (its tenth entry, ``lam dc``): with ``dc = 0`` it is zero and dropped.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from solver.chains.planar.family import PLANAR_FAMILY
from solver.chains.rotary import loop_objective
from solver.chains.rotary.exact_kernels import _frames
from solver.chains.rotary.loop_kernels import RotaryLoopKernels
from solver.chains.slider.family import PR_FAMILY, RP_FAMILY
from solver.chains.slider.kernels import _line_frame, _point_frame
from solver.descent.compiled import descent_kernel, descent_warm_up
from solver.jit import jit, jit_bound
from solver.shared import Array

N_PARAMS = 9
"""A slider four-bar's parameters: the crank's five, the slider dyad's four."""

_CONJ = np.array([-1.0, -1.0, -1.0, 1.0])


@jit
def _pr_follower(spherical: bool, p: Array) -> tuple[Array, Array, float, float]:
    """``N2 = G+(g2*) H-(h2*)``, ``dN2`` (5, 4, 4; the fifth row zero) and ``c = dc = 0`` of a
    PR dyad ``p`` (4,): ``g2`` its world line's frame, ``h2`` its pin's
    (:meth:`ClosedChain.matrices <solver.chains.protocol.ClosedChain.matrices>`)."""
    g, dg = _line_frame(p[0], p[1])
    h, dh = _point_frame(p[2], p[3])
    N2, dN2 = _frames(g * _CONJ, dg * _CONJ, h * _CONJ, dh * _CONJ, True)
    return N2, dN2, 0.0, 0.0


@jit
def _rp_follower(spherical: bool, p: Array) -> tuple[Array, Array, float, float]:
    """:func:`_pr_follower` of an RP dyad: ``g2`` its pivot's frame, ``h2`` the conjugate of
    its moving line's frame, so ``h2*`` is that frame."""
    g, dg = _point_frame(p[0], p[1])
    h, dh = _line_frame(p[2], p[3])
    N2, dN2 = _frames(g * _CONJ, dg * _CONJ, h, dh, True)
    return N2, dN2, 0.0, 0.0


_TEMPLATE = getattr(loop_objective.rotary_4r_objective, "py_func", loop_objective.rotary_4r_objective)

_rrrp_objective = jit_bound(_TEMPLATE, "planar_rrrp", _follower=_pr_follower,
                            _LINK_P=np.ascontiguousarray(PR_FAMILY.link_P[0]))
_rrpr_objective = jit_bound(_TEMPLATE, "planar_rrpr", _follower=_rp_follower,
                            _LINK_P=np.ascontiguousarray(RP_FAMILY.link_P[0]))


@jit
def planar_rrrp_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                               best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The slider-crank's loop objective (:mod:`solver.descent.compiled`): the 4R's
    (:func:`solver.chains.rotary.loop_objective.rotary_4r_objective`) with a PR dyad driven,
    its gradient (9,)."""
    f, grad, joints, sign, D, sq = _rrrp_objective(False, params, q, warm_joints, warm_sign)
    return f, grad[:N_PARAMS].copy(), joints, sign, D, sq


@jit
def planar_rrpr_loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                               best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The inverted slider-crank's loop objective: the 4R's with an RP dyad driven."""
    f, grad, joints, sign, D, sq = _rrpr_objective(False, params, q, warm_joints, warm_sign)
    return f, grad[:N_PARAMS].copy(), joints, sign, D, sq


def slider_loop_kernels(objective: Callable[..., Any], name: str) -> RotaryLoopKernels:
    """A slider four-bar's record with its loop ``objective`` and that objective's compiled
    descent (cached as ``_descent_<name>``), both in its warm-up calls."""
    descent = descent_kernel(objective, name)
    params, q = np.linspace(0.1, 0.9, N_PARAMS), np.array([[0.1, 0.2, 0.3, 0.9, 1.0]])
    points = np.zeros((1, 2))
    warm_up = ((objective, (params, q, points, np.ones(1), points)), descent_warm_up(descent, params, q, 2))
    return RotaryLoopKernels(PLANAR_FAMILY, objective, descent, warm_up)


RRRP_KERNELS = slider_loop_kernels(planar_rrrp_loop_objective, "planar_rrrp")
"""The slider-crank's compiled kernels."""

RRPR_KERNELS = slider_loop_kernels(planar_rrpr_loop_objective, "planar_rrpr")
"""The inverted slider-crank's compiled kernels."""
