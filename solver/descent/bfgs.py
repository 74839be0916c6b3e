"""The outer problem: a variable-metric (BFGS) descent on the design parameters.

``f(r) = sum_i d_min^2(r, q_i)``.  By the envelope theorem the joints at the nearest points
are stationary, so ``grad f = sum_i 2 (D_i - s_i q_i)^T dD/dr`` at fixed joints: one
parameter Jacobian per location, no differentiation through the inner search.  The paper's
ADS used the same Davidon-Fletcher-Powell family of methods with finite differences, which
:func:`finite_difference_gradient` provides for the paper-faithful grid mode.

The method is written once, as two steps on a descent's state arrays (:func:`bfgs_begin`,
:func:`bfgs_tell`), compiled by :mod:`solver.jit`: :func:`bfgs` drives them for an objective
in Python, :func:`solver.kernels.compiled_descent` for a compiled one, with the same result.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from solver.errors import Cancelled
from solver.jit import jit
from solver.shared import Array

FunGrad = Callable[[Array], tuple[float, Array]]

GTOL = 1e-10
"""Stop when the largest gradient component falls below ``GTOL * (1 + f)``."""

FTOL = 1e-13
"""Stop when an iteration lowers f by less than ``FTOL * f`` twice in a row."""

ROUGH_BACKTRACKS = 4
ROUGH_ITERATIONS = 3
"""Give up (not converged) after ROUGH_ITERATIONS iterations in a row whose line search
backtracked more than ROUGH_BACKTRACKS times: the quadratic model keeps failing, as it does
where nearest points sit at a closed chain's dead points."""


@dataclass
class OuterResult:
    """The end of one descent.

    Attributes
    ----------
    x : ndarray, shape (n,)
    f : float
    iterations : int
    evaluations : int
        Objective (and gradient) evaluations, line searches included.
    converged : bool
        True when a gradient or progress test stopped it, False at the iteration limit.
    trace : list of float
        f at the start and after every iteration.
    """

    x: Array
    f: float
    iterations: int
    evaluations: int
    converged: bool
    trace: list[float] = field(default_factory=list)


# The state of one descent is a few arrays, so that the Python driver (:func:`bfgs`) and a
# compiled one (:func:`solver.kernels.compiled_descent`) run the same steps (:func:`bfgs_begin`,
# :func:`bfgs_tell`): one optimiser, whichever language calls the objective.
F, SLOPE, T, BACKTRACKS, STALLS, ROUGH, ITERATION, EVALUATIONS, CONVERGED, HAS_METRIC, LIMIT = range(11)
"""Slots of a descent's ``state`` array (float64, shape (11,))."""

EVALUATE, ITERATED, LAST, DONE = 0, 1, 2, 3
"""What a step asks of its driver: evaluate ``(f, grad)`` at ``trial``; an iteration was taken
(record it, and go on); an iteration was taken and the descent ends; the descent ended
without one."""


def new_state(x0: Array, f0: float, g0: Array, max_iterations: int,
              inverse_hessian: Array | None = None) -> tuple[Array, Array, Array, Array, Array, Array]:
    """A descent at ``x0`` with ``(f0, g0)`` evaluated there.

    Returns
    -------
    state : ndarray, shape (11,)
        The scalars, at the slots :data:`F` ... :data:`LIMIT`.
    x, g : ndarray, shape (n,)
        The iterate and its gradient.
    H : ndarray, shape (n, n)
        The inverse Hessian (meaningful once ``state[HAS_METRIC]`` is 1).
    d, trial : ndarray, shape (n,)
        The search direction and the point a line search tries.
    """
    x = np.array(x0, dtype=np.float64)
    n = x.size
    state = np.zeros(11)
    state[F], state[LIMIT], state[EVALUATIONS] = f0, max_iterations, 1.0
    H = np.zeros((n, n))
    if inverse_hessian is not None:
        H[:] = inverse_hessian
        state[HAS_METRIC] = 1.0
    return state, x, np.array(g0, dtype=np.float64), H, np.zeros(n), x.copy()


