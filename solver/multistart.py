"""Multi-start synthesis: seeded starts, the nested optimisation of each, distinct solutions.

A run is split into independent starts so that workers can farm them: start ``i`` draws its
design from ``numpy.random.default_rng([seed, i])`` alone, and :func:`summarize` sorts the
starts by index, so a run gives the same result in one process or spread over many.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from solver.chains import CHAINS, Chain, ClosedChain
from solver.chains.base import Manifold
from solver.errors import InfeasibleDesign
from solver.inner import GRID_DEFAULT, Nearest, nearest_points
from solver.outer import bfgs, finite_difference_gradient

Array = NDArray[np.float64]

REACH_TOLERANCE = 0.01
"""A start 'reaches the best' when its objective is within 1% of the best one..."""

REACH_FLOOR = 1e-12
"""... or within this of it: on an exact task (best ~1e-25) 1% alone would mean nothing."""

SAME_POINT_TOLERANCE = 1e-5
"""Two solutions are one when their nearest image points agree to this (relative) distance."""

REPORT_GRID_FACTOR = 4
"""A reported design's nearest points are searched on a grid this much finer than the loop's."""

DEGENERATE_LENGTH = 1000.0
"""A solution with a length over this many times the task's spread is flagged degenerate."""

MAX_SOLUTIONS = 20
"""Distinct local optima reported, best first."""

SAMPLE_TRIES = 20
"""Random designs drawn for one start before giving up on an assemblable one."""

DYAD_PRESTART_ITERATIONS = 40
"""Outer iterations fitting each dyad alone before a closed chain's start joins them."""


@dataclass
class Task:
    """A validated request turned into numbers, shared by every start of a run.

    Attributes
    ----------
    chain : Chain
    q : ndarray, shape (N, k)
        Desired image points, translations divided by ``length``.
    length : float
        The characteristic length used.
    mode : str
        ``"refined"`` or ``"grid"``.
    resolution : int or None
        Grid points per angle (None: the mode's default).
    guesses : list of (params, branch)
        The user's initial designs, in scaled units.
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

    @property
    def total_starts(self) -> int:
        return len(self.guesses) + self.random_starts


def image_points(chain: Chain, locations: list[Any], length_option: float | str) -> tuple[Array, float]:
    """Image points of validated locations, and the characteristic length that was used."""
    fam = chain.family
    if length_option == "auto":
        length = fam.auto_length(fam.image_points(locations, 1.0))
    else:
        length = float(length_option)
    return fam.image_points(locations, length), length


def prepare(request: Any) -> Task:
    """Turn a validated synthesis request into a :class:`Task` (cheap and deterministic)."""
    chain = CHAINS[request.chain]
    opts = request.options
    q, length = image_points(chain, request.locations, opts.characteristic_length)
    guesses = [chain.family.params_from_design(g, chain.closed, length) for g in request.initial_guesses]
    return Task(request, chain, q, length, opts.inner, opts.grid, guesses, request.seed,
                request.starts, opts.max_iterations)


class Problem:
    """The nested objective of one chain, task and branch: ``f(r)`` and its gradient.

    It remembers the last nearest points and offers them to the inner problem as a warm
    candidate, which keeps each location's basin as the outer loop moves the design.
    """

    def __init__(self, task: Task, branch: int = 1) -> None:
        self.task = task
        self.branch = branch
        self.warm: Nearest | None = None

    def _solve(self, params: Array) -> tuple[Nearest, Manifold]:
        """Nearest points and the manifold they lie on (whose frame matrices it caches)."""
        t = self.task
        man = t.chain.manifold(params, self.branch)
        near = nearest_points(man, t.q, t.mode, t.resolution, self.warm if t.mode == "refined" else None)
        if np.all(np.isfinite(near.sqdist)):
            self.warm = near
        return near, man

    def nearest(self, params: Array) -> Nearest:
        return self._solve(params)[0]

    def fun(self, params: Array) -> float:
        return self.nearest(params).objective

    def fun_grad(self, params: Array) -> tuple[float, Array]:
        """``f`` and the envelope-theorem gradient ``2 sum_i (D_i - s_i q_i)^T dD_i/dr``."""
        near, man = self._solve(params)
        if not np.isfinite(near.objective):
            return np.inf, np.zeros_like(params)
        D_p = man.param_jacobian(near.joints, near.branch)
        r = near.D - near.sign[:, None] * self.task.q
        return near.objective, 2 * np.einsum("nk,npk->p", r, D_p)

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
        D_p = man.param_jacobian(near.joints, near.branch)  # (N, p, k)
        T = T.transpose(0, 2, 1)  # (N, k, nj)
        coef = np.linalg.pinv(T) @ D_p.transpose(0, 2, 1)  # (N, nj, p)
        J = D_p.transpose(0, 2, 1) - T @ coef  # (N, k, p)
        H = 2 * np.einsum("nkp,nkq->pq", J, J)
        H += 1e-9 * np.trace(H) / len(H) * np.eye(len(H))
        if not (np.all(valid) and np.all(np.isfinite(H))):
            return None
        return np.linalg.inv(H)

    def objective(self) -> Callable[[Array], tuple[float, Array]]:
        """The outer loop's ``(f, grad)``: analytic, or finite differences in grid mode."""
        if self.task.mode == "grid":
            return finite_difference_gradient(self.fun)
        return self.fun_grad


