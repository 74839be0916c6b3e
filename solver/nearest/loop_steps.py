"""The chain-free steps of a closed chain's warm inner search, compiled: what
:func:`solver.nearest.points.nearest_points` does between its grid and its refinements.

A closed chain's loop objective (:mod:`solver.chains.rotary.loop_objective` for the 4R,
:mod:`solver.chains.spatial.loop_objective` for the 4C) searches its grid of ``n`` crank
angles on each branch (rows ``b n + j``), keeps one circuit (:func:`keep_one_circuit`,
:func:`solver.nearest.points._one_circuit`), refines the warm points on it
(:func:`on_kept`), and lets the grid basins of the points that the grid beats compete with
them (:func:`challengers`, :func:`nearest_rows`: :func:`solver.nearest.points._refine_from_warm`).
Each chain fills in its own joints and calls its own refinement between these steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.jit import jit
from solver.nearest.grid_kernels import best_circuit, circle_basin_cells
from solver.shared import CANDIDATES, Array


@jit
def arc_of(ends: Array, assembles: NDArray[np.bool_], theta: float) -> int:
    """:meth:`ClosedChain.arc_of <solver.chains.protocol.ClosedChain.arc_of>` of one crank
    angle: its arc of :meth:`~solver.chains.protocol.ClosedChain.circuit_arcs` ``(ends,
    assembles)``, -1 where the chain does not assemble there."""
    arc = np.searchsorted(ends, theta % (2 * np.pi)) % max(ends.size, 1)
    return arc if assembles[arc] else -1


@jit
def keep_one_circuit(sq: Array, angles: Array, branch: Array, ends: Array, assembles: NDArray[np.bool_],
                     design_branch: float) -> tuple[bool, int]:
    """:func:`solver.nearest.points._one_circuit` in place: the grid rows (2n, N) of ``sq``
    off the kept circuit set to inf; ``(full_turn, kept arc)``.

    ``angles`` (n,) are the grid's crank angles, ``branch`` (2n,) each row's branch.  Where
    the crank turns fully, the design's branch is kept (``kept`` -1); else the arc whose
    nearest cells sum least (:func:`best_circuit`).
    """
    n = angles.size
    labels = np.empty(2 * n, dtype=np.int64)
    for g in range(n):
        labels[g] = arc_of(ends, assembles, angles[g])
        labels[n + g] = labels[g]
    full_turn = ends.size == 0 and labels.min() == 0
    kept = -1
    if not full_turn:
        kept = best_circuit(sq, labels, int(labels.max()) + 1)
    for g in range(2 * n):
        keep = branch[g] == design_branch if full_turn else (
            np.isfinite(sq[g, 0]) and labels[g] >= 0 and labels[g] == kept)
        if not keep:
            sq[g, :] = np.inf
    return full_turn, kept


@jit
def on_kept(theta: float, branch: float, full_turn: bool, kept: int, ends: Array,
            assembles: NDArray[np.bool_], design_branch: float) -> bool:
    """:func:`solver.nearest.points._on_kept` of one point: whether crank ``theta`` on
    ``branch`` lies on the circuit :func:`keep_one_circuit` kept."""
    return branch == design_branch if full_turn else arc_of(ends, assembles, theta) == kept


@jit
def least_cells(sq: Array) -> tuple[NDArray[np.int64], bool]:
    """Each point's least grid row (N,) of ``sq`` (G, N), and whether every one is finite
    (else a location cannot be reached on the kept circuit: the objective is inf)."""
    N = sq.shape[1]
    first = np.empty(N, dtype=np.int64)
    finite = True
    for m in range(N):
        first[m] = np.argmin(sq[:, m])
        finite = finite and np.isfinite(sq[first[m], m])
    return first, finite


@jit
def challengers(sq: Array, n: int, first: NDArray[np.int64],
                near_sq: Array) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The candidate rows of :func:`solver.nearest.points._refine_from_warm`: each row's
    location ``loc`` (R,) and grid cell ``cell`` (R,).

    Rows ``0 .. N-1`` are the refined warm points (cell -1); then, for the points whose least
    cell ``first`` beats their refined distance ``near_sq`` (N,), the :data:`CANDIDATES`
    least basin cells of the grid ``sq`` (2n, N) (:func:`circle_basin_cells`), row
    ``N + pos M + i`` the ``pos``-th cell of the ``i``-th such point, as numpy orders them.
    ``R`` is N where no point is challenged.
    """
    N = near_sq.size
    challenged = np.empty(N, dtype=np.int64)
    M = 0
    for m in range(N):
        if sq[first[m], m] < near_sq[m]:
            challenged[M] = m
            M += 1
    k = min(CANDIDATES, 2 * n)
    R = N + k * M if M > 0 else N
    loc, cell = np.empty(R, dtype=np.int64), np.full(R, -1, dtype=np.int64)
    for m in range(N):
        loc[m] = m
    if M > 0:
        cells = circle_basin_cells(sq, n, k, challenged[:M])
        for i in range(M):
            for pos in range(k):
                loc[N + pos * M + i], cell[N + pos * M + i] = challenged[i], cells[pos, i]
    return loc, cell


@jit
def nearest_rows(loc: NDArray[np.int64], sqdist: Array, N: int) -> NDArray[np.int64]:
    """Each location's nearest candidate row (N,) of rows at ``loc`` (R,) with distances
    ``sqdist`` (R,): the first on a tie, as numpy's stable sort."""
    pick = np.arange(N)
    for r in range(N, loc.size):
        m = loc[r]
        if sqdist[r] < sqdist[pick[m]]:
            pick[m] = r
    return pick