@jit
def _steepest(x: Array, g: Array, d: Array) -> float:
    """``d = -g`` scaled to a move of about 1% of the parameters' scale; the slope ``g.d``."""
    scale = 0.01 * (1.0 + np.abs(x).max()) / np.abs(g).max()
    slope = 0.0
    for i in range(x.size):
        d[i] = -g[i] * scale
        slope += g[i] * d[i]
    return slope


@jit
def bfgs_begin(state: Array, x: Array, g: Array, H: Array, d: Array, trial: Array) -> int:
    """Begin an iteration: test convergence, choose the direction, and set the first trial.

    Returns :data:`EVALUATE` (evaluate at ``trial``, then :func:`bfgs_tell`) or :data:`DONE`.
    The direction is ``-H g``, or the scaled steepest descent before the first update and
    wherever ``-H g`` is no descent direction (the metric is then dropped).
    """
    if state[ITERATION] >= state[LIMIT]:
        return DONE
    state[ITERATION] += 1
    f = state[F]
    if not np.isfinite(f) or np.abs(g).max() <= GTOL * (1 + abs(f)):
        state[CONVERGED] = 1.0 if np.isfinite(f) else 0.0
        state[ITERATION] -= 1
        return DONE
    slope = 0.0
    if state[HAS_METRIC] == 0:
        slope = _steepest(x, g, d)
    else:
        n = x.size
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += H[i, j] * g[j]
            d[i] = -acc
            slope += g[i] * d[i]
        if slope >= 0:  # lost the descent direction: restart from steepest descent
            state[HAS_METRIC] = 0.0
            slope = _steepest(x, g, d)
    state[SLOPE], state[T], state[BACKTRACKS] = slope, 1.0, 0.0
    for i in range(x.size):
        trial[i] = x[i] + d[i]
    return EVALUATE


@jit
def bfgs_tell(state: Array, x: Array, g: Array, H: Array, d: Array, trial: Array,
              f_new: float, g_new: Array) -> int:
    """Take ``(f_new, g_new)`` at ``trial``: backtrack, or end the iteration.

    The line search accepts the sufficient decrease ``f_new <= f + 1e-4 t slope``; otherwise
    ``t`` goes to the minimum of the quadratic through ``f``, the slope and ``f_new``, kept
    within ``[t/10, t/2]`` (``t/10`` where ``f_new`` is not finite), down to ``t = 1e-12``.
    An accepted step takes the BFGS update of the inverse Hessian,
    ``H+ = (I - rho s y^T) H (I - rho y s^T) + rho s s^T`` with ``rho = 1 / y^T s``, skipped
    when the curvature ``y^T s`` is not positive; before the first update ``H`` starts as
    ``(s^T y / y^T y) I`` (Nocedal and Wright, eq. 6.20).

    Returns :data:`EVALUATE` (a shorter trial), :data:`ITERATED`, :data:`LAST` (progress
    stalled twice, or the line search kept failing) or :data:`DONE` (no descent at all).
    """
    state[EVALUATIONS] += 1
    f, slope, t = state[F], state[SLOPE], state[T]
    n = x.size
    finite = np.isfinite(f_new)
    if not (finite and f_new <= f + 1e-4 * t * slope) and t >= 1e-12:
        if finite:
            t_q = -slope * t * t / (2 * (f_new - f - slope * t))
            t = min(max(t_q, t / 10), t / 2)
        else:
            t /= 10
        state[T] = t
        state[BACKTRACKS] += 1
        for i in range(n):
            trial[i] = x[i] + t * d[i]
        return EVALUATE
    if not (finite and f_new <= f):
        state[CONVERGED] = 1.0  # no descent along a descent direction: at the floor of precision
        state[ITERATION] -= 1
        return DONE
    s = trial - x
    y = g_new - g
    sy = 0.0
    for i in range(n):
        sy += s[i] * y[i]
    if sy > 1e-300:
        if state[HAS_METRIC] == 0:
            yy = 0.0
            for i in range(n):
                yy += y[i] * y[i]
            H[:] = 0.0
            for i in range(n):
                H[i, i] = sy / yy
            state[HAS_METRIC] = 1.0
        rho = 1.0 / sy
        Hy = np.zeros(n)
        yHy = 0.0
        for i in range(n):
            for j in range(n):
                Hy[i] += H[i, j] * y[j]
            yHy += y[i] * Hy[i]
        c = rho * rho * yHy + rho
        for i in range(n):  # the update as one rank-2 sum: s (c s - rho Hy)^T - rho Hy s^T
            for j in range(n):
                H[i, j] = H[i, j] + s[i] * (c * s[j] - rho * Hy[j]) - rho * Hy[i] * s[j]
    decrease = f - f_new
    x[:] = trial
    g[:] = g_new
    state[F] = f_new
    state[ROUGH] = state[ROUGH] + 1 if state[BACKTRACKS] > ROUGH_BACKTRACKS else 0.0
    state[STALLS] = state[STALLS] + 1 if decrease <= FTOL * abs(f_new) else 0.0
    if state[STALLS] >= 2:
        state[CONVERGED] = 1.0
        return LAST
    if state[ROUGH] >= ROUGH_ITERATIONS:
        return LAST  # the model keeps failing: a kinked objective, not worth more evaluations
    return ITERATED