def start_design(task: Task, index: int) -> tuple[Array, int]:
    """The design start ``index`` begins from: a user guess, or a seeded random draw.

    A closed chain starts from two dyads, each first fitted to the task on its own (a good
    linkage is made of two good dyads), on the branch where it lies nearer the task.
    """
    if index < len(task.guesses):
        return task.guesses[index]
    chain, fam = task.chain, task.chain.family
    rng = np.random.default_rng([task.seed, index])
    best: tuple[float, Array, int] | None = None
    for _ in range(SAMPLE_TRIES):
        if isinstance(chain, ClosedChain) and fam.indicatrix is not None:
            lifted = _start_from_indicatrix(task, index, fam.indicatrix)
            if lifted is not None:
                return lifted
        if isinstance(chain, ClosedChain):
            dyad_task = replace(task, chain=chain.dyad)
            params = np.concatenate([
                bfgs(Problem(dyad_task).objective(), fam.sample_dyad(rng, task.q), DYAD_PRESTART_ITERATIONS).x
                for _ in range(2)
            ])
            branches = (1, -1)
        else:
            params = fam.sample_dyad(rng, task.q)
            branches = (1,)
        for branch in branches:
            f = Problem(task, branch).fun(params)
            if np.isfinite(f) and (best is None or f < best[0]):
                best = (f, params, branch)
        if best is not None:
            return best[1], best[2]
    raise InfeasibleDesign(f"start {index}: no assemblable design in {SAMPLE_TRIES} draws")


def _start_from_indicatrix(task: Task, index: int, indicatrix: ClosedChain) -> tuple[Array, int] | None:
    """A spatial closed chain's start: its spherical indicatrix fitted to the rotations (the
    real parts of the image points), then the lines placed by the family; None if that fails.

    By transference the rotations of a 4C are those of the spherical 4R of its directions,
    so this fixes every direction and twist before the translations are looked at; random
    4C starts reach the best far less often (bench/chains_bench.py).
    """
    sph = replace(task, chain=indicatrix, q=task.q[:, :4], guesses=[], length=1.0)
    r = run_start(sph, index)
    if r["params"] is None:
        return None
    params = task.chain.family.from_spherical(np.asarray(r["params"]), task.q)
    if params is None or not np.isfinite(Problem(task, r["branch"]).fun(params)):
        return None
    return params, int(r["branch"])


