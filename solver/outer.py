"""The outer problem: a variable-metric (BFGS) descent on the design parameters.

``f(r) = sum_i d_min^2(r, q_i)``.  By the envelope theorem the joints at the nearest points
are stationary, so ``grad f = sum_i 2 (D_i - s_i q_i)^T dD/dr`` at fixed joints: one
parameter Jacobian per location, no differentiation through the inner search.  The paper's
ADS used the same Davidon-Fletcher-Powell family of methods with finite differences, which
:func:`finite_difference_gradient` provides for the paper-faithful grid mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from solver.errors import Cancelled

Array = NDArray[np.float64]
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


def bfgs(
    fun_grad: FunGrad,
    x0: Array,
    max_iterations: int = 200,
    callback: Callable[[int, float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    inverse_hessian: Array | None = None,
    runaway: Callable[[Array], bool] | None = None,
) -> OuterResult:
    """Minimise with BFGS updates of the inverse Hessian and a backtracking line search.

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
        The initial metric; by default a scaled identity.
    runaway : callable, optional
        ``runaway(x) -> bool``: stop (not converged) once it is True of an iterate, for a
        descent that heads off to a limit the parameters cannot reach (a pivot at infinity).

    Notes
    -----
    The inverse Hessian starts as ``(s^T y / y^T y) I`` after the first step (Nocedal and
    Wright, eq. 6.20) and takes the update
    ``H+ = (I - rho s y^T) H (I - rho y s^T) + rho s s^T`` with ``rho = 1 / y^T s``, skipped
    when the curvature ``y^T s`` is not positive.
    """
    x = np.asarray(x0, dtype=float).copy()
    f, g = fun_grad(x)
    evaluations = 1
    trace = [float(f)]
    n = x.size
    H: Array | None = None if inverse_hessian is None else np.array(inverse_hessian, dtype=float)
    stalls = 0
    rough = 0
    converged = False
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        if should_stop is not None and should_stop():
            raise Cancelled("stopped by request")
        if not np.isfinite(f) or np.abs(g).max() <= GTOL * (1 + abs(f)):
            converged = bool(np.isfinite(f))
            iteration -= 1
            break
        if H is None:
            # First step: a move of about 1% of the parameters' scale along -g.
            direction = -g * (0.01 * (1 + np.abs(x).max()) / np.abs(g).max())
        else:
            direction = -H @ g
        slope = float(g @ direction)
        if slope >= 0:  # lost the descent direction: restart from steepest descent
            H = None
            direction = -g * (0.01 * (1 + np.abs(x).max()) / np.abs(g).max())
            slope = float(g @ direction)
        t = 1.0
        backtracks = -1
        while True:
            backtracks += 1
            x_new = x + t * direction
            f_new, g_new = fun_grad(x_new)
            evaluations += 1
            if np.isfinite(f_new) and f_new <= f + 1e-4 * t * slope:
                break
            if t < 1e-12:
                break
            if np.isfinite(f_new):
                # Minimum of the quadratic through f, slope and f_new, kept within [t/10, t/2].
                t_q = -slope * t * t / (2 * (f_new - f - slope * t))
                t = min(max(float(t_q), t / 10), t / 2)
            else:
                t /= 10
        if not (np.isfinite(f_new) and f_new <= f):
            converged = True  # no descent along a descent direction: at the floor of precision
            iteration -= 1
            break
        s, y = x_new - x, g_new - g
        sy = float(s @ y)
        if sy > 1e-300:
            if H is None:
                H = np.eye(n) * (sy / float(y @ y))  # Nocedal and Wright, eq. 6.20
            rho = 1.0 / sy
            Hy = H @ y
            # The update as one rank-2 sum: s (c s - rho Hy)^T - rho Hy s^T.
            sc = s[:, None]
            H = H + sc * ((rho * rho * float(y @ Hy) + rho) * s - rho * Hy) - rho * Hy[:, None] * s
        decrease = f - f_new
        x, f, g = x_new, f_new, g_new
        rough = rough + 1 if backtracks > ROUGH_BACKTRACKS else 0
        trace.append(float(f))
        if callback is not None:
            callback(iteration, float(f))
        stalls = stalls + 1 if decrease <= FTOL * abs(f) else 0
        if stalls >= 2:
            converged = True
            break
        if rough >= ROUGH_ITERATIONS:
            break  # the model keeps failing: a kinked objective, not worth more evaluations
        if runaway is not None and runaway(x):
            break
    return OuterResult(x, float(f), iteration, evaluations, converged, trace)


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
