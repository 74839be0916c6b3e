"""Compiled choices of the grid search: each point's basin cells on a torus of two angles or
on a closed chain's two crank circles, and a closed chain's best circuit (:mod:`solver.jit`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from solver.jit import jit
from solver.shared import Array

if TYPE_CHECKING:
    from solver.chains.kernels import WarmUp  # for the annotation: solver.chains loads every family


@jit
def torus_basin_cells(sq: Array, n: int, k: int) -> NDArray[np.int64]:
    """:func:`solver.nearest._basin_cells` of an ``n x n`` grid periodic in both angles: for
    each point (column of ``sq`` (n*n, N)) its ``k`` least cells that are no larger than
    their four neighbours, least first (ties in grid order), padded with the least cell;
    shape (k, N).  Cells are visited in grid order with every point at once, so each step
    reads contiguous rows."""
    N = sq.shape[1]
    out = np.empty((k, N), dtype=np.int64)
    best_v = np.empty((k, N))
    count = np.zeros(N, dtype=np.int64)
    least = np.zeros(N, dtype=np.int64)
    least_v = np.full(N, np.inf)
    for i in range(n):
        up, down = ((i + 1) % n) * n, ((i + n - 1) % n) * n
        for j in range(n):
            c = i * n + j
            right, left = i * n + (j + 1) % n, i * n + (j + n - 1) % n
            for m in range(N):
                v = sq[c, m]
                if v < least_v[m]:
                    least[m], least_v[m] = c, v
                cm = count[m]
                if not (v < np.inf and (cm < k or v < best_v[k - 1, m])):
                    continue
                if v <= sq[up + j, m] and v <= sq[down + j, m] and v <= sq[right, m] and v <= sq[left, m]:
                    pos = cm if cm < k else k - 1
                    while pos > 0 and best_v[pos - 1, m] > v:  # insertion: ties keep grid order
                        best_v[pos, m] = best_v[pos - 1, m]
                        out[pos, m] = out[pos - 1, m]
                        pos -= 1
                    best_v[pos, m] = v
                    out[pos, m] = c
                    count[m] = min(cm + 1, k)
    for m in range(N):
        for pos in range(count[m], k):
            out[pos, m] = least[m]
    return out

@jit
def circle_basin_cells(sq: Array, n: int, k: int, cols: NDArray[np.int64]) -> NDArray[np.int64]:
    """:func:`solver.nearest._basin_cells` of a closed chain's grid, one crank circle of ``n``
    angles on each of two branches (rows ``b n + j`` of ``sq`` (2n, N)), for the points
    ``cols`` (M,): each one's ``k`` least cells no larger than their two neighbours on their
    circle, least first (ties in grid order), padded with its least cell; shape (k, M)."""
    M = cols.size
    out = np.empty((k, M), dtype=np.int64)
    values = np.empty(k)
    for i in range(M):
        m = cols[i]
        count, least, least_v = 0, 0, np.inf
        for g in range(2 * n):
            v = sq[g, m]
            if v < least_v:
                least, least_v = g, v
            row = g - g % n
            if not (v < np.inf and v <= sq[row + (g + 1) % n, m] and v <= sq[row + (g + n - 1) % n, m]):
                continue
            if count == k and not v < values[k - 1]:
                continue
            pos = count if count < k else k - 1
            while pos > 0 and values[pos - 1] > v:  # insertion: ties keep grid order
                values[pos], out[pos, i] = values[pos - 1], out[pos - 1, i]
                pos -= 1
            values[pos], out[pos, i] = v, g
            count = min(count + 1, k)
        for pos in range(count, k):
            out[pos, i] = least
    return out

@jit
def best_circuit(sq: Array, labels: NDArray[np.int64], n_labels: int) -> int:
    """:func:`solver.nearest._one_circuit`'s choice: of the circuits ``0 .. n_labels - 1`` that
    label some grid rows (``labels`` (G,), -1 for none), the one whose rows' least distances
    (over rows that assemble, columns of ``sq`` (G, N)) sum smallest; the first on a tie, -1
    where no row is labelled."""
    G, N = sq.shape
    mins = np.full((n_labels, N), np.inf)
    present = np.zeros(n_labels, dtype=np.bool_)
    for g in range(G):
        label = labels[g]
        if label < 0:
            continue
        present[label] = True
        if not np.isfinite(sq[g, 0]):
            continue
        for n in range(N):
            if sq[g, n] < mins[label, n]:
                mins[label, n] = sq[g, n]
    best, best_sum = -1, np.inf
    for label in range(n_labels):
        if present[label]:
            total = mins[label].sum()
            if best < 0 or total < best_sum:
                best, best_sum = label, total
    return best


WARM_UP: tuple[WarmUp, ...] = (
    (torus_basin_cells, (np.ones((4, 1)), 2, 1)),
    (best_circuit, (np.ones((2, 1)), np.zeros(2, dtype=np.int64), 1)),
    (circle_basin_cells, (np.ones((4, 1)), 2, 1, np.zeros(1, dtype=np.int64))),
)
"""This module's kernels with tiny arguments (:mod:`solver.warmup`)."""
