"""The open chains' outer loop compiled end to end, and the Gauss-Newton metric a descent
starts from.

One loop serves every chain: :func:`_descent` calls the chain's loop objective by the global
name ``loop_objective``, and :func:`descent_kernel` compiles a copy of it per chain with that name
bound (:func:`solver.jit.jit_bound`: numba caches such a copy on disk, not one that takes
the objective as an argument).  A loop objective is
``(params, q (N, k), warm_joints (N, nj), warm_sign (N,), best_joints (N, nj)) ->
(f, grad, joints, sign, D (N, k), sqdist (N,))``: the chain's nested objective from the last
finite evaluation's nearest points and the least one's.  The BFGS steps are
:mod:`solver.descent.bfgs`'s, the ones the Python driver takes, so a compiled descent gives
the Python driver's result bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from solver.descent.bfgs import DONE, EVALUATE, ITERATED, ITERATION, LAST, F, bfgs_begin, bfgs_tell, new_state
from solver.jit import jit, jit_bound
from solver.shared import Array

if TYPE_CHECKING:
    from solver.chains.kernels import WarmUp  # for the annotation: the families import this module

LoopObjective = Callable[[Array, Array, Array, Array, Array], tuple[float, Array, Array, Array, Array, Array]]
"""``(params, q, warm_joints, warm_sign, best_joints) -> (f, grad, joints, sign, D, sqdist)``."""


def loop_objective(params: Array, q: Array, warm_joints: Array, warm_sign: Array,
                   best_joints: Array) -> tuple[float, Array, Array, Array, Array, Array]:
    """The name :func:`_descent` calls; :func:`descent_kernel` binds a chain's loop objective to it."""
    raise NotImplementedError("bound per chain by descent_kernel")


@jit
def gauss_newton_metric(T: Array, D_p: Array) -> Array:
    """The inverse Gauss-Newton Hessian of ``f`` from each nearest point's Jacobians, for
    :meth:`solver.synthesis.task.Problem.gauss_newton_inverse`.

    Parameters
    ----------
    T : ndarray, shape (N, n_joints, k)
        ``dD_i/djoints``.
    D_p : ndarray, shape (N, n_params, k)
        ``dD_i/dparams`` at fixed joints.

    Returns
    -------
    ndarray, shape (n_params, n_params)
        ``(2 sum_i J_i^T J_i + eps I)^-1`` with ``J_i = (I - T_i T_i^+) D_p,i^T`` (the part of
        ``dD/dparams`` normal to the manifold, which alone moves the distance) and
        ``eps = 1e-9 trace / n_params``; not finite where it cannot be formed.
    """
    N, p = D_p.shape[0], D_p.shape[1]
    H = np.zeros((p, p))
    for n in range(N):
        Tn = np.ascontiguousarray(T[n].T)  # (k, nj)
        A = np.ascontiguousarray(D_p[n].T)  # (k, p)
        J = A - Tn @ (np.linalg.pinv(Tn) @ A)
        H += J.T @ J
    H *= 2.0
    shift = 1e-9 * np.trace(H) / p
    for i in range(p):
        H[i, i] += shift
    if not np.all(np.isfinite(H)):
        return np.full((p, p), np.nan)
    return np.linalg.inv(H)  # type: ignore[return-value]  # numpy's stubs: inv of any float is "floating"


def _descent(q: Array, state: Array, x: Array, g: Array, H: Array, d: Array,
                     trial: Array, trace: Array, warm: tuple, best: tuple, runaway_bound: float
                     ) -> tuple[int, tuple, tuple]:
    """Run an open chain's outer loop (:func:`solver.descent.bfgs.bfgs_begin` and
    :func:`~solver.descent.bfgs.bfgs_tell`) on its loop objective, in place: the template
    that :func:`descent_kernel` compiles once per chain with ``loop_objective`` bound.

    Parameters
    ----------
    q : ndarray, shape (N, k)
    state, x, g, H, d, trial
        A descent from :func:`solver.descent.bfgs.new_state`, advanced in place.
    trace : ndarray, shape (max_iterations + 1,)
        ``trace[i]`` is set to f after iteration ``i``.
    warm, best : tuple of ndarray
        ``(joints, sign, D, sqdist)`` of the last finite evaluation and of the least one,
        as :class:`solver.synthesis.task.Problem` keeps them; an infinite ``f`` changes neither.
    runaway_bound : float
        Return after an iteration whose ``max |x_i|`` exceeds it, for the caller's test
        of a runaway design.

    Returns
    -------
    status, warm, best
        The last step's status (:data:`solver.descent.bfgs.ITERATED` when returning for the
        runaway test), and the points as they are now.
    """
    wj, ws, wD, wsq = warm
    bj, bs, bD, bsq = best
    best_f = bsq.sum()
    status = ITERATED
    while True:
        status = bfgs_begin(state, x, g, H, d, trial)
        while status == EVALUATE:
            f, grad, j, s, D, sq = loop_objective(trial, q, wj, ws, bj)
            if np.isfinite(f):
                wj, ws, wD, wsq = j, s, D, sq
                objective = sq.sum()
                if objective < best_f:
                    bj, bs, bD, bsq, best_f = j, s, D, sq, objective
            else:
                f, grad = np.inf, np.zeros(x.size)
            status = bfgs_tell(state, x, g, H, d, trial, f, grad)
        if status == DONE:
            break
        trace[int(state[ITERATION])] = state[F]
        if status == LAST or np.abs(x).max() > runaway_bound:
            break
    return status, (wj, ws, wD, wsq), (bj, bs, bD, bsq)


def descent_kernel(objective: LoopObjective, name: str) -> Callable[..., Any]:
    """:func:`_descent` compiled for one chain's loop ``objective``, cached as ``_descent_<name>``.

    Call it as ``descent(q, state, x, g, H, d, trial, trace, warm, best, runaway_bound)``
    (the arguments of :func:`_descent`); it returns ``(status, warm, best)``.
    """
    return jit_bound(_descent, name, loop_objective=objective)


def descent_warm_up(descent: Callable[..., Any], params: Array, q: Array, n_joints: int) -> WarmUp:
    """A compiled descent with tiny arguments of the types the solver passes it: a design
    ``params`` (n,), a task ``q`` (1, k) and its chain's joint count."""
    n, k = params.size, q.shape[1]
    points = (np.zeros((1, n_joints)), np.ones(1), np.zeros((1, k)), np.zeros(1))
    return descent, (q, *new_state(params, 0.0, np.zeros(n), 1), np.zeros(2), points, points, np.inf)


WARM_UP: tuple[WarmUp, ...] = (
    (gauss_newton_metric, (np.ones((1, 2, 4)), np.ones((1, 5, 4)))),
    # the Python driver's steps (solver.descent.bfgs.bfgs), for the closed chains
    (bfgs_begin, new_state(np.linspace(0.1, 0.5, 5), 0.0, np.zeros(5), 1)),
    (bfgs_tell, (*new_state(np.linspace(0.1, 0.5, 5), 0.0, np.zeros(5), 1), 0.0, np.zeros(5))),
)
"""The kernels of this module and of the BFGS steps, with tiny arguments (:mod:`solver.warmup`)."""
