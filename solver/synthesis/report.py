"""Reports: a design's nearest points searched globally, and the distinct solutions of a run.

Every objective a result reports is the objective of the design it reports: a start's
nearest points are found by :func:`design_nearest` from the design exactly as the result gives
it (read back through the family's design model, as ``evaluate`` reads it), with a global
search of each location's nearest point.  :func:`summarize` only merges and de-duplicates
the starts, and makes the per-location report (:func:`location_rows`) of each distinct
solution from its start's recorded nearest points: the fan-in of a farmed run searches
nothing again but the motion test of exact tasks.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from solver.chains import ClosedChain
from solver.chains.protocol import Manifold
from solver.nearest import Nearest, global_nearest, nearest_points
from solver.shared import Array
from solver.synthesis import bounds, defects
from solver.synthesis.errors import error_summary, location_errors
from solver.synthesis.starts import seeds_report
from solver.synthesis.task import Task, TaskGroup, from_user, to_user

REACH_TOLERANCE = 0.01
"""A start 'reaches the best' when its objective is within 1% of the best one..."""

REACH_FLOOR = 1e-12
"""... or within this of it: on an exact task (best ~1e-25) 1% alone would mean nothing."""

SAME_POINT_TOLERANCE = 1e-5
"""Two solutions are one when their nearest image points agree to this (relative) distance."""

SAME_DESIGN_TOLERANCE = 1e-6
"""Two solutions whose canonical parameters agree to this (relative) difference are one
without the test of their manifolds away from the task (a tenth of
:data:`SAME_POINT_TOLERANCE`, with ``D`` of unit slope in the parameters): a hundredth of a
millisecond instead of two, for each of the duplicates that most starts of a large run are
(a 256-start spatial_cc fan-in spent 0.43 s in that test)."""

MAX_SOLUTIONS = 20
"""Distinct local optima reported, best first."""

MAX_DISTINCT = 1000
"""Distinct motions remembered for de-duplication, those outside the requirements included
(a start of a rejected motion must not come back as a new solution)."""


def design_nearest(task: Task, params: Array, branch: int) -> Nearest:
    """A design's nearest points to the task's locations, by a global search
    (:func:`solver.nearest.global_nearest`): what its reported objective is.

    Parameters
    ----------
    task : Task
    params : ndarray, shape (n_params,)
        The design in the solver's frame and units.
    branch : int
    """
    man: Manifold[Any] = task.chain.manifold(params, branch)
    return global_nearest(man, task.q, task.mode, task.resolution, task.spread)


def location_rows(task: Task, params: Array, branch: int, near: Nearest) -> list[dict[str, Any]]:
    """Per-location ``squared_distance``, ``distance``, named joints and errors of a design
    at its nearest points ``near`` (:func:`design_nearest`; ``near.sqdist``, shape (N,)).

    Returns
    -------
    rows : list of dict
        One per location; joints in degrees and the task's length unit; the position and
        angle errors of :func:`solver.synthesis.errors.location_errors` where the design
        assembles.
    """
    chain, fam = task.chain, task.chain.family
    x = near.joints
    if isinstance(chain, ClosedChain):
        x, _ = chain.open_joints(chain.manifold(params, branch), near.joints, near.branch)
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
    if np.all(np.isfinite(near.sqdist)):
        for row, errs in zip(rows, location_errors(fam, task.q, near.D, task.length)):
            row |= errs
    return rows


def design_report(task: Task, params: Array, branch: int) -> tuple[list[dict[str, Any]], Nearest]:
    """A design's :func:`location_rows` and the nearest points they are of
    (:func:`design_nearest`)."""
    near = design_nearest(task, params, branch)
    return location_rows(task, params, branch, near), near


def readable(task: Task, params: Array, branch: int) -> tuple[dict[str, Any], Array]:
    """The design a user reads (user's frame and units), and the solver-frame parameters
    that reading it back gives: the ones its reported objective belongs to."""
    chain, fam = task.chain, task.chain.family
    design = fam.design(to_user(task, params), chain.closed, branch, task.length)
    model = fam.design_model(chain.closed).model_validate(design)
    canonical, _ = from_user(task, *fam.params_from_design(model, chain.closed, task.length))
    return design, canonical


DRIVEN_TOLERANCE = 1e-16
"""The fit's poses lie on another driving's manifold when the inner search, aimed at them,
ends within this squared distance of each (image units, about 1e-8 in each coordinate)."""


def _nearest_driven(task: Task, driven: Manifold[ClosedChain], near: Nearest,
                    sqdist: Array) -> tuple[Manifold[ClosedChain], Nearest]:
    """A driving's manifold and its nearest points on the task.

    The linkage is the same, so the fit's nearest poses ``near.D`` lie on the driven
    manifold too: the inner search aimed at them (a distance of zero, which the outer loop's
    grid finds, a quarter of the global search's cost) gives their joints there, and the
    distances to the task stay the fit's (``sqdist``).  Where its crank turns fully round, each branch is
    a circuit, and which of them holds the poses is not the fit's branch (the swap changes
    the follower's side): both are searched.  Should the poses not be found (a pose at a
    dead point of the new input), the task is searched afresh, globally.
    """
    chain = driven.chain
    options = [driven]
    if chain.circuit_arcs(driven)[0].size == 0:
        options.append(chain.manifold(driven.params, -driven.branch))
    found = [(m, nearest_points(m, near.D, "refined", task.resolution)) for m in options]
    m, hit = min(found, key=lambda f: f[1].objective)
    if np.all(hit.sqdist <= DRIVEN_TOLERANCE):
        # |D_hit - s_hit D_fit| = 0 and |D_fit - s_fit q| = d: the sign of q is s_hit s_fit.
        return m, Nearest(hit.joints, hit.sign * near.sign, hit.D, sqdist, hit.branch)
    searched = [(m, global_nearest(m, task.q, task.mode, task.resolution, task.spread)) for m in options]
    return min(searched, key=lambda f: f[1].objective)


def assess(task: Task, params: Array, branch: int, near: Nearest, sqdist: Array,
           design: dict[str, Any]) -> dict[str, Any]:
    """A solution's ``defects``, ``degeneracy`` and ``degenerate`` (:mod:`solver.synthesis.defects`),
    simulated on the design in the solver's frame, and ``why_not_buildable``.

    A closed chain is assessed in each of its :attr:`~solver.chains.ClosedChain.drivings`
    (``drivings``: per input, ``buildable`` and its ``defects``) and reported in ``driving``:
    the first within ``options.bounds`` (whose transmission angle is the driving's) that
    meets ``options.require``, else the first buildable one, else the fit's (``"O"``); so
    ``require`` asks whether the linkage can be driven so, from any of its inputs (a slider
    four-bar's slider too, read off the same circuits: :func:`defects.input_defects`).
    Another driving's nearest points are the fit's poses, at their joints on its own
    manifold (:func:`_nearest_driven`).
    """
    chain = task.chain
    man: Manifold[Any] = chain.manifold(params, branch)
    limits = getattr(getattr(task.request, "options", None), "degenerate", None)
    require = requirements(task)

    def one(driven: Manifold, near: Nearest, sqdist: Array, design: dict[str, Any],
            driving: str = "O") -> dict[str, Any]:
        report = defects.defects(driven, task.q, near, sqdist, task.spread, design, task.length, driving)
        degen = defects.degeneracy(chain, task.q, driven.params, task.spread, design,
                                   report.get("task_travel_deg"), limits, report.get("task_travel"), task.length)
        return {"defects": report, "degeneracy": degen, "degenerate": degen["degenerate"],
                "why_not_buildable": defects.why_not_buildable(report)}

    if not isinstance(chain, ClosedChain):
        return one(man, near, sqdist, design)
    found: dict[str, dict[str, Any]] = {}
    for driving in chain.drivings:
        driven = chain.driven(man, driving)
        if driven is man:  # the crank, or another joint of the same circuits (a slider's)
            found[driving] = one(man, near, sqdist, design, driving)
            continue
        driven, other = _nearest_driven(task, driven, near, sqdist)
        user = chain.family.design(to_user(task, driven.params), True, driven.branch, task.length)
        found[driving] = one(driven, other, other.sqdist, user)

    cons = task.constraints

    def preference(driving: str) -> tuple[bool, bool, bool, int]:
        f = found[driving]
        # A bound on the transmission angle is read off the driving's own motion.
        outside = cons is not None and not cons.report(params, f["defects"])["within"]
        return (outside, bool(defects.unmet(require, f["defects"], f["degenerate"])),
                not f["defects"]["buildable"], chain.drivings.index(driving))

    chosen = min(found, key=preference)
    return found[chosen] | {"driving": chosen, "drivings": [
        {"driving": d, "buildable": f["defects"]["buildable"], "defects": f["defects"],
         "why_not_buildable": f["why_not_buildable"], "degenerate": f["degenerate"]}
        for d, f in found.items()]}


def options_of(task: Task) -> dict[str, Any]:
    """The options a result reports: those that reproduce its objectives, and the limits
    that named its degenerate solutions, so that ``evaluate`` of a solution with them gives
    its report again."""
    limits = getattr(getattr(task.request, "options", None), "degenerate", None)
    return task.options | ({"degenerate": limits.model_dump()} if limits is not None else {})


def request_of(task: Task) -> dict[str, Any] | None:
    """The validated request a result answers, as JSON (None for a task built without one):
    a result then holds its task, so it can be drawn, and solved again, on its own."""
    dump = getattr(task.request, "model_dump", None)
    return None if dump is None else dump(mode="json", exclude_none=True)


def requirements(task: Task) -> list[str]:
    """The request's ``options.require`` (none for a task built without options)."""
    return list(getattr(getattr(task.request, "options", None), "require", None) or [])


def _near_points(motions_D: Array, D: Array) -> Array:
    """Which known motions put the same nearest points on the task as ``D`` (sign-blind).

    Parameters
    ----------
    motions_D : ndarray, shape (M, N, k)
        The nearest image points of the M motions met so far.
    D : ndarray, shape (N, k)
        Those of the design being placed.

    Returns
    -------
    ndarray of bool, shape (M,)
        ``max_i min(|Dm_i - D_i|_inf, |Dm_i + D_i|_inf) <= SAME_POINT_TOLERANCE (1 + |Dm|_inf)``:
        one array operation for all M instead of M small ones (a 256-start fan-in made 4228).
    """
    diff = np.minimum(np.abs(motions_D - D).max(2), np.abs(motions_D + D).max(2)).max(1)
    return diff <= SAME_POINT_TOLERANCE * (1.0 + np.abs(motions_D).max((1, 2)))


def _same_motion(task: Task, a: tuple[Array, int, Nearest], b: tuple[Array, int, Nearest]) -> bool:
    """Whether two designs ``(params, branch, nearest points)`` that put the same nearest
    points on the task (:func:`_near_points`) guide the body alike.

    Exact tasks (five locations) pass that test for every exact solution, so then points of
    ``a``'s manifold away from the task (its nearest joints shifted) must lie on ``b``'s
    manifold.
    """
    (pa, ba, na), (pb, bb, _) = a, b
    scale = 1.0 + np.abs(na.D).max()
    if ba == bb and np.abs(pa - pb).max() <= SAME_DESIGN_TOLERANCE * (1.0 + np.abs(pa).max()):
        return True  # one canonical design (readable() canonicalises every start's)
    chain = task.chain
    shift = np.where(chain.angles, 0.5, 0.0)
    joints = np.concatenate([na.joints + shift, na.joints - shift])
    branch = None if na.branch is None else np.concatenate([na.branch, na.branch])
    points, valid = chain.manifold(pa, ba).evaluate(joints, 0, branch)
    if not valid.any():
        return True
    far = nearest_points(chain.manifold(pb, bb), points[valid], task.mode, task.resolution)
    return bool(np.sqrt(far.sqdist.max()) <= SAME_POINT_TOLERANCE * scale)


def nearest_record(near: Nearest) -> dict[str, Any]:
    """A start's nearest points as JSON: what :func:`summarize` needs of them, the
    per-location report of a distinct solution included (:func:`location_rows`, made from
    them there, not for every start)."""
    return {"joints": near.joints.tolist(), "sign": near.sign.tolist(), "D": near.D.tolist(),
            "sqdist": near.sqdist.tolist(), "branch": None if near.branch is None else near.branch.tolist()}


def _nearest(start: dict[str, Any]) -> Nearest:
    """A start's recorded nearest points (:func:`nearest_record`)."""
    record = start["nearest"]
    joints = np.asarray(record["joints"], dtype=float)
    D = np.asarray(record["D"], dtype=float)
    branch = None if record["branch"] is None else np.asarray(record["branch"], dtype=float)
    # A record written before the records held ``sqdist`` (a synthesis farmed across an
    # upgrade) has it in its per-location rows.
    sqdist = record.get("sqdist") or [row["squared_distance"] for row in start["locations"]]
    return Nearest(joints, np.asarray(record["sign"], dtype=float), D, np.asarray(sqdist, dtype=float), branch)


Appraisal = tuple[list[dict[str, Any]], dict[str, Any]]
"""What the merge computes of a distinct solution: its per-location rows
(:func:`location_rows`) and its :func:`assess` report."""


def appraise(task: Task, start: dict[str, Any]) -> Appraisal:
    """A start's :data:`Appraisal`, from its record alone (:func:`nearest_record`): the
    same whoever computes it, and most of a merge's time (a 256-start planar_4r's 20
    distinct solutions: 55 of its 63 ms)."""
    params, near = np.asarray(start["params"]), _nearest(start)
    rows = location_rows(task, params, start["branch"], near)
    return rows, assess(task, params, start["branch"], near, near.sqdist, start["design"])


class _Motions:
    """The distinct motions met so far, each as ``(params, branch, nearest points)``, in
    the order they were added."""

    def __init__(self, task: Task) -> None:
        self._task = task
        self._known: list[tuple[Array, int, Nearest]] = []
        self._D: Array | None = None  # their nearest image points, (M, N, k)

    def __len__(self) -> int:
        return len(self._known)

    def find(self, params: Array, branch: int, near: Nearest) -> int | None:
        """The position of the known motion that this design's is (:func:`_same_motion`),
        if any."""
        if self._D is None:
            return None
        this = (params, branch, near)
        for k in np.flatnonzero(_near_points(self._D, near.D)):
            if _same_motion(self._task, self._known[k], this):
                return int(k)
        return None

    def add(self, params: Array, branch: int, near: Nearest) -> None:
        """Remember a new motion."""
        self._known.append((params, branch, near))
        self._D = near.D[None] if self._D is None else np.concatenate([self._D, near.D[None]])


def representatives(task: Task, start_results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The starts whose :func:`appraise` a :func:`summarize` of these results computes,
    best first: the best start of each distinct motion, the first :data:`MAX_SOLUTIONS`
    (as though each met the requirements and bounds, which only their appraisals tell).

    A merge of these results and a few more needs most of the same ones: a farm's worker
    whose chunk ends while another runs a synthesis' last starts computes them meanwhile
    (:mod:`worker.jobs`), and the merge that follows reads them.
    """
    done = sorted((r for r in start_results if r["objective"] is not None),
                  key=lambda r: (r["objective"], r["index"]))
    motions, chosen = _Motions(task), []
    for r in done:
        params, near = np.asarray(r["params"]), _nearest(r)
        if motions.find(params, r["branch"], near) is None:
            motions.add(params, r["branch"], near)
            chosen.append(r)
            if len(chosen) >= MAX_SOLUTIONS:
                break
    return chosen


def summarize_group(group: TaskGroup, start_results: list[dict[str, Any]], elapsed_s: float) -> dict[str, Any]:
    """A group's result: each member's :func:`summarize` of its own starts, merged.

    The solutions of every member are ranked together by objective (the first
    :data:`MAX_SOLUTIONS`), each naming its ``chain``, with the defects, degeneracy and
    bounds of its member's report; ``starts`` are counted over all members (``reached_best``:
    the starts that reached the overall best), ``traces`` and solutions' ``starts`` carry
    the group's start indices, and ``members`` gives each member's best objective and start
    counts.
    """
    by_member: list[list[dict[str, Any]]] = [[] for _ in group.tasks]
    for r in start_results:
        by_member[group.slots[r["index"]][0]].append(r)
    parts = []
    for k, (task, results) in enumerate(zip(group.tasks, by_member)):
        index = {r["member_index"]: r["index"] for r in results}
        part = summarize(task, [r | {"index": r["member_index"]} for r in results], elapsed_s)
        for sol in part["solutions"]:
            sol["chain"] = task.chain.name
            sol["starts"] = [index[j] for j in sol["starts"]]
        for t in part["traces"]:
            t["index"] = index[t["index"]]
        parts.append((k, part))
    solutions = sorted((s for _, p in parts for s in p["solutions"]), key=lambda s: (s["objective"], s["starts"][0]))
    solutions = [dict(s, rank=i + 1) for i, s in enumerate(solutions[:MAX_SOLUTIONS])]
    best = solutions[0] if solutions else None
    reached = 0
    if best is not None:
        limit = best["objective"] * (1 + REACH_TOLERANCE) + REACH_FLOOR
        reached = sum(p["starts"]["reached_best"] for _, p in parts
                      if p["best"] is not None and p["best"]["objective"] <= limit)
    counts = ("total", "converged", "failed", "outside_requirements", "outside_bounds")
    first = parts[0][1]
    return {
        "chain": group.name,
        "best": best,
        "solutions": solutions,
        "starts": {name: sum(p["starts"][name] for _, p in parts) for name in counts} | {
            "reached_best": reached,
            "median_time_s": float(np.median([r["elapsed_s"] for r in start_results])) if start_results else 0.0},
        "members": [{"chain": group.tasks[k].chain.name,
                     "best_objective": None if p["best"] is None else p["best"]["objective"],
                     "starts": p["starts"]} for k, p in parts],
        "traces": sorted((t for _, p in parts for t in p["traces"]), key=lambda t: t["index"]),
        "seed": group.seed,
        "options": first["options"],
        "require": first["require"],
        "bounds": first["bounds"],
        "warnings": list(dict.fromkeys(w for _, p in parts for w in p["warnings"])),
        "seeds": {group.tasks[k].chain.name: p["seeds"] for k, p in parts},
        "elapsed_s": elapsed_s,
    }


def summarize(task: Task | TaskGroup, start_results: list[dict[str, Any]], elapsed_s: float,
              appraised: Callable[[dict[str, Any]], Appraisal] | None = None) -> dict[str, Any]:
    """Merge start results (any order) into the run's result; nothing is searched again.

    ``appraised`` gives a start's :func:`appraise` where another process may have computed
    it already (a farm's workers, :func:`representatives`); it is that function by default,
    and a group's members always use it (their starts are numbered anew).

    Solutions outside ``options.require`` or ``options.bounds`` are dropped and counted
    (``starts.outside_requirements``, ``starts.outside_bounds``: a start outside both counts
    in both); each kept one carries ``bounds``: ``within`` and the ``violated`` ones
    (:meth:`solver.synthesis.bounds.Constraints.report`).

    The result holds its ``request`` (:func:`request_of`), ``best``, the ranked distinct
    ``solutions``, the ``starts`` counts,
    every start's convergence trace (``traces``: the objective per iteration), the options
    that reproduce the objectives, and ``warnings``.  Distinct solutions are told apart by
    their motion, not their parameters: two starts are one solution when their nearest image
    points coincide, which is blind to the parameterisation's symmetries (a pivot's two
    descriptions, a crank of length ``-a``).
    """
    if isinstance(task, TaskGroup):
        return summarize_group(task, start_results, elapsed_s)
    if appraised is None:
        appraised = functools.partial(appraise, task)
    results = sorted(start_results, key=lambda r: r["index"])
    done = [r for r in results if r["objective"] is not None]
    done.sort(key=lambda r: (r["objective"], r["index"]))
    require = requirements(task)
    cons = task.constraints
    solutions: list[dict[str, Any]] = []
    # Every distinct motion met so far (the rejected ones too): its solution or None, and
    # whether it failed the requirements and the bounds.
    motions = _Motions(task)
    verdicts: list[tuple[dict[str, Any] | None, bool, bool]] = []  # each motion's: solution, failed, out
    outside = outside_bounds = 0
    accepted: list[dict[str, Any]] = []  # start results whose motion meets the requirements
    for r in done:
        params, near = np.asarray(r["params"]), _nearest(r)
        known = motions.find(params, r["branch"], near)
        if known is None:
            if len(solutions) >= MAX_SOLUTIONS or len(motions) >= MAX_DISTINCT:
                continue
            rows, found = appraised(r)
            within = {"within": True, "violated": []} if cons is None else cons.report(params, found["defects"])
            failed = bool(defects.unmet(require, found["defects"], found["degenerate"]))
            out = not within["within"]
            sol: dict[str, Any] | None = None
            if not (failed or out):
                sol = {"objective": r["objective"], "design": r["design"],
                       "locations": rows, "errors": error_summary(rows),
                       "starts": []} | found | {"bounds": within}
                solutions.append(sol)
            motions.add(params, r["branch"], near)
            verdicts.append((sol, failed, out))
        else:
            sol, failed, out = verdicts[known]
        if sol is None:
            outside += failed
            outside_bounds += out
        else:
            sol["starts"].append(r["index"])
            accepted.append(r)
    best = solutions[0] if solutions else None
    reached = 0
    if best is not None:
        limit = best["objective"] * (1 + REACH_TOLERANCE) + REACH_FLOOR
        reached = sum(1 for r in accepted if r["objective"] <= limit)
    warnings = list(task.warnings)
    if require and best is None and done:
        warnings.append(f"no start ended in a solution that meets {', '.join(require)} "
                        f"({outside} of {len(done)} ended outside them): try more starts")
    if cons is not None and best is None and done:
        warnings.append(f"no start ended in a solution within the bounds ({outside_bounds} of "
                        f"{len(done)} ended outside them): try more starts or wider bounds")
    given = bounds.bounds_of(task)
    return {
        "chain": task.chain.name,
        "request": request_of(task),
        "best": best,
        "solutions": [dict(s, rank=i + 1) for i, s in enumerate(solutions)],
        "starts": {
            "total": len(results),
            "converged": sum(1 for r in results if r["converged"]),
            "failed": sum(1 for r in results if r["objective"] is None),
            "reached_best": reached,
            "outside_requirements": outside,
            "outside_bounds": outside_bounds,
            "median_time_s": float(np.median([r["elapsed_s"] for r in results])) if results else 0.0,
        },
        "traces": [{"index": r["index"], "trace": r["trace"]} for r in results],
        "seed": task.seed,
        "options": options_of(task),
        "require": require,
        "bounds": None if given is None else given.model_dump(exclude_none=True),
        "warnings": warnings,
        "seeds": seeds_report(task, results),
        "elapsed_s": elapsed_s,
    }