def result(state: Array, x: Array, trace: list[float]) -> OuterResult:
    """The :class:`OuterResult` of a descent's final state."""
    return OuterResult(x.copy(), float(state[F]), int(state[ITERATION]), int(state[EVALUATIONS]),
                       bool(state[CONVERGED]), trace)


def bfgs(
    fun_grad: FunGrad,
    x0: Array,
    max_iterations: int = 200,
    callback: Callable[[int, float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    inverse_hessian: Array | None = None,
    runaway: Callable[[Array], bool] | None = None,
    runaway_bound: float = 0.0,
) -> OuterResult:
    """Minimise with BFGS updates of the inverse Hessian and a backtracking line search.

    The steps are :func:`bfgs_begin` and :func:`bfgs_tell`; this is their driver for an
    objective written in Python.

    Parameters
    ----------
    fun_grad : callable
        ``x (n,) -> (f, grad (n,))``; f may be ``inf`` where the design is infeasible, which
        the line search backs away from.
    x0 : ndarray, shape (n,)
    max_iterations : int
    callback : callable, optional
        ``callback(iteration, f)`` after every iteration.
    should_stop : callable, optional
        Polled every iteration; when it returns True, :class:`~solver.errors.Cancelled` is
        raised.
    inverse_hessian : ndarray, shape (n, n), optional
        The initial metric; by default a scaled identity after the first step.
    runaway : callable, optional
        ``runaway(x) -> bool``: stop (not converged) once it is True of an iterate, for a
        descent that heads off to a limit the parameters cannot reach (a pivot at infinity).
    runaway_bound : float
        ``runaway`` is known to be False while ``max |x_i| <= runaway_bound``, and is only
        called beyond it.
    """
    x = np.array(x0, dtype=np.float64)
    f, g = fun_grad(x.copy())
    state, x, g, H, d, trial = new_state(x, f, g, max_iterations, inverse_hessian)
    trace = [float(f)]
    while True:
        if should_stop is not None and should_stop():
            raise Cancelled("stopped by request")
        status = bfgs_begin(state, x, g, H, d, trial)
        while status == EVALUATE:
            f_new, g_new = fun_grad(trial.copy())
            status = bfgs_tell(state, x, g, H, d, trial, float(f_new), np.ascontiguousarray(g_new, dtype=np.float64))
        if status == DONE:
            break
        trace.append(float(state[F]))
        if callback is not None:
            callback(int(state[ITERATION]), float(state[F]))
        if status == LAST:
            break
        if runaway is not None and np.abs(x).max() > runaway_bound and runaway(x):
            break
    return result(state, x, trace)


def finite_difference_gradient(fun: Callable[[Array], float]) -> FunGrad:
    """Wrap an objective into ``(f, grad)`` with forward differences, as the paper's ADS did.

    The step for component ``i`` is ``sqrt(eps) * max(1, |x_i|)``; ``n + 1`` evaluations.
    """

    def fun_grad(x: Array) -> tuple[float, Array]:
        f = fun(x)
        g = np.empty_like(x)
        for i in range(x.size):
            h = 1.49e-8 * max(1.0, abs(x[i]))
            xh = x.copy()
            xh[i] += h
            g[i] = (fun(xh) - f) / h
        return f, g

    return fun_grad
