"""Multi-start synthesis: one start's nested optimisation, and the run of all of them.

A run is split into independent starts so that workers can farm them: start ``i`` depends
only on the task and ``(seed, i)`` (:mod:`solver.synthesis.starts`), each start reports itself fully
(:func:`run_start`), and :func:`solver.synthesis.report.summarize` merges the reports in index order, so a
run gives the same result in one process or spread over many.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from solver.descent.bfgs import bfgs
from solver.errors import InfeasibleDesign
from solver.nearest import Nearest
from solver.shared import Array
from solver.synthesis import bounds, defects, starts
from solver.synthesis.report import design_nearest, nearest_record, readable, summarize
from solver.synthesis.task import Problem, Task, TaskGroup, prepare

__all__ = ["Problem", "Task", "prepare", "run_start", "solve", "start_design", "summarize"]

STALE_ROUNDS = 4
"""Times a start's descent is resumed after the global search found a nearer basin than the
warm one it followed."""

STALE_TOLERANCE = 1e-9
"""A warm basin is stale when the global search lowers f by more than this fraction."""

RUNAWAY_SIZE = 100.0
"""A descent stops once a length of its design exceeds this many task spreads: it is
crawling towards a pivot at infinity (a slider), where f falls ever more slowly."""


def start_design(task: Task, index: int) -> tuple[np.ndarray, int]:
    """The design start ``index`` of a task begins from (:func:`solver.synthesis.starts.start_design`)."""
    return starts.start_design(task, index, run_start)


def _bounded_start(problem: Problem, cons: bounds.Constraints, x: np.ndarray) -> tuple[np.ndarray, float]:
    """A bounded descent's start and first penalty weight (``WEIGHT (1 + f)`` of the start).

    The start pulled inside the bounds (:meth:`solver.synthesis.bounds.Constraints.pull`) is taken
    where it is the better start of ``f + P``: a pull can break the fit (a spatial line's
    direction turned about the origin carries the line far away) or the assembly.
    """
    f0 = problem.fun(x)
    weight = bounds.WEIGHT * (1.0 + (abs(f0) if np.isfinite(f0) else 0.0))
    pulled = cons.pull(x)
    f_pulled = problem.fun(pulled)
    if np.isfinite(f_pulled) and (not np.isfinite(f0) or f_pulled + cons.penalty(pulled, weight)[0]
                                  < f0 + cons.penalty(x, weight)[0]):
        return pulled, weight
    return x, weight


def _descend(task: Task, problem: Problem, params: np.ndarray, should_stop: Callable[[], bool] | None
             ) -> tuple[dict[str, Any], np.ndarray, Nearest, int, int, bool, list[float]]:
    """BFGS from ``params``, resumed while the global search finds a nearer basin.

    The outer loop follows each location's warm basin (cheap, and smooth in the design);
    where a basin it does not follow becomes nearer, its objective overestimates the true
    ``f``.  At the end of each descent the design is read back as a user reads it
    (:func:`solver.synthesis.report.readable`) and searched globally
    (:func:`solver.nearest.global_nearest`); the descent goes on from the nearest points
    found while they are nearer, and the last search is the design's report.

    With ``options.bounds`` (:mod:`solver.synthesis.bounds`) the start is first pulled inside them
    (where that gives a better start of ``f + P``) and the descent minimises ``f + P``, the
    squared-hinge penalty; a descent that ends outside is resumed with the weight raised
    :data:`solver.synthesis.bounds.GROWTH` times, up to :data:`solver.synthesis.bounds.ROUNDS` times (the
    ``order`` term keeps its first weight: :data:`solver.synthesis.bounds.SOFT`).  The
    trace holds ``f + P``; the report, ``f`` alone (a global search of the design).

    Returns
    -------
    design, canonical params, near, iterations, evaluations, converged, trace
    """
    x = params
    iterations = evaluations = 0
    trace: list[float] = []
    converged = False
    centre = task.centroid

    limit = RUNAWAY_SIZE * task.spread
    offset = 0.0 if centre is None else float(np.linalg.norm(centre))

    # Measured from the task, not from the user's origin: a task far from it is no slider.
    # Every length's shift from the centre is at most 2 max|p| + |centre| (a line's nearest
    # point has two coordinates), which settles almost every iterate without the shift.
    reach_bound = (limit - offset) / 2 if task.spread > 0 and centre is not None else np.inf

    def runaway(p: Array) -> bool:  # asked only past reach_bound (solver.descent.bfgs.bfgs)
        # Without a centre (no translations: no lengths either) nothing runs away.
        return centre is not None and defects.reach(task.chain, centre, p) > limit

    cons = task.constraints
    weight = soft = 0.0
    if cons is not None:
        x, weight = _bounded_start(problem, cons, x)
        soft = weight
    budget = task.max_iterations
    stale_rounds = penalty_rounds = 0
    while True:
        metric = problem.gauss_newton_inverse(x) if task.mode == "refined" else None
        if metric is not None and cons is not None:
            metric = bounds.penalised_metric(cons, x, metric, weight, soft)
        if cons is None:
            out = problem.descend(x, max(budget - iterations, 1), metric, should_stop, runaway, reach_bound)
        else:
            out = bfgs(bounds.penalised(problem.objective(), cons, weight, soft), x, max(budget - iterations, 1),
                       should_stop=should_stop, inverse_hessian=metric, runaway=runaway, runaway_bound=reach_bound)
        converged = out.converged
        iterations += out.iterations
        evaluations += out.evaluations
        trace.extend(out.trace if not trace else out.trace[1:])
        design, x = readable(task, out.x, problem.branch)
        fresh = design_nearest(task, x, problem.branch)
        penalty = 0.0 if cons is None else cons.penalty(x, weight, soft)[0]
        stale = (task.mode == "refined" and np.isfinite(out.f) and stale_rounds < STALE_ROUNDS
                 and iterations < budget and fresh.objective + penalty < out.f * (1 - STALE_TOLERANCE))
        outside = (cons is not None and np.isfinite(out.f) and penalty_rounds < bounds.ROUNDS
                   and bool(cons.hard) and bool(cons.outside(x, cons.hard)))
        if not (stale or outside):
            break
        if stale:
            stale_rounds += 1
            problem.adopt(x, fresh)
            trace.append(fresh.objective + penalty)
        if outside:  # a stiffer penalty, and iterations to descend with it
            penalty_rounds += 1
            weight *= bounds.GROWTH
            budget = max(budget, iterations) + max(task.max_iterations // 2, 1)
    return design, x, fresh, iterations, evaluations, converged, trace


def run_start(task: Task | TaskGroup, index: int, should_stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Run start ``index`` of a task to convergence and report it.

    Returns
    -------
    dict
        JSON-able: ``index``, ``source`` ("guess", "exact", "algebraic", "random", or "none" for a slot
        past the seeds when ``starts_from`` has no "random"), ``objective`` (of ``design``,
        by a global search: what ``evaluate`` of that design gives), ``params`` (solver
        frame, scaled), ``branch``, ``design`` (user frame and units), ``nearest`` (its
        nearest points, from which :func:`~solver.synthesis.report.summarize` reports a
        distinct solution's locations), ``iterations``,
        ``evaluations``, ``converged``, ``trace`` (f at the start and after each iteration)
        and ``elapsed_s``; a :class:`~solver.synthesis.task.TaskGroup`'s also ``chain``
        (the member's) and ``member_index`` (the start's index in the member's task).
    """
    if isinstance(task, TaskGroup):  # a group's start is one of its members', named
        member, local = task.slots[index]
        sub = task.tasks[member]
        return run_start(sub, local, should_stop) | {"index": index, "chain": sub.chain.name,
                                                     "member_index": local}
    t0 = time.perf_counter()
    source = "guess" if index < len(task.guesses) else "random"
    try:
        params, branch, source = starts.start_with_source(task, index, run_start)
    except InfeasibleDesign as exc:
        if isinstance(exc, starts.NoSeedLeft):
            source = "none"
        return {"index": index, "source": source, "objective": None, "params": None, "branch": None,
                "design": None, "iterations": 0, "evaluations": 0, "converged": False,
                "trace": [], "elapsed_s": time.perf_counter() - t0, "error": str(exc)}
    problem = Problem(task, branch)
    design, canonical, near, iterations, evaluations, converged, trace = _descend(
        task, problem, params, should_stop)
    finite = bool(np.isfinite(near.objective))
    if finite and trace and trace[-1] != near.objective:
        trace.append(near.objective)  # the trace ends at the objective it reports
    return {
        "index": index,
        "source": source,
        "objective": near.objective if finite else None,
        "params": canonical.tolist(),
        "branch": branch,
        "design": design,
        "nearest": nearest_record(near) if finite else None,
        "iterations": iterations,
        "evaluations": evaluations,
        "converged": converged and finite,
        "trace": [v if np.isfinite(v) else None for v in trace],
        "elapsed_s": time.perf_counter() - t0,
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