def run_start(task: Task, index: int, should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Run start ``index`` of a task to convergence.

    Returns
    -------
    dict
        JSON-able: ``index``, ``source`` ("guess" or "random"), ``objective``, ``params``,
        ``branch``, ``design``, ``iterations``, ``evaluations``, ``converged``, ``trace`` (the
        objective at the start and after each iteration) and ``elapsed_s``.
    """
    t0 = time.perf_counter()
    source = "guess" if index < len(task.guesses) else "random"
    try:
        params, branch = start_design(task, index)
    except InfeasibleDesign as exc:
        return {"index": index, "source": source, "objective": None, "params": None, "branch": None,
                "design": None, "iterations": 0, "evaluations": 0, "converged": False,
                "trace": [], "elapsed_s": time.perf_counter() - t0, "error": str(exc)}
    problem = Problem(task, branch)
    metric = problem.gauss_newton_inverse(params) if task.mode == "refined" else None
    out = bfgs(problem.objective(), params, task.max_iterations, should_stop=should_stop,
               inverse_hessian=metric)
    finite = bool(np.isfinite(out.f))
    near = problem.nearest(out.x)
    return {
        "index": index,
        "source": source,
        "objective": out.f if finite else None,
        "params": out.x.tolist(),
        "branch": branch,
        "design": task.chain.family.design(out.x, task.chain.closed, branch, task.length),
        "iterations": out.iterations,
        "evaluations": out.evaluations,
        "converged": out.converged and finite,
        "trace": [v if np.isfinite(v) else None for v in out.trace],
        "nearest": {"joints": near.joints.tolist(), "sign": near.sign.tolist(),
                    "branch": None if near.branch is None else near.branch.tolist()},
        "elapsed_s": time.perf_counter() - t0,
    }


def location_report(
    task: Task, params: Array, branch: int, warm: Nearest | None = None
) -> tuple[list[dict[str, Any]], Nearest]:
    """Per-location ``squared_distance``, ``distance`` and named joint values of a design.

    A report is made once per design, so in the refined mode it searches a grid
    :data:`REPORT_GRID_FACTOR` times finer than the outer loop's (which follows each point's
    basin from iterate to iterate instead), with the run's own nearest points as ``warm``
    candidates.
    """
    chain, fam = task.chain, task.chain.family
    man = chain.manifold(params, branch)
    resolution = task.resolution
    if task.mode == "refined":
        resolution = REPORT_GRID_FACTOR * (task.resolution or GRID_DEFAULT["refined"][chain.closed])
    near = nearest_points(man, task.q, task.mode, resolution, warm)
    x = near.joints
    if isinstance(chain, ClosedChain):
        x, _ = chain.open_joints(man, near.joints, near.branch)
    names = fam.joint_names
    rows = []
    for i in range(len(task.q)):
        joints = {}
        for j, name in enumerate(names[: x.shape[1]]):
            if name.endswith("_deg"):
                joints[name] = float(np.degrees(x[i, j]) % 360.0)
            else:
                joints[name] = float(x[i, j] * task.length)
        sq = float(near.sqdist[i])
        rows.append({"squared_distance": sq, "distance": float(np.sqrt(sq)), "joints": joints})
    return rows, near


def _warm(start_result: dict[str, Any]) -> Nearest | None:
    """A start's final nearest points, as :func:`run_start` stored them."""
    near = start_result.get("nearest")
    if not near:
        return None
    joints = np.asarray(near["joints"], dtype=float)
    branch = None if near["branch"] is None else np.asarray(near["branch"], dtype=float)
    n = len(joints)
    return Nearest(joints, np.asarray(near["sign"], dtype=float), np.zeros((n, 0)), np.zeros(n), branch)


