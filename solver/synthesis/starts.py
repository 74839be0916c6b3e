"""Where the starts of a run begin: the user's guesses, exact five-location seeds, seeded
random designs, and closed chains paired from a pool of fitted dyads.

Start ``i`` depends only on the task and ``(seed, i)``: the exact seeds and the dyad pool
are themselves deterministic functions of the task, computed once per task and process
(:func:`task_seeds`, :func:`dyad_pool`), so a farmed run's chunks agree on them without
sharing anything.

Order of the starts: the guesses; then the seeds of each seeded source ``options.starts_from``
names, in its order (``"exact"``: Burmester's dyads of subsets of five, for spatial chains
those of the rotations with lines fitted to all locations; ``"algebraic"``: the dyads of a
pencil of quadrics fitted to all locations), best fit to the whole task first:
an open chain's dyads, a closed chain's pairs of dyads of one group (from an exact subset,
a 4R through those five locations exactly); then random starts if it names ``"random"`` (a
closed chain's: pairs from its dyad pool; a spatial one's: the first
:data:`LIFTED_AFTER_PAIRS` pairs, each two dyads once, then starts lifted from its
spherical indicatrix).
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import numpy as np

from solver.chains import ClosedChain
from solver.descent.bfgs import bfgs
from solver.errors import InfeasibleDesign
from solver.shared import Array
from solver.synthesis import defects
from solver.synthesis.bounds import bounds_of
from solver.synthesis.task import Problem, Task, TaskGroup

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

UNORDERED_PAIRS = True
"""A spatial 4C pairs each two pool dyads once, driven from whichever side fits the task
better (False: (a, b) and (b, a) are two starts, the bench's baseline).  Both orders are
the same linkage, the same constraint manifold, so the second order spent a start on a
design already tried; their branches differ, hence the better of the two."""

FOUR_R_UNORDERED_PAIRS = False
""":data:`UNORDERED_PAIRS` for a planar or spherical 4R: off, as it did not help there (64
starts of the examples reached the best 13 and 40 times with it, 14 and 41 without;
``bench/chains_bench.py``, ``unordered-pairs``)."""

LIFTED_AFTER_PAIRS = POOL_SIZE * (POOL_SIZE - 1) // 2
"""A spatial closed chain's first random starts pair its dyad pool (as a 4R's do), this
many (every unordered pair), best combined fit first; its lifted starts
(:func:`_start_from_indicatrix`) follow (0: lifted starts only, the bench's baseline).
A good 4C is two good CC dyads as a 4R is two good RR dyads; on the 4C's example the 4
distinct dyads of its pool gave 6 pairs, and with the 8 seeds before them 32 starts
reached the best 0.28 of the time, 0.22 lifted only (``bench/chains_bench.py``)."""

PAIR_FROM_POOL = True
"""Closed-chain starts pair pool dyads (False: every start fits two random dyads alone; the
bench compares the two)."""

SLIDER_POOL = False
"""A slider four-bar's pooled starts pair a pool crank with a slider dyad fitted for that
start alone (False), or with a second pool, of slider dyads (True: the bench's baseline).
A slider dyad alone has few optima (on examples/planar_rrrp.json every fit but the
runaways ended at one), so its pool cost 16 descents to give one dyad, two pairs in all."""

SEED_SUBSETS = 6
"""Subsets of five locations solved exactly per task (up to 24 planar and 36 spherical
dyads); the algebra costs about 3 ms a subset (bench/seeds_bench.py)."""

SEED_STARTS = 8
"""Exact seeds kept as starts, best objective on the whole task first: a seed's fit to all
the locations foretells its descent (the best quarter of the paper's task's seeds reached
the best four times as often as the rest)."""

SEED_SIZE = 20.0
"""An exact dyad with a length beyond this many task spreads is no seed: a near-slider,
whose descent :data:`solver.synthesis.multistart.RUNAWAY_SIZE` would cut short."""

POOL_REACH = SEED_SIZE
"""A pool dyad reaching farther than this many task spreads is no pool dyad: a near-slider
whose pairs run away at once (on the paper's planar_4r task two of the six pool optima
reached over 100 spreads, and their 18 pairs of 30 ended within two iterations, each
paying a global search on a grid as fine as the design is large); inf keeps every optimum
(``bench/chains_bench.py`` compares the two)."""

FOUR_R_SEED_SUBSETS = 24
"""Subsets of five solved per task for a 4R's seeds (:func:`seed_subsets`): a 4R seed is a
pair of one subset's dyads and its fit to the whole task ranks it, so more subsets give
more good seeds to rank.  On the paper's task the best 32 seeds of 24 subsets reached the
best 10 times, where the 8 of six subsets reached it 3 times and the dyad pool's pairs
after them 3 times in 24, at about twice a seed's time per start (``bench/chains_bench.py``,
``six-subsets``); their scoring is compiled (:func:`_branch_scorer`)."""

FOUR_R_SEED_STARTS = 32
"""Exact seeds kept as a 4R's starts, best objective on the whole task first: the dyad
pool's pairs follow them."""

SPATIAL_FOUR_R_SEEDS = True
"""A spatial 4C takes a 4R's seeds (:data:`FOUR_R_SEED_SUBSETS`, :data:`FOUR_R_SEED_STARTS`),
pairs of the CC dyads of one subset's spherical solutions with their lines fitted (False:
an open chain's counts, the bench's baseline).  On its example 32 starts reached the best
0.38 of the time so, 0.22 before (``lifted-only``); on a known 4C's exact motion 0.28
(0.25) and on that motion with noise 0.38 (0.31), each start cheaper too: the median 0.38
to 0.67 of before (``bench/chains_bench.py --known --cpu``)."""

SUBSET_SEED = 1 << 41
""":func:`seed_subsets` draws its further subsets from ``default_rng([SUBSET_SEED, n])``."""

V = TypeVar("V")

_POOLS: OrderedDict[str, list[tuple[float, Array]]] = OrderedDict()
_KEPT = 8
"""Tasks whose seeds, and dyad pools, this process keeps (the latest used): a worker runs
chunks of many syntheses in one process (``worker.main`` runs small ones in a thread)."""


def _keep(cache: OrderedDict[str, V], key: str, value: V) -> V:
    """Store ``value`` in one of this process' caches as the latest, dropping the oldest
    past :data:`_KEPT`."""
    cache[key] = value
    cache.move_to_end(key)
    while len(cache) > _KEPT:
        cache.popitem(last=False)
    return value

RunStart = Callable[[Task, int], dict[str, Any]]


class NoSeedLeft(InfeasibleDesign):
    """A start slot past the seeds when ``starts_from`` has no ``"random"``."""


def _task_key(task: Task) -> str:
    h = hashlib.sha256()
    h.update(task.chain.name.encode())
    h.update(np.ascontiguousarray(task.q).tobytes())
    h.update(repr((task.length, task.mode, task.resolution, task.seed, task.max_iterations,
                   task.starts_from)).encode())
    given = bounds_of(task)  # bounded pool dyads descend with the bounds' penalty
    h.update(repr(None if given is None else given.model_dump(exclude_none=True)).encode())
    return h.hexdigest()


# -- exact seeds -------------------------------------------------------------------------------
@dataclass
class Seeds:
    """A task's exact seeds and where they came from.

    Attributes
    ----------
    starts : list of (params, branch, source)
        Seeded start designs in the solver's frame, best objective on the whole task first.
    subsets : list of dict
        Per group of locations solved: its ``source`` (``"exact"``: a subset of five;
        ``"algebraic"``: all), its ``locations`` (indices) and the real ``dyads`` it gave,
        before the size filter and de-duplication.
    """

    starts: list[tuple[Array, int, str]] = field(default_factory=list)
    subsets: list[dict[str, Any]] = field(default_factory=list)


_SEEDS: OrderedDict[str, Seeds] = OrderedDict()


def spread_subsets(n: int, count: int = SEED_SUBSETS) -> list[list[int]]:
    """Up to ``count`` distinct subsets of five of ``n`` locations, each spread over the task.

    Each subset is grown by farthest-point sampling in the order the locations are given
    (the next location is the one farthest, in that order, from those chosen), which is
    the order of the motion; the subsets differ in where they begin, the ends of the
    motion first.  Spreading in image space instead depends on the frame and the length:
    with the paper's length 1 the translations dominated, the subsets crowded at one end
    of the motion, and their seeds reached the best a third as often (bench/seeds_bench.py).

    Returns
    -------
    list of list of int
        Sorted location indices, five each (one subset when ``n == 5``).
    """
    order = np.arange(n)
    dist = np.abs(order[:, None] - order[None]).astype(float)
    out: list[list[int]] = []
    for first in np.argsort(-dist.sum(1), kind="stable"):
        chosen = [int(first)]
        while len(chosen) < 5:
            near = dist[:, chosen].min(1)
            near[chosen] = -1.0
            chosen.append(int(np.argmax(near)))
        subset = sorted(chosen)
        if subset not in out:
            out.append(subset)
        if len(out) == count:
            break
    return out


def seed_subsets(n: int, count: int) -> list[list[int]]:
    """:func:`spread_subsets`, then further distinct subsets of five drawn at random
    (``default_rng([SUBSET_SEED, n])``, a function of ``n`` alone) until there are ``count``
    of them or none is left.

    Returns
    -------
    list of list of int
        Sorted location indices, five each.
    """
    out = spread_subsets(n, count)
    total = math.comb(n, 5)
    rng = np.random.default_rng([SUBSET_SEED, n])
    seen = {tuple(s) for s in out}
    while len(out) < min(count, total):
        subset = tuple(sorted(int(i) for i in rng.choice(n, 5, replace=False)))
        if subset not in seen:
            seen.add(subset)
            out.append(list(subset))
    return out


def _four_r(task: Task) -> bool:
    """A closed chain of two like dyads (a planar or spherical 4R; a spatial 4C unless
    :data:`SPATIAL_FOUR_R_SEEDS` is off): no slider four-bar (its dyads differ)."""
    chain = task.chain
    return (isinstance(chain, ClosedChain) and chain.dyad2 is chain.dyad
            and (SPATIAL_FOUR_R_SEEDS or chain.family.indicatrix is None))


SEED_SOURCES = ("exact", "algebraic")
"""The seeded sources of ``starts_from``; a family gives the dyads of those it has
(:meth:`Family.seed_dyads <solver.chains.protocol.Family.seed_dyads>`)."""


def _dyad_groups(task: Task, source: str) -> list[tuple[list[int], list[Array]]]:
    """The dyads of one seeded source, by the locations they came from: for ``"exact"``
    each of :func:`spread_subsets` with its exact dyads, for ``"algebraic"`` all locations
    with the fitted pencil's dyads; empty where the family has no such source."""
    fam = task.chain.family
    if source not in fam.seed_sources:
        return []
    if source == "exact":
        subsets = (seed_subsets(len(task.q), FOUR_R_SEED_SUBSETS) if _four_r(task)
                   else spread_subsets(len(task.q)))
        # A family that solves many subsets at once (Burmester's, batched) says so by
        # seed_dyads_many; the others are asked subset by subset.
        many = getattr(fam, "seed_dyads_many", None)
        groups = (many(source, task.q, subsets) if many is not None
                  else [fam.seed_dyads(source, task.q, subset) for subset in subsets])
        return list(zip(subsets, groups))
    every = list(range(len(task.q)))
    return [(every, fam.seed_dyads(source, task.q, every))]


def _seen(params: Array, found: list[Array]) -> bool:
    """Whether ``params`` agrees with one of ``found`` (each of its shape) to 1e-7 of that one's size."""
    if not found:
        return False
    P = np.asarray(found)
    return bool((np.abs(P - params).max(1) <= 1e-7 * (1 + np.abs(P).max(1))).any())


def task_seeds(task: Task) -> Seeds:
    """A task's seeded starts, from the dyads of each seeded source ``starts_from`` names
    (``"exact"``, ``"algebraic"``), in its order.

    An open chain's seeds are those dyads; a closed chain's are the pairs of two dyads of
    one group (driving, driven; for ``"exact"`` one subset of five), on the branch that fits
    the task better: from an exact subset, a 4R that passes those five locations exactly
    (Burmester's five-location four-bar).  Dyads longer than :data:`SEED_SIZE` spreads are
    dropped, each source's seeds ranked by their objective on the whole task and its
    :data:`SEED_STARTS` best kept (a 4R's :data:`FOUR_R_SEED_STARTS`, of
    :data:`FOUR_R_SEED_SUBSETS` subsets); two are one when their parameters agree to 1e-7
    (Burmester's dyads come in one canonical form, :mod:`solver.chains.rotary.burmester`).  Cached per
    task in this process.
    """
    fam = task.chain.family
    sources = [s for s in task.starts_from if s in fam.seed_sources]
    if not sources:
        return Seeds()
    key = _task_key(task)
    if key in _SEEDS:
        _SEEDS.move_to_end(key)
        return _SEEDS[key]
    closed = isinstance(task.chain, ClosedChain)
    centre = task.centroid
    limit = SEED_SIZE * task.spread if task.spread > 0 and centre is not None else np.inf
    # Seeds are scored by the refined search whatever the task's mode: the same distances,
    # found in milliseconds where the paper's fine grid takes a fraction of a second.
    scoring = replace(task, mode="refined", resolution=None)
    score = _branch_scorer(scoring)
    kept = FOUR_R_SEED_STARTS if _four_r(task) else SEED_STARTS
    seeds = Seeds()
    for source in sources:
        found: list[tuple[float, Array, int]] = []
        for locations, dyads in _dyad_groups(task, source):
            seeds.subsets.append({"source": source, "locations": locations, "dyads": len(dyads)})
            # A slider four-bar pairs the crank's seeds with its driven chain's of the same locations.
            chain = task.chain
            other = chain.dyad2 if isinstance(chain, ClosedChain) and chain.dyad2 is not chain.dyad else None
            driven = None if other is None else other.family.seed_dyads(source, task.q, locations)
            if centre is not None and np.isfinite(limit):  # measured from the task, not from the user's origin
                dyads = [p for p in dyads if defects.reach(chain, centre, p) <= limit]
                if other is not None and driven is not None:
                    driven = [p for p in driven if defects.reach(other, centre, p) <= limit]
            if closed and driven is not None:
                candidates = [np.concatenate([a, b]) for a in dyads for b in driven]
            elif closed:
                candidates = [np.concatenate([a, b]) for i, a in enumerate(dyads) for b in dyads[i + 1:]]
            else:
                candidates = dyads
            for params in candidates:
                if _seen(params, [p for _, p, _ in found]):
                    continue
                if closed:
                    better = _better_branch(scoring, params, score)
                    if better is not None:
                        found.append((better[0], params, better[1]))
                    continue
                # A fresh problem per seed: a refining chain's (spatial) warm start from the
                # previous seed's nearest points would score this one in the wrong basin.
                f = Problem(scoring).fun(params)
                if np.isfinite(f):
                    found.append((f, params, 1))
        found.sort(key=lambda item: item[0])
        seeds.starts.extend((p, branch, source) for _, p, branch in found[:kept])
    return _keep(_SEEDS, key, seeds)


def seeds_report(task: Task, results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The result's ``seeds``: ``from`` (``starts_from``), the ``subsets`` solved (source,
    locations and the real ``dyads`` each gave), the indices of the ``seeded_starts`` by
    source, and ``unavailable``: the seeded sources named that the chain has not (spherical
    and spatial ones have no ``"algebraic"``).  None for a chain with no seeded
    source when the request left ``starts_from`` to its default."""
    fam = task.chain.family
    named = [s for s in task.starts_from if s in SEED_SOURCES]
    available = [s for s in named if s in fam.seed_sources]
    options = getattr(task.request, "options", None)
    if not available and "starts_from" not in getattr(options, "model_fields_set", ()):
        return None
    out: dict[str, Any] = {
        "from": list(task.starts_from),
        "subsets": task_seeds(task).subsets,
        "seeded_starts": {source: sorted(r["index"] for r in results if r.get("source") == source)
                          for source in available},
    }
    if len(available) < len(named):
        out["unavailable"] = [s for s in named if s not in available]
    return out


def _pool_key(task: Task, dyad: Any) -> str:
    """A pool's cache key: the task's for its dyad chain, so that the closed chains of one
    request (a group's) share one pool of each dyad type."""
    return "pool:" + _task_key(replace(task, chain=dyad))


def dyad_pool(task: Task, run_start: RunStart, second: bool = False) -> list[tuple[float, Array]]:
    """Distinct open-chain optima of a closed chain's task, best first: ``(objective, params)``.

    :data:`POOL_STARTS` seeded starts of the closed chain's dyad (with ``second``, of its
    dyad 2, where that is another chain: a slider four-bar's) run on the same locations;
    two optima are one when their nearest points coincide, and one that reaches farther than
    :data:`POOL_REACH` spreads is dropped.  Cached per task in this process.
    """
    chain = task.chain
    assert isinstance(chain, ClosedChain)
    dyad = chain.dyad2 if second else chain.dyad
    key = _pool_key(task, dyad)
    if key in _POOLS:
        _POOLS.move_to_end(key)
        return _POOLS[key]
    dyad_task = replace(task, chain=dyad, guesses=[], random_starts=POOL_STARTS)
    centre = task.centroid
    limit = POOL_REACH * task.spread if task.spread > 0 and centre is not None else np.inf
    found: list[tuple[float, Array, Array]] = []
    for j in range(POOL_STARTS):
        r = run_start(dyad_task, POOL_SEED + j)
        if r["objective"] is None:
            continue
        if centre is not None and np.isfinite(limit) and defects.reach(dyad, centre, np.asarray(r["params"])) > limit:
            continue
        D = np.asarray(r["nearest"]["D"])
        if any(np.minimum(np.abs(D - d).max(1), np.abs(D + d).max(1)).max() < 1e-4 * (1 + np.abs(D).max())
               for _, _, d in found):
            continue
        found.append((float(r["objective"]), np.asarray(r["params"], dtype=float), D))
    found.sort(key=lambda item: item[0])
    pool = [(f, p) for f, p, _ in found[:POOL_SIZE]]
    return _keep(_POOLS, key, pool)


def shared_state(task: Task | TaskGroup) -> dict[str, Any] | None:
    """What every start of a task shares and this process has computed, as JSON: its exact
    seeds (:func:`task_seeds`) and its dyad pool (:func:`dyad_pool`), each None until
    computed; None when neither is.  A farmed run's chunks each run in a fresh process, so
    one computes them and the others adopt them (:func:`adopt_shared_state`): the same
    numbers (JSON keeps a float's every bit), so the same starts."""
    if isinstance(task, TaskGroup):
        members = [shared_state(t) for t in task.tasks]
        return None if all(m is None for m in members) else {"members": members}
    key = _task_key(task)
    pool_key = _pool_key(task, task.chain.dyad) if isinstance(task.chain, ClosedChain) else None
    seeds, pool = _SEEDS.get(key), _POOLS.get(pool_key) if pool_key is not None else None
    if seeds is None and pool is None:
        return None
    return {
        "key": key,
        "seeds": None if seeds is None else {
            "starts": [[p.tolist(), int(branch), source] for p, branch, source in seeds.starts],
            "subsets": seeds.subsets},
        "pool": None if pool is None else [[float(f), p.tolist()] for f, p in pool],
    }


def shared_parts(task: Task | TaskGroup) -> tuple[bool, ...]:
    """Which parts of :func:`shared_state` this process has computed: ``(seeds, pool)``
    (two cache lookups, where the state itself copies them into lists)."""
    if isinstance(task, TaskGroup):
        return tuple(p for t in task.tasks for p in shared_parts(t))
    key = _task_key(task)
    pool_key = _pool_key(task, task.chain.dyad) if isinstance(task.chain, ClosedChain) else None
    return key in _SEEDS, pool_key is not None and pool_key in _POOLS


def adopt_shared_state(task: Task | TaskGroup, state: dict[str, Any]) -> None:
    """Take a :func:`shared_state` of the same task into this process' caches (a state of
    another task, by its key, is ignored)."""
    if isinstance(task, TaskGroup):
        for member, part in zip(task.tasks, state.get("members") or []):
            if part is not None:
                adopt_shared_state(member, part)
        return
    key = _task_key(task)
    if state.get("key") != key:
        return
    if state["seeds"] is not None and key not in _SEEDS:
        _keep(_SEEDS, key, Seeds([(np.asarray(p, dtype=float), int(b), str(src))
                                  for p, b, src in state["seeds"]["starts"]],
                                 list(state["seeds"]["subsets"])))
    pool_key = _pool_key(task, task.chain.dyad) if isinstance(task.chain, ClosedChain) else None
    if state["pool"] is not None and pool_key is not None and pool_key not in _POOLS:
        _keep(_POOLS, pool_key, [(float(f), np.asarray(p, dtype=float)) for f, p in state["pool"]])


def pairs(pool: list[tuple[float, Array]], driven: list[tuple[float, Array]] | None = None,
          unordered: bool = False) -> list[tuple[int, int]]:
    """Pairs of distinct pool dyads (driving, driven), best combined fit first, ties by index;
    with a ``driven`` pool of another chain, every dyad of ``pool`` with every one of ``driven``.

    Without ``driven`` the pairs are ordered, ``len(pool) * (len(pool) - 1)`` of them, unless
    ``unordered``: then each two dyads once, as ``(a, b)`` with ``a < b``, ``len(pool) *
    (len(pool) - 1) / 2`` of them (``driven`` ignores it: its pairs are of two kinds)."""
    other = pool if driven is None else driven
    out = [(a, b) for a in range(len(pool)) for b in range(len(other))
           if driven is not None or (a < b if unordered else a != b)]
    out.sort(key=lambda ab: (pool[ab[0]][0] + other[ab[1]][0], ab))
    return out


def _pool_pair(task: Task, pool: list[tuple[float, Array]], driven: list[tuple[float, Array]] | None,
               r: int, unordered: bool) -> tuple[Array, int] | None:
    """The ``r``-th pair of :func:`pairs` (``unordered`` where both dyads are of ``pool``) as a
    closed-chain design on its better branch; None past the pairs or where it does not
    assemble.  An unordered pair is driven from whichever of its dyads gives the better fit
    on either branch (the first where they tie)."""
    unordered = unordered and driven is None
    order = pairs(pool, driven, unordered)
    if r >= len(order):
        return None
    a, b = order[r]
    second = pool if driven is None else driven
    designs = [np.concatenate([pool[a][1], second[b][1]])]
    if unordered:
        designs.append(np.concatenate([pool[b][1], pool[a][1]]))
    best: tuple[float, Array, int] | None = None
    for params in designs:
        found = _better_branch(task, params)
        if found is not None and (best is None or found[0] < best[0]):
            best = (found[0], params, found[1])
    return None if best is None else (best[1], best[2])


Scorer = Callable[[Array, int], float]
"""``(params, branch) -> f``: a closed chain's objective on the whole task, searched cold."""


def _branch_scorer(task: Task) -> Scorer:
    """How :func:`_better_branch` scores a design: the chain's compiled loop objective with no
    warm point (each location refined from its best grid cell, and the grid's least basins
    where a cell is nearer; :func:`solver.chains.rotary.loop_objective.rotary_4r_objective`),
    about a tenth of the numpy search's cost, where the chain has one and the task is in
    the refined mode at the default grid; else :meth:`Problem.fun`, a fresh one per design."""
    loop = task.chain.compiled() if isinstance(task.chain, ClosedChain) else None
    if loop is None or loop.objective is None or task.mode != "refined" or task.resolution is not None:
        return lambda params, branch: Problem(task, branch).fun(params)
    objective, N = loop.objective, len(task.q)
    cold = np.zeros((N, task.chain.n_joints + 1))  # branch 0: no warm point
    ones = np.ones(N)
    tasks = {b: loop.loop_task(task.q, b) for b in (1, -1)}
    return lambda params, branch: float(
        objective(np.ascontiguousarray(params, dtype=np.float64), tasks[branch], cold, ones, cold)[0])


def _better_branch(task: Task, params: Array, score: Scorer | None = None) -> tuple[float, int] | None:
    """``(f, branch)`` of the branch on which the closed-chain design ``params`` fits the
    task better (by ``score``, :meth:`Problem.fun` without one); None where neither assembles."""
    best: tuple[float, int] | None = None
    for branch in (1, -1):
        f = Problem(task, branch).fun(params) if score is None else score(params, branch)
        if np.isfinite(f) and (best is None or f < best[0]):
            best = (f, branch)
    return best


def start_design(task: Task, index: int, run_start: RunStart | None = None) -> tuple[Array, int]:
    """The design start ``index`` begins from (:func:`start_with_source`, without its source)."""
    params, branch, _ = start_with_source(task, index, run_start)
    return params, branch


def start_with_source(task: Task, index: int, run_start: RunStart | None = None
                      ) -> tuple[Array, int, str]:
    """The design start ``index`` begins from, and its source: a user guess (``"guess"``),
    a seed (``"exact"`` or ``"algebraic"``), a paired dyad or a random draw (``"random"``).

    The starts after the guesses are the seeds (:func:`task_seeds`), then random ones.  A
    closed chain's random start ``r`` takes the ``r``-th pair of the task's dyad pool (a
    good linkage is made of two good dyads, and distinct ones), on the branch where it lies
    nearer the task; past the pairs, two random dyads are each fitted alone first.  A slider
    four-bar's random start takes a pool crank with a slider dyad fitted for it
    (:func:`_crank_and_fitted`; :data:`SLIDER_POOL`).  Spatial
    closed chains take the first :data:`LIFTED_AFTER_PAIRS` pairs of their pool, then start
    from their spherical indicatrix (:func:`_start_from_indicatrix`), each two dyads paired
    once (:data:`UNORDERED_PAIRS`), driven from the side that fits better.
    ``run_start`` is the driver's, needed for the pool and the indicatrix.

    Raises
    ------
    NoSeedLeft
        For a slot past the seeds when ``starts_from`` has no ``"random"``.
    """
    if index < len(task.guesses):
        return (*task.guesses[index], "guess")
    seeded = task_seeds(task).starts
    if index - len(task.guesses) < len(seeded):
        return seeded[index - len(task.guesses)]
    if "random" not in task.starts_from:
        raise NoSeedLeft(f"start {index}: no seed left, and options.starts_from has no 'random'")
    chain, fam = task.chain, task.chain.family
    rng = np.random.default_rng([task.seed, index])
    closed = isinstance(chain, ClosedChain)
    if closed and run_start is not None:
        r = index - len(task.guesses) - len(seeded)  # the pairs follow the seeds
        if fam.indicatrix is not None and r < LIFTED_AFTER_PAIRS:
            paired = _pool_pair(task, dyad_pool(task, run_start), None, r, UNORDERED_PAIRS)
            if paired is not None:
                return (*paired, "random")
        if fam.indicatrix is not None:
            lifted = _start_from_indicatrix(task, index, fam.indicatrix, run_start)
            if lifted is not None:
                return (*lifted, "random")
        elif PAIR_FROM_POOL:
            pool = dyad_pool(task, run_start)
            assert isinstance(chain, ClosedChain)
            if chain.dyad2 is not chain.dyad and not SLIDER_POOL:
                fitted = _crank_and_fitted(task, chain, pool, rng)
                if fitted is not None:
                    return (*fitted, "random")
            else:
                other = dyad_pool(task, run_start, second=True) if chain.dyad2 is not chain.dyad else None
                paired = _pool_pair(task, pool, other, r, FOUR_R_UNORDERED_PAIRS)
                if paired is not None:
                    return (*paired, "random")
    best: tuple[float, Array, int] | None = None
    for _ in range(SAMPLE_TRIES):
        if isinstance(chain, ClosedChain):  # ``closed``, spelled so that mypy narrows ``chain``
            params = np.concatenate([
                bfgs(Problem(replace(task, chain=dyad)).objective(), dyad.family.sample_dyad(rng, task.q),
                     DYAD_PRESTART_ITERATIONS).x
                for dyad in (chain.dyad, chain.dyad2)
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
            return best[1], best[2], "random"
    raise InfeasibleDesign(f"start {index}: no assemblable design in {SAMPLE_TRIES} draws")


def _crank_and_fitted(task: Task, chain: ClosedChain, pool: list[tuple[float, Array]],
                      rng: np.random.Generator) -> tuple[Array, int] | None:
    """A slider four-bar's pooled start: a slider dyad drawn from ``rng`` and fitted alone for
    :data:`DYAD_PRESTART_ITERATIONS` iterations, with the pool crank that fits the four-bar
    best with it, on its better branch; None when the pool is empty or no pair assembles.

    The slider is fitted as an unpaired start fits it, so a start costs what an unpaired one
    does (the crank pool is shared with the request's other closed chains, and a few loop
    evaluations choose the crank), and each start draws a slider of its own where a pool of
    them would repeat one.  The best dyad alone is not the best crank: on
    examples/planar_rrrp.json it is a crank of 5.7 spreads, whose pairs ended 25 times above
    the best four-bar; paired by the sum of the dyads' fits it came first."""
    if not pool:
        return None
    dyad = chain.dyad2
    slider = bfgs(Problem(replace(task, chain=dyad)).objective(), dyad.family.sample_dyad(rng, task.q),
                  DYAD_PRESTART_ITERATIONS).x
    best: tuple[float, Array, int] | None = None
    for _, crank in pool:
        params = np.concatenate([crank, slider])
        found = _better_branch(task, params)
        if found is not None and (best is None or found[0] < best[0]):
            best = (found[0], params, found[1])
    return None if best is None else (best[1], best[2])


def _start_from_indicatrix(
    task: Task, index: int, indicatrix: ClosedChain, run_start: RunStart
) -> tuple[Array, int] | None:
    """A spatial closed chain's start: its spherical indicatrix fitted to the rotations (the
    real parts of the image points), then the lines placed by the family; None if that fails.

    By transference the rotations of a 4C are those of the spherical 4R of its directions,
    so this fixes every direction and twist before the translations are looked at; random
    4C starts reach the best far less often (bench/chains_bench.py).
    """
    # The indicatrix's own random starts: the exact spherical solutions enter as the 4C's
    # seeds already (task_seeds, by the family's seed_dyads).
    sph = replace(task, chain=indicatrix, q=task.q[:, :4], guesses=[], length=1.0, centre=None,
                  spread=0.0, warnings=[], starts_from=("random",))
    r = run_start(sph, index)
    if r["params"] is None:
        return None
    params = task.chain.family.from_spherical(np.asarray(r["params"]), task.q)
    if params is None or not np.isfinite(Problem(task, r["branch"]).fun(params)):
        return None
    return params, int(r["branch"])
