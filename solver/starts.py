"""Where the starts of a run begin: the user's guesses, seeded random designs, and closed
chains paired from a pool of fitted dyads.

Start ``i`` depends only on the task and ``(seed, i)``: the dyad pool is itself a seeded,
deterministic function of the task, computed once per task and process (:func:`dyad_pool`),
so a farmed run's chunks agree on it without sharing anything.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import replace
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from solver.bounds import bounds_of
from solver.chains import ClosedChain
from solver.errors import InfeasibleDesign
from solver.outer import bfgs
from solver.problem import Problem, Task

Array = NDArray[np.float64]

SAMPLE_TRIES = 20
"""Random designs drawn for one start before giving up on an assemblable one."""

DYAD_PRESTART_ITERATIONS = 40
"""Outer iterations fitting each dyad alone, for closed-chain starts beyond the pool's pairs."""

POOL_STARTS = 16
"""Open-chain starts fitted once per task; their distinct optima are paired into closed chains."""

POOL_SEED = 1 << 40
"""Pool start ``j`` draws from ``default_rng([seed, POOL_SEED + j])``, apart from the starts."""

POOL_SIZE = 8
"""Distinct pool dyads kept (best first): ``POOL_SIZE * (POOL_SIZE - 1)`` ordered pairs."""

PAIR_FROM_POOL = True
"""Closed-chain starts pair pool dyads (False: every start fits two random dyads alone; the
bench compares the two)."""

_POOLS: OrderedDict[str, list[tuple[float, Array]]] = OrderedDict()
_POOLS_KEPT = 8

RunStart = Callable[[Task, int], dict[str, Any]]


def _task_key(task: Task) -> str:
    h = hashlib.sha256()
    h.update(task.chain.name.encode())
    h.update(np.ascontiguousarray(task.q).tobytes())
    h.update(repr((task.length, task.mode, task.resolution, task.seed, task.max_iterations)).encode())
    given = bounds_of(task)  # bounded pool dyads descend with the bounds' penalty
    h.update(repr(None if given is None else given.model_dump(exclude_none=True)).encode())
    return h.hexdigest()


def dyad_pool(task: Task, run_start: RunStart) -> list[tuple[float, Array]]:
    """Distinct open-chain optima of a closed chain's task, best first: ``(objective, params)``.

    :data:`POOL_STARTS` seeded starts of the closed chain's dyad run on the same locations;
    two optima are one when their nearest points coincide.  Cached per task in this process.
    """
    key = _task_key(task)
    if key in _POOLS:
        _POOLS.move_to_end(key)
        return _POOLS[key]
    chain = task.chain
    assert isinstance(chain, ClosedChain)
    dyad_task = replace(task, chain=chain.dyad, guesses=[], random_starts=POOL_STARTS)
    found: list[tuple[float, Array, Array]] = []
    for j in range(POOL_STARTS):
        r = run_start(dyad_task, POOL_SEED + j)
        if r["objective"] is None:
            continue
        D = np.asarray(r["nearest"]["D"])
        if any(np.minimum(np.abs(D - d).max(1), np.abs(D + d).max(1)).max() < 1e-4 * (1 + np.abs(D).max())
               for _, _, d in found):
            continue
        found.append((float(r["objective"]), np.asarray(r["params"], dtype=float), D))
    found.sort(key=lambda item: item[0])
    pool = [(f, p) for f, p, _ in found[:POOL_SIZE]]
    _POOLS[key] = pool
    while len(_POOLS) > _POOLS_KEPT:
        _POOLS.popitem(last=False)
    return pool


def pairs(pool: list[tuple[float, Array]]) -> list[tuple[int, int]]:
    """Ordered pairs of distinct pool dyads (driving, driven), best combined fit first."""
    out = [(a, b) for a in range(len(pool)) for b in range(len(pool)) if a != b]
    out.sort(key=lambda ab: (pool[ab[0]][0] + pool[ab[1]][0], ab))
    return out


def _better_branch(task: Task, params: Array) -> tuple[float, int] | None:
    best: tuple[float, int] | None = None
    for branch in (1, -1):
        f = Problem(task, branch).fun(params)
        if np.isfinite(f) and (best is None or f < best[0]):
            best = (f, branch)
    return best


def start_design(task: Task, index: int, run_start: RunStart | None = None) -> tuple[Array, int]:
    """The design start ``index`` begins from: a user guess, a paired dyad, or a random draw.

    A closed chain's random start ``r`` takes the ``r``-th pair of the task's dyad pool (a good
    linkage is made of two good dyads, and distinct ones), on the branch where it lies nearer
    the task; past the pairs, two random dyads are each fitted alone first.  Spatial closed
    chains start from their spherical indicatrix instead (:func:`_start_from_indicatrix`).
    ``run_start`` is the driver's, needed for the pool and the indicatrix.
    """
    if index < len(task.guesses):
        return task.guesses[index]
    chain, fam = task.chain, task.chain.family
    rng = np.random.default_rng([task.seed, index])
    closed = isinstance(chain, ClosedChain)
    if closed and run_start is not None:
        if fam.indicatrix is not None:
            lifted = _start_from_indicatrix(task, index, fam.indicatrix, run_start)
            if lifted is not None:
                return lifted
        elif PAIR_FROM_POOL:
            pool = dyad_pool(task, run_start)
            order = pairs(pool)
            r = index - len(task.guesses)
            if r < len(order):
                a, b = order[r]
                params = np.concatenate([pool[a][1], pool[b][1]])
                found = _better_branch(task, params)
                if found is not None:
                    return params, found[1]
    best: tuple[float, Array, int] | None = None
    for _ in range(SAMPLE_TRIES):
        if closed:
            dyad_task = replace(task, chain=chain.dyad)
            params = np.concatenate([
                bfgs(Problem(dyad_task).objective(), fam.sample_dyad(rng, task.q), DYAD_PRESTART_ITERATIONS).x
                for _ in range(2)
            ])
            found = _better_branch(task, params)
            if found is not None and (best is None or found[0] < best[0]):
                best = (found[0], params, found[1])
        else:
            params = fam.sample_dyad(rng, task.q)
            f = Problem(task).fun(params)
            if np.isfinite(f):
                best = (f, params, 1)
        if best is not None:
            return best[1], best[2]
    raise InfeasibleDesign(f"start {index}: no assemblable design in {SAMPLE_TRIES} draws")


def _start_from_indicatrix(
    task: Task, index: int, indicatrix: ClosedChain, run_start: RunStart
) -> tuple[Array, int] | None:
    """A spatial closed chain's start: its spherical indicatrix fitted to the rotations (the
    real parts of the image points), then the lines placed by the family; None if that fails.

    By transference the rotations of a 4C are those of the spherical 4R of its directions,
    so this fixes every direction and twist before the translations are looked at; random
    4C starts reach the best far less often (bench/chains_bench.py).
    """
    sph = replace(task, chain=indicatrix, q=task.q[:, :4], guesses=[], length=1.0, centre=None,
                  spread=0.0, warnings=[])
    r = run_start(sph, index)
    if r["params"] is None:
        return None
    params = task.chain.family.from_spherical(np.asarray(r["params"]), task.q)
    if params is None or not np.isfinite(Problem(task, r["branch"]).fun(params)):
        return None
    return params, int(r["branch"])
