"""The task and the nested objective: what every start of a run shares.

A :class:`Task` is a validated request turned into numbers, in the solver's own frame; a
:class:`Problem` is the outer objective ``f(r) = sum_i d_min^2(r, q_i)`` of one task and branch,
with its envelope-theorem gradient.

Frames.  The image-space metric depends on where the world origin is (rotating the world
about its origin changes no distance, moving it does).  ``options.frame = "as_given"`` keeps
the user's world frame (the paper's); ``"centred"`` puts the solver's world origin at the
centroid of the locations' origins, ``c``, so a location ``q`` is searched as ``T(-c) q``.
Designs cross the frame boundary through :func:`to_user` and :func:`from_user` only, so every
design a user reads or gives is in the user's frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from solver.chains import CHAINS, GROUPS, Chain, ClosedChain, OpenChain
from solver.chains.projected.family import ProjectedFamily
from solver.chains.protocol import LoopKernels, Manifold
from solver.descent.bfgs import ITERATED, ITERATION, OuterResult, bfgs, finite_difference_gradient, new_state, result
from solver.descent.compiled import gauss_newton_metric
from solver.errors import Cancelled
from solver.nearest import Nearest, nearest_points, points
from solver.shared import GRID_DEFAULT, Array

FAR_ORIGIN_SPREADS = 3.0
"""A warning is given when the locations' centroid lies farther than this many spreads from
the world origin of an ``"as_given"`` frame."""

WIDE_SPREAD_LENGTHS = 30.0
"""A warning is given when the locations' origins spread farther than this many
characteristic lengths from their centroid (the RMS distance). The image point of a
displacement scales its translation by the length and leaves its rotation alone, so the
metric then weighs positions far above angles: the paper's planar 4R task (spread 7 at
length 1) given in millimetres (7004) fitted its best start to a position RMS of 802 mm and
an angle RMS of 9.5 deg, where the centred frame's automatic length fits 166 mm and 1.1 deg
(16 starts; at 10x, 70 lengths: 7.0 against 1.7 units, 8.7 against 1.1 deg)."""


@dataclass
class Task:
    """A validated request turned into numbers, shared by every start of a run.

    Attributes
    ----------
    chain : Chain
    q : ndarray, shape (N, k)
        Desired image points in the solver's frame, translations divided by ``length``.
    length : float
        The characteristic length used.
    frame : str
        ``"as_given"`` or ``"centred"``.
    centre : ndarray, shape (3,) or (2,), or None
        The solver's world origin in the user's frame, in units of ``length`` (None: the
        user's origin).
    mode : str
        ``"refined"`` or ``"grid"``.
    resolution : int or None
        Grid points per angle (None: the mode's default).
    guesses : list of (params, branch)
        The user's initial designs, in the solver's frame and units.
    spread : float
        RMS distance of the locations' origins from their centroid, in image units (0 for
        a task without translations): the task's own length scale.
    warnings : list of str
        What the result should tell the user about the task.
    starts_from : tuple of str
        ``options.starts_from``: where the starts after the guesses come from, in order
        (:mod:`solver.synthesis.starts`).
    """

    request: Any
    chain: Chain
    q: Array
    length: float
    mode: str
    resolution: int | None
    guesses: list[tuple[Array, int]]
    seed: int
    random_starts: int
    max_iterations: int
    frame: str = "as_given"
    centre: Array | None = None
    spread: float = 0.0
    warnings: list[str] = field(default_factory=list)
    starts_from: tuple[str, ...] = ("random",)
    metric: str = "image"

    @cached_property
    def constraints(self) -> Any:
        """The task's bounds as penalty terms (:func:`solver.synthesis.bounds.constraints`), or None:
        the same for every start, so formed once."""
        from solver.synthesis import bounds  # it reads the task's request; the task module stays below it

        return bounds.constraints(self)

    @cached_property
    def centroid(self) -> Array | None:
        """:func:`solver.synthesis.defects.centroid` of the task's locations, formed once."""
        from solver.synthesis import defects  # as for constraints

        return defects.centroid(self.chain, self.q)

    @property
    def total_starts(self) -> int:
        return len(self.guesses) + self.random_starts

    @property
    def options(self) -> dict[str, Any]:
        """The options that reproduce this task's metric: passed back to ``evaluate`` with a
        reported design, they give the reported objective."""
        return {"inner": self.mode, "grid": self.resolution, "characteristic_length": self.length,
                "frame": self.frame, "max_iterations": self.max_iterations, "metric": self.metric}


def _spread(origins: Array) -> float:
    return float(np.sqrt(((origins - origins.mean(0)) ** 2).sum(1).mean()))


def task_from(request: Any, locations: list[Any], options: Any) -> Task:
    """The numbers of a request's locations and options (no starts yet); shared by synthesis
    and ``evaluate`` so that both see one metric."""
    user_chain = CHAINS[request.chain]
    metric = getattr(options, "metric", "image")
    chain = user_chain.metrics[metric]
    # The locations, their frame and their length are the user's chain's; a projected metric
    # (solver.chains.projected) maps the centred planar task onto the sphere at the end.
    fam = user_chain.family
    projected = chain.family if isinstance(chain.family, ProjectedFamily) else None
    frame = "centred" if projected is not None else options.frame
    q1 = fam.image_points(locations, 1.0)
    origins = fam.origins(q1)
    if origins is None:
        frame = "as_given"  # rotations alone: no origin to move, no length
    length_option = options.characteristic_length
    if length_option is None:
        length_option = "auto" if frame == "centred" else 1.0
    auto_length = (projected or fam).auto_length
    length = auto_length(q1) if length_option == "auto" else float(length_option)
    q = fam.image_points(locations, length)
    warnings: list[str] = []
    centre = None
    spread = 0.0
    if origins is not None:
        centroid = origins.mean(0)
        spread = _spread(origins) / length
        if spread > WIDE_SPREAD_LENGTHS and length_option != "auto":
            warnings.append(
                f"the locations spread {spread:.3g} characteristic lengths ({length:.6g}) from "
                "their centroid, so the image-space metric weighs their positions far above their "
                "angles and the fit suffers: consider options.characteristic_length = 'auto' "
                f"({auto_length(q1):.4g}) or options.frame = 'centred'"
            )
        if frame == "centred":
            centre = centroid / length
            q = fam.algebra.mul(fam.world_shift(centre), q)
        elif np.linalg.norm(centroid) > FAR_ORIGIN_SPREADS * max(_spread(origins), 1e-300):
            warnings.append(
                f"the locations' centroid lies {np.linalg.norm(centroid) / max(_spread(origins), 1e-300):.3g} "
                "spreads from the world origin, and the image-space metric depends on where the "
                "origin is: consider options.frame = 'centred' (origin at the centroid, length 'auto')"
            )
    if projected is not None:
        q = projected.project(q)
    return Task(request, chain, q, length, options.inner, options.grid, [], 0, 0,
                options.max_iterations, frame, centre, spread, warnings, tuple(options.starts_from), metric)


@dataclass
class TaskGroup:
    """A request for a group of chains (:class:`solver.chains.ChainGroup`): one task per
    member chain, whose starts share the request's start indices.

    Start ``i`` is member ``slots[i][0]``'s start ``slots[i][1]``: the members take the
    indices in turn, so that every chunk of a farmed run holds every member's starts and the
    request's ``starts`` is the total.  A member given no index (fewer starts than members)
    is left out.
    """

    request: Any
    name: str
    tasks: list[Task]
    slots: list[tuple[int, int]]

    @property
    def total_starts(self) -> int:
        return len(self.slots)

    @property
    def seed(self) -> int:
        return int(self.request.seed)


def prepare_group(request: Any) -> TaskGroup:
    """The :class:`TaskGroup` of a request whose ``chain`` names a group: each member's
    task is that of the same request for the member chain."""
    from solver.synthesis.schema import parse_synthesis  # the schema reads the chains; so does this

    group = GROUPS[request.chain]
    total = int(request.starts)
    per = [len(range(k, total, len(group.members))) for k in range(len(group.members))]
    body = request.model_dump(mode="json", exclude_unset=True)
    tasks = [prepare(parse_synthesis(body | {"chain": chain.name, "starts": n}))
             for chain, n in zip(group.members, per) if n > 0]
    slots = [(i % len(tasks), i // len(tasks)) for i in range(total)]
    return TaskGroup(request, group.name, tasks, slots)


CLOSED_REFINED_WEIGHT = 16
"""How many grid cells one cell of a closed chain's refined search counts for: it keeps far
more per cell (about 2.8 kB, against 40 B for a planar dyad's and 160 B for a CC dyad's, by
bench/memory_bench.py; 1000 locations on a 4096-point 4R grid took 23 GB and were killed)."""


def grid_size(request: Any) -> int:
    """Joint-grid points the solver searches per location for a validated request's options,
    weighted by :data:`CLOSED_REFINED_WEIGHT` for a closed chain's refined search."""
    if request.chain in GROUPS:  # a group's members search one by one: the largest counts
        return max(_grid_size(c, request.options) for c in GROUPS[request.chain].members)
    return _grid_size(CHAINS[request.chain], request.options)


def _grid_size(chain: Any, options: Any) -> int:
    n = options.grid or GRID_DEFAULT[options.inner][chain.closed]
    # int ** int is Any to mypy (a negative exponent makes a float); this exponent is not.
    count: int = points.grid_points(chain, n) ** int(chain.angles.sum())
    if not chain.closed:
        return count
    weight = CLOSED_REFINED_WEIGHT if options.inner == "refined" else 1
    # A closed chain's grid has both branches; its starts fit its open dyad on the same
    # locations and options first (solver.synthesis.starts.dyad_pool), whose grid in the grid mode is
    # the larger: a planar_4r at grid 4096 searched 724^2 dyad points per location, and 1000
    # locations of it died of the OOM killer (bench/memory_bench.py).
    dyad = _grid_size(chain.dyad, options) if options.inner == "grid" else 0
    return max(2 * count * weight, dyad)


def search_cells(request: Any) -> int:
    """Grid cells of a validated request's search, :func:`grid_size` times its locations:
    what a start's memory grows with (a few floats a cell; ``bench/memory_bench.py``).

    Cheap (no set-up): the service caps it per request, and the scheduler reads it at
    submission to tell a small chunk from a big one.
    """
    return grid_size(request) * len(request.locations)


def prepare(request: Any) -> Any:
    """Turn a validated synthesis request into a :class:`Task` (cheap and deterministic), or
    a :class:`TaskGroup` for a group of chains."""
    if request.chain in GROUPS:
        return prepare_group(request)
    task = task_from(request, request.locations, request.options)
    fam, closed = task.chain.family, task.chain.closed
    task.guesses = [from_user(task, *fam.params_from_design(g, closed, task.length))
                    for g in request.initial_guesses]
    task.seed, task.random_starts = request.seed, request.starts
    return task


def _shift(task: Task, params: Array, c: Array) -> Array:
    return task.chain.shift(params, c)


def from_user(task: Task, params: Array, branch: int) -> tuple[Array, int]:
    """Parameters in the user's frame (scaled units) -> the solver's frame."""
    return (params if task.centre is None else _shift(task, params, task.centre)), branch


def to_user(task: Task, params: Array) -> Array:
    """Parameters in the solver's frame -> the user's frame (scaled units)."""
    return params if task.centre is None else _shift(task, params, -task.centre)


class Problem:
    """The nested objective of one chain, task and branch: ``f(r)`` and its gradient.

    It remembers the last nearest points and offers them to the inner problem as a warm
    candidate, which keeps each location's basin as the outer loop moves the design, and it
    keeps the manifold of the last design so that the gradient and the metric at the point
    just evaluated reuse its frames.
    """

    def __init__(self, task: Task, branch: int = 1) -> None:
        self.task = task
        self.branch = branch
        self.warm: Nearest | None = None
        self.best: Nearest | None = None  # the least evaluation's points: a warm kernel's anchor
        kernels = task.chain.kernels if isinstance(task.chain, OpenChain) and task.mode == "refined" else None
        self._kernel = kernels.objective() if kernels is not None else None
        self._warm_kernel = kernels.warm_objective() if kernels is not None and not points.WARM_GRID else None
        compiled = self._kernel is not None or self._warm_kernel is not None
        self._descent = kernels.compiled_descent() if kernels is not None and compiled else None
        self._last: tuple[Array, Nearest, Manifold] | None = None
        self._q = np.array(task.q, dtype=np.float64)  # the compiled loop's own: C order, writable
        # A closed chain's whole objective compiled, at the default grid (solver.chains.protocol.LoopKernels).
        loop = task.chain.compiled() if isinstance(task.chain, ClosedChain) and task.mode == "refined" else None
        self._loop = loop if loop is not None and loop.objective is not None and task.resolution is None else None
        if self._loop is not None:
            self._descent = self._loop.compiled_descent()
            self._q = self._loop.loop_task(task.q, branch)

    def _solve(self, params: Array) -> tuple[Nearest, Manifold]:
        """Nearest points and the manifold they lie on (whose frame matrices it caches)."""
        if self._last is not None and np.array_equal(self._last[0], params):
            return self._last[1], self._last[2]
        t = self.task
        man = t.chain.manifold(params, self.branch)
        near = nearest_points(man, t.q, t.mode, t.resolution, self.warm if t.mode == "refined" else None)
        if np.all(np.isfinite(near.sqdist)):
            self.warm = near
            self._keep_best(near)
        self._last = (np.array(params, dtype=float), near, man)
        return near, man

    def adopt(self, params: Array, near: Nearest) -> None:
        """Take ``near`` (a global search's nearest points at ``params``) as the warm basin."""
        self.warm = self.best = near
        self._last = None

    def _keep_best(self, near: Nearest) -> None:
        if self.best is None or near.objective < self.best.objective:
            self.best = near

    def nearest(self, params: Array) -> Nearest:
        return self._solve(params)[0]

    def fun(self, params: Array) -> float:
        return self.nearest(params).objective

    def fun_grad(self, params: Array) -> tuple[float, Array]:
        """``f`` and the envelope-theorem gradient ``2 sum_i (D_i - s_i q_i)^T dD_i/dr``."""
        t = self.task
        if self._kernel is not None:  # the same f and gradient, compiled
            return self._kernel(params, t.q)
        if self._warm_kernel is not None and self.warm is not None and self.warm.joints.shape[0] == t.q.shape[0]:
            # nearest_points' warm refinement and this gradient, compiled
            f, grad, near = self._warm_kernel(params, t.q, self.warm, self.best or self.warm)
            if not np.isfinite(f):
                return np.inf, np.zeros_like(params)
            self.warm = near
            self._keep_best(near)
            self._last = None  # nothing reads these points back at this design
            return f, grad
        whole = self._loop.objective if self._loop is not None else None
        if whole is not None and self.warm is not None and self.warm.joints.shape[0] == t.q.shape[0]:
            # nearest_points' warm search and this gradient, compiled whole
            joints, sign = LoopKernels.loop_points(self.warm)[:2]
            f, grad, *points = whole(params, self._q, joints, sign, joints)
            if not np.isfinite(f):
                return np.inf, np.zeros_like(params)
            self.warm = LoopKernels.loop_nearest(*points)
            self._keep_best(self.warm)
            self._last = None
            return float(f), grad
        near, man = self._solve(params)
        if not np.isfinite(near.objective):
            return np.inf, np.zeros_like(params)
        r = near.D - near.sign[:, None] * self.task.q
        return near.objective, man.sqdist_gradient(near.joints, near.branch, r).sum(0)

    def descend(self, x0: Array, max_iterations: int, inverse_hessian: Array | None = None,
                should_stop: Callable[[], bool] | None = None, runaway: Callable[[Array], bool] | None = None,
                runaway_bound: float = 0.0) -> OuterResult:
        """BFGS on ``f`` from ``x0``: :func:`solver.descent.bfgs.bfgs` with this problem's
        :meth:`objective` and the same arguments.

        A chain with a compiled loop objective (an open chain's, or a 4R's:
        :attr:`solver.chains.protocol.LoopKernels.objective`) runs the whole loop compiled
        (:mod:`solver.descent.compiled`, the same steps), which spares the Python
        calls around each evaluation; ``should_stop`` is then polled before the loop and
        after each iteration whose design passes ``runaway_bound``, where ``runaway`` is
        asked.  Either way the warm and the least evaluation's points are this problem's
        after it, as :meth:`fun_grad` leaves them.
        """
        if self._descent is None or self.warm is None:  # no compiled loop, or no points to follow yet
            return bfgs(self.objective(), x0, max_iterations, should_stop=should_stop,
                        inverse_hessian=inverse_hessian, runaway=runaway, runaway_bound=runaway_bound)
        if should_stop is not None and should_stop():
            raise Cancelled("stopped by request")
        f, g = self.fun_grad(np.array(x0, dtype=np.float64))
        state, x, g, H, d, trial = new_state(x0, f, g, max_iterations, inverse_hessian)
        if not np.isfinite(f):  # as bfgs: no iteration from an infeasible start
            return result(state, x, [float(f)])
        trace = np.empty(max_iterations + 1)
        trace[0] = f
        warm, best = (self._points(near) for near in (self.warm, self.best or self.warm))
        while True:
            status, warm, best = self._descent(self._q, state, x, g, H, d, trial, trace, warm, best, runaway_bound)
            if status != ITERATED or (runaway is not None and runaway(x)):
                break
            if should_stop is not None and should_stop():
                raise Cancelled("stopped by request")
        self.warm, self.best, self._last = self._nearest(warm), self._nearest(best), None
        return result(state, x, trace[: int(state[ITERATION]) + 1].tolist())

    def _points(self, near: Nearest) -> tuple[Array, Array, Array, Array]:
        """Nearest points as the compiled loop carries them (:data:`solver.chains.kernels.Points`)."""
        if self._loop is not None:
            return self._loop.loop_points(near)
        return (np.array(near.joints, dtype=np.float64), np.array(near.sign, dtype=np.float64),
                np.array(near.D, dtype=np.float64), np.array(near.sqdist, dtype=np.float64))

    def _nearest(self, points: tuple[Array, Array, Array, Array]) -> Nearest:
        """:meth:`_points` undone."""
        return self._loop.loop_nearest(*points) if self._loop is not None else Nearest(*points)

    def gauss_newton_inverse(self, params: Array) -> Array | None:
        """An initial metric for the outer loop: the inverse Gauss-Newton Hessian of f.

        Moving the design moves each nearest point along the manifold too, so only the part
        of ``dD/dr`` normal to the manifold changes the distance (variable projection):
        ``J_i = (I - T (T^T T)^+ T^T) dD_i/dr`` with ``T = dD_i/djoints``, and
        ``hess f ~ 2 sum_i J_i^T J_i``.  None where it cannot be formed.
        """
        near, man = self._solve(params)
        if not np.isfinite(near.objective):
            return None
        _, valid, T = man.evaluate(near.joints, 1, near.branch)
        if not np.all(valid):
            return None
        D_p = man.param_jacobian(near.joints, near.branch)  # (N, p, k)
        H_inv = gauss_newton_metric(np.ascontiguousarray(T, dtype=np.float64),
                                    np.ascontiguousarray(D_p, dtype=np.float64))
        return H_inv if np.all(np.isfinite(H_inv)) else None

    def objective(self) -> Callable[[Array], tuple[float, Array]]:
        """The outer loop's ``(f, grad)``: analytic, or finite differences in grid mode."""
        if self.task.mode == "grid":
            return finite_difference_gradient(self.fun)
        return self.fun_grad