def _degenerate(task: Task, params: Array) -> bool:
    """A design whose lengths run off to infinity: a pivot at infinity, i.e. the chain tends
    to one with a prismatic joint, which a revolute design only approximates."""
    fam = task.chain.family
    mask = np.tile(fam.length_params, len(params) // len(fam.length_params))
    if not mask.any():
        return False
    spread = fam.auto_length(task.q)
    return bool(np.abs(params[mask]).max() > DEGENERATE_LENGTH * max(spread, 1.0))


def _same_motion(task: Task, a: tuple[Array, int, Nearest], b: tuple[Array, int, Nearest]) -> bool:
    """Whether two designs ``(params, branch, nearest points)`` guide the body alike.

    First they must put the same nearest points on the task (sign-blind).  Exact tasks
    (five locations) pass that test for every exact solution, so then points of ``a``'s
    manifold away from the task (its nearest joints shifted) must lie on ``b``'s manifold.
    """
    (pa, ba, na), (pb, bb, nb) = a, b
    diff = np.minimum(np.abs(na.D - nb.D).max(1), np.abs(na.D + nb.D).max(1))
    scale = 1.0 + np.abs(na.D).max()
    if diff.max() > SAME_POINT_TOLERANCE * scale:
        return False
    chain = task.chain
    shift = np.where(chain.angles, 0.5, 0.0)
    joints = np.concatenate([na.joints + shift, na.joints - shift])
    branch = None if na.branch is None else np.concatenate([na.branch, na.branch])
    points, valid = chain.manifold(pa, ba).evaluate(joints, 0, branch)
    if not valid.any():
        return True
    far = nearest_points(chain.manifold(pb, bb), points[valid], task.mode, task.resolution)
    return bool(np.sqrt(far.sqdist.max()) <= SAME_POINT_TOLERANCE * scale)


def summarize(task: Task, start_results: list[dict[str, Any]], elapsed_s: float) -> dict[str, Any]:
    """Merge start results (any order) into the run's result.

    The result holds ``best``, the ranked distinct ``solutions``, the ``starts`` counts,
    every start's convergence trace (``traces``: the objective per iteration) and the
    options used.  Distinct solutions are told apart by their motion, not their parameters: two starts are
    one solution when their nearest image points coincide, which is blind to the
    parameterisation's symmetries (a pivot's two descriptions, a crank of length ``-a``).
    """
    results = sorted(start_results, key=lambda r: r["index"])
    done = [r for r in results if r["objective"] is not None]
    done.sort(key=lambda r: (r["objective"], r["index"]))
    solutions: list[dict[str, Any]] = []
    motions: list[tuple[Array, int, Nearest]] = []
    for r in done:
        params = np.asarray(r["params"])
        rows, near = location_report(task, params, r["branch"], _warm(r))
        if not np.isfinite(near.objective):
            continue  # cannot happen for a finite start objective; never emit inf in JSON
        this = (params, r["branch"], near)
        for sol, motion in zip(solutions, motions):
            if _same_motion(task, motion, this):
                sol["starts"].append(r["index"])
                break
        else:
            if len(solutions) < MAX_SOLUTIONS:
                solutions.append({"objective": float(near.objective), "design": r["design"],
                                  "locations": rows, "starts": [r["index"]],
                                  "degenerate": _degenerate(task, params)})
                motions.append(this)
    solutions.sort(key=lambda sol: sol["objective"])
    best = solutions[0] if solutions else None
    reached = 0
    if best is not None:
        limit = best["objective"] * (1 + REACH_TOLERANCE) + REACH_FLOOR
        reached = sum(1 for r in done if r["objective"] <= limit)
    return {
        "chain": task.chain.name,
        "best": best,
        "solutions": [dict(s, rank=i + 1) for i, s in enumerate(solutions)],
        "starts": {
            "total": len(results),
            "converged": sum(1 for r in results if r["converged"]),
            "failed": sum(1 for r in results if r["objective"] is None),
            "reached_best": reached,
            "median_time_s": float(np.median([r["elapsed_s"] for r in results])) if results else 0.0,
        },
        "traces": [{"index": r["index"], "trace": r["trace"]} for r in results],
        "seed": task.seed,
        "options": {"inner": task.mode, "grid": task.resolution,
                    "characteristic_length": task.length,
                    "max_iterations": task.max_iterations},
        "elapsed_s": elapsed_s,
    }


def solve(request: Any, progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run every start of a request in this process and summarise (``motionsynth solve``)."""
    t0 = time.perf_counter()
    task = prepare(request)
    results = []
    for i in range(task.total_starts):
        results.append(run_start(task, i))
        if progress is not None:
            progress(i + 1, task.total_starts)
    return summarize(task, results, time.perf_counter() - t0)
