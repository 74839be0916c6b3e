"""The inner problem: for each desired image point, the nearest point of the manifold.

``d_min^2(r, q) = min over joints and over the sign of q of |D(joints; r) -/+ q|^2`` (the
paper's eq. 19; q and -q are one displacement).  Two modes:

- ``"grid"``: the paper's direct search of a fine joint grid, exploiting the separation of
  variables: the grid of ``d'`` times the constant ``(G+ H-)^T`` is one matrix product.
- ``"refined"`` (default): a coarse grid picks each point's basin, then damped Newton steps
  on the joints reach the stationary point to full precision.

Slides (the translations of C joints) enter ``D`` affinely, so on the grid they are solved
exactly by linear least squares instead of being discretised.  A closed chain is searched on
one assembly circuit: the connected arc of the crank circle, on the design's branch, whose
nearest points give the smallest sum.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache, partial
from typing import Literal, NamedTuple, overload

import numpy as np
from numpy.typing import NDArray

from solver import jit as switch
from solver.chains.kernels import DyadKernels
from solver.chains.protocol import Chain, ClosedChain, LoopKernels, Manifold, OpenChain
from solver.nearest.grid_kernels import best_circuit, circle_basin_cells, torus_basin_cells
from solver.shared import (
    CANDIDATES,
    CIRCUIT_HALVINGS,
    GRID_DEFAULT,
    MAX_HALVINGS,
    NEWTON_MAX_STEPS,
    NEWTON_RTOL,
    NEWTON_TOL,
    Array,
    Nearest,
)

GRID_MAX_POINTS = 2**19
"""The most joint-grid points searched for one design (memory: points x locations floats)."""

GLOBAL_BASINS = 8
"""Grid basins refined per point by the global search of a reported design (every basin of
a usual grid; the cap bounds a pathological one)."""

GLOBAL_GRID_FACTOR = 4
"""The global search's grid is this much finer than the outer loop's."""

SCREEN_STEPS = 3
"""Newton steps that every candidate gets before the best one per point is refined on."""



GLOBAL_MAX_POINTS = 2**15
"""The most joint-grid points of a global search, however large the design (time: every
reported design is searched once, and every descent is checked once)."""


def grid_points(chain: Chain, n: int, most: int = GRID_MAX_POINTS) -> int:
    """Points per angle, capped so that a grid has at most ``most`` points."""
    n_angles = int(chain.angles.sum())
    return max(2, min(n, int(most ** (1.0 / n_angles) + 1e-9)))


WARM_GRID = False
"""Whether a warm-started inner solve of an open chain also searches the grid for nearer
basins.  Off: the outer loop follows each point's warm basin alone (a smooth objective) and
the stale-basin rounds of :func:`solver.synthesis.multistart._descend` catch a nearer basin when a
descent ends.  On the ``spatial_cc`` example that is 1.5x faster per start, with the same
best and success rate (``python bench/chains_bench.py --chains spatial_cc --quick``: the
``warm-grid`` strategy is the grid on)."""


@lru_cache(maxsize=32)
def joint_grid(chain: Chain, n: int) -> tuple[Array, Array | None]:
    """The grid of joints, shape (G, n_joints), and each row's branch (G,) or None.

    ``n`` angles per angle joint, slides zero; a closed chain's grid is its crank circle
    once on each branch.
    """
    angles = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    n_angles = int(chain.angles.sum())
    mesh = np.meshgrid(*([angles] * n_angles), indexing="ij")
    grid = np.zeros((n**n_angles, chain.n_joints))
    grid[:, chain.angles] = np.column_stack([g.ravel() for g in mesh])
    branch = None
    if chain.closed:
        grid = np.concatenate([grid, grid])
        branch = np.repeat([1.0, -1.0], n)
        branch.setflags(write=False)
    grid.setflags(write=False)
    return grid, branch


@overload
def grid_distances(
    man: Manifold, grid: Array, branch: Array | None, q: Array, full: Literal[True] = True
) -> tuple[Array, Array, Array | None]: ...
@overload
def grid_distances(
    man: Manifold, grid: Array, branch: Array | None, q: Array, full: bool
) -> tuple[Array, Array | None, Array | None]: ...
def grid_distances(
    man: Manifold, grid: Array, branch: Array | None, q: Array, full: bool = True
) -> tuple[Array, Array | None, Array | None]:
    """Squared distances (G, N) at best signs (G, N), and slide values (G, N, n_slides).

    Without ``full`` a path may leave the signs and slides None (the compiled CC dyad's
    does): :func:`_search_grid` reads them at the cells it picks."""
    chain = man.chain
    loop = _loop_kernels(man)
    if branch is not None and loop is not None:  # the same numbers, compiled
        return loop.grid_distances(man, grid, branch, q)
    dyad = _dyad_kernels(man)
    compiled = dyad.grid_distances() if dyad is not None and branch is None else None
    if compiled is not None:  # the same numbers, compiled
        return compiled(man.params, grid, q, full)
    D0, valid = man.evaluate(grid, 0, branch)
    qq = (q**2).sum(1)
    Dq = D0 @ q.T  # (G, N)
    base = (D0**2).sum(1)[:, None] + qq[None, :]
    slides = np.flatnonzero(chain.slides)
    if slides.size == 0:
        sign = np.where(Dq >= 0, 1.0, -1.0)
        sq = base - 2 * np.abs(Dq)
        slide_values = None
    else:
        unit = np.eye(chain.n_joints)
        B = np.stack([man.evaluate(grid + unit[s], 0, branch)[0] - D0 for s in slides], 1)
        gram_inv = np.linalg.inv(B @ B.transpose(0, 2, 1) + 1e-300 * np.eye(slides.size))
        Bq = B @ q.T  # (G, ns, N)
        Bd = np.einsum("gsk,gk->gs", B, D0)[..., None]
        best: tuple[Array, Array, Array] | None = None
        for sgn in (1.0, -1.0):
            b = sgn * Bq - Bd
            sol = np.einsum("gst,gtn->gsn", gram_inv, b)
            sq_s = base - 2 * sgn * Dq - np.einsum("gsn,gsn->gn", b, sol)
            if best is None:
                best = (sq_s, np.full_like(sq_s, sgn), sol)
            else:
                take = sq_s < best[0]
                best = (np.where(take, sq_s, best[0]), np.where(take, sgn, best[1]),
                        np.where(take[:, None, :], sol, best[2]))
        assert best is not None  # both signs ran
        sq, sign, sol = best
        slide_values = sol.transpose(0, 2, 1)  # (G, N, ns)
    sq = np.where(valid[:, None], np.maximum(sq, 0.0), np.inf)
    return sq, sign, slide_values


Candidates = Callable[[NDArray[np.int_], NDArray[np.int_]], tuple[Array, Array, Array | None]]
"""``candidates(cells (K, M), at (K, M)) -> (joints, signs, branches)``: see :func:`_candidates`."""


class _GridSearch(NamedTuple):
    """A grid of ``n`` points per angle searched for every point (:func:`_search_grid`)."""

    grid: Array  # (G, n_joints)
    branch: Array | None  # (G,), closed chains
    sq: Array  # (G, N): squared distances, inf off the kept circuit
    candidates: Candidates  # see _candidates
    kept: NDArray[np.int_] | None  # the circuit kept (closed chains, see _one_circuit)
    shape: tuple[int, ...]  # the grid's layout: (2, n) closed, (n,) * n_angles open
    periodic: tuple[int, ...]  # its angle axes


def _candidates(man: Manifold, q: Array, grid: Array, branch: Array | None, sign: Array | None,
                slides: Array | None) -> Candidates:
    """``candidates(cells (K, M), at (K, M))``: the joints (K, M, n_joints), signs (K, M) and
    branches (K, M) of grid cells for the points ``at``, slides set to each point's best.

    Where the grid's distances left the signs and slides None, they are computed for the
    cells' rows alone (the same arithmetic, so the same numbers)."""
    chain = man.chain

    def candidates(cells: NDArray[np.int_], at: NDArray[np.int_]) -> tuple[Array, Array, Array | None]:
        rows, s, sl = cells, sign, slides
        if s is None:
            picked, rows = np.unique(cells, return_inverse=True)
            rows = rows.reshape(cells.shape)
            _, s, sl = grid_distances(man, grid[picked], None if branch is None else branch[picked], q)
        joints = grid[cells].copy()
        if sl is not None:
            joints[..., chain.slides] = sl[rows, at]
        return joints, s[rows, at], None if branch is None else branch[cells]

    return candidates


def _search_grid(man: Manifold, q: Array, n: int) -> _GridSearch:
    """Distances from every grid point to every desired point, on one circuit if closed."""
    chain = man.chain
    grid, grid_branch = _slide_grid(man, n) if _slide_input(man) else joint_grid(chain, n)
    sq, sign, slide_values = grid_distances(man, grid, grid_branch, q, full=False)
    candidates = _candidates(man, q, grid, grid_branch, sign, slide_values)
    if chain.closed:
        sq, kept = _one_circuit(man, grid, sq, n)
        return _GridSearch(grid, grid_branch, sq, candidates, kept, (2, n), (1,))
    shape = (n,) * int(chain.angles.sum())
    return _GridSearch(grid, grid_branch, sq, candidates, None, shape, tuple(range(len(shape))))


def _slide_input(man: Manifold) -> bool:
    """Whether a closed chain's crank joint is a slide (:attr:`ClosedChain.input_slide`)."""
    return isinstance(man.chain, ClosedChain) and man.chain.input_slide


def _slide_grid(man: Manifold[ClosedChain], n: int) -> tuple[Array, Array]:
    """:func:`joint_grid` of a closed chain whose input is a slide: its ``n`` samples of the
    design's intervals (:meth:`ClosedChain.input_samples`) once on each branch, the same
    (2, n) layout as the crank circle's."""
    theta, _ = man.chain.input_samples(man, n)
    grid = np.zeros((2 * n, man.chain.n_joints))
    grid[:, 0] = np.tile(theta, 2)
    return grid, np.repeat([1.0, -1.0], n)


def _crank_step(man: Manifold, n: int) -> float:
    """The largest crank step of a refinement from a grid of ``n`` points per angle: three
    cells of the crank circle, or of a slide input's intervals (1 for an open chain, whose
    steps are not capped)."""
    if not isinstance(man.chain, ClosedChain):
        return 1.0
    span = man.chain.input_samples(man, n)[1] if man.chain.input_slide else 2 * np.pi
    return 3.0 * span / n


def _one_circuit(man: Manifold[ClosedChain], grid: Array, sq: Array, n: int) -> tuple[Array, NDArray[np.int_]]:
    """Keep the grid rows (2n, N) of one assembly circuit of a closed chain; others -> inf.

    Where the crank turns fully round, each branch is a circuit of its own and the design's
    branch is kept.  Otherwise a circuit is an arc of crank angles traced once on each branch
    (the branches meet at the arc's dead points), and the arc whose nearest points sum
    smallest is kept.  Arcs come exact from :meth:`ClosedChain.circuit_arcs`.

    Returns
    -------
    sq : ndarray, shape (2n, N)
    keep : ndarray, shape (2,)
        The circuit kept: ``(branch, -2)`` for a full turn, ``(0, arc)`` for an arc.
    """
    chain = man.chain
    arc = chain.arc_of(man, grid[:n, 0])
    if np.all(arc == 0) and chain.circuit_arcs(man)[0].size == 0:
        keep_rows = np.repeat([man.branch == 1, man.branch != 1], n)
        kept = np.array([man.branch, -2])
    else:
        labels = np.tile(arc, 2)
        valid = np.isfinite(sq[:, 0]) & (labels >= 0)
        if switch.on():  # the same choice, compiled
            best = best_circuit(np.ascontiguousarray(sq), labels.astype(np.int64), int(labels.max()) + 1)
        else:
            sums = {c: np.where((valid & (labels == c))[:, None], sq, np.inf).min(0).sum()
                    for c in np.unique(labels[labels >= 0])}
            best = min(sums, key=sums.__getitem__) if sums else -1
        keep_rows = valid & (labels == best)
        kept = np.array([0, best])
    return np.where(keep_rows[:, None], sq, np.inf), kept


def _on_kept(man: Manifold[ClosedChain], joints: Array, branch: Array, kept: NDArray[np.int_]) -> NDArray[np.bool_]:
    """Whether points (crank joints (N, m), branch (N,)) lie on the circuit ``kept``."""
    if kept[1] == -2:
        return branch == kept[0]
    return man.chain.arc_of(man, joints[:, 0]) == kept[1]


def nearest_points(
    man: Manifold, q: Array, mode: str = "refined", resolution: int | None = None,
    warm: Nearest | None = None,
) -> Nearest:
    """Solve the inner problem for all desired image points at once.

    Parameters
    ----------
    man : Manifold
        The chain's manifold for one design.
    q : ndarray, shape (N, k)
        Desired image points.
    mode : {"refined", "grid"}
    resolution : int, optional
        Grid points per angle; defaults to :data:`GRID_DEFAULT`.
    warm : Nearest, optional
        The nearest points of a nearby design (the previous outer iterate): refined as one
        more candidate per point, which keeps each point's basin as the design moves.

    Returns
    -------
    Nearest
        In the refined mode, the exact nearest points of chains with a closed form
        (:mod:`solver.chains.rotary.exact`: planar and spherical RR dyads), with no grid.
    """
    chain = man.chain
    if mode == "refined":
        exact = _closed_form(man, q)
        if exact is not None:
            return exact
        if warm is not None and not chain.closed and not WARM_GRID and warm.joints.shape[0] == q.shape[0]:
            return refine(man, q, warm.joints, warm.sign, warm.branch, 1.0)
    n = grid_points(chain, resolution or GRID_DEFAULT[mode][chain.closed])
    _, _, sq, candidates, kept, shape, periodic = _search_grid(man, q, n)
    N = q.shape[0]
    cols = np.arange(N)
    first = np.argmin(sq, axis=0)  # (N,): each point's best cell
    if mode == "grid" or not np.all(np.isfinite(sq[first, cols])):
        j, s, b = candidates(first[None], cols[None])
        j0, s0, b0 = j[0], s[0], None if b is None else b[0]
        D, _ = man.evaluate(j0, 0, b0)
        sq0 = np.where(np.isfinite(sq[first, cols]), ((D - s0[:, None] * q) ** 2).sum(1), np.inf)
        return Nearest(j0, s0, D, sq0, b0)
    step = _crank_step(man, n)
    basins = partial(_basin_cells, shape=shape, periodic=periodic, k=CANDIDATES)
    if warm is not None and warm.joints.shape == (N, chain.n_joints):
        return _refine_from_warm(man, q, warm, sq, first, candidates, basins, kept, step)
    cells = basins(sq)  # (K, N)
    joints, s, br = candidates(cells, np.broadcast_to(cols, cells.shape))
    K = joints.shape[0]
    flat_b = None if br is None else br.reshape(-1)
    # A few Newton steps rank the candidates; only each point's best is taken to convergence.
    res = refine(man, np.tile(q, (K, 1)), joints.reshape(K * N, -1), s.reshape(-1), flat_b,
                 step, SCREEN_STEPS)
    best = np.argmin(res.sqdist.reshape(K, N), axis=0) * N + np.arange(N)
    b_best = None if res.branch is None else res.branch[best]
    return refine(man, q, res.joints[best], res.sign[best], b_best, step)


def _closed_form(man: Manifold, q: Array) -> Nearest | None:
    """The exact nearest points where the chain has a closed form (the RR dyads): compiled
    where its kernels have them (the same candidates, to rounding: 4e-14 relative on 300
    random designs of each dyad), else the numpy reference; None without a closed form."""
    chain = man.chain
    if not isinstance(chain, OpenChain) or chain.exact is None:
        return None
    compiled = chain.kernels.nearest()
    if compiled is None:
        return chain.exact(man, q)
    return Nearest(*compiled(man.params, q))


def _loop_kernels(man: Manifold) -> LoopKernels | None:
    """A closed chain's compiled kernels, where they are on."""
    return man.chain.compiled() if isinstance(man.chain, ClosedChain) else None


def _dyad_kernels(man: Manifold) -> DyadKernels | None:
    """An open chain's kernel record."""
    return man.chain.kernels if isinstance(man.chain, OpenChain) else None


def design_size(man: Manifold, spread: float) -> float:
    """The design's largest length over the task's spread (at least 1; 1 without lengths).

    A joint that turns a link of length ``R`` moves the body ``R`` per radian, so basins of
    the distance are ``R / spread`` times narrower in that joint than on a design of the
    task's own size: a grid must be that much finer to see them all.
    """
    mask = man.chain.length_mask
    if spread <= 0 or not mask.any():
        return 1.0
    return max(1.0, float(np.abs(man.params[mask]).max()) / spread)


def global_nearest(
    man: Manifold, q: Array, mode: str = "refined", resolution: int | None = None, spread: float = 0.0
) -> Nearest:
    """The nearest points of a design searched afresh, a deterministic function of the design.

    The refined mode searches a grid :data:`GLOBAL_GRID_FACTOR` times finer than the outer
    loop's and takes every grid basin (up to :data:`GLOBAL_BASINS` per point) to convergence;
    no warm candidate is used, so a reported objective and ``evaluate`` of the same design
    agree.  The grid mode is the paper's direct search on its own grid.

    Parameters
    ----------
    man : Manifold
    q : ndarray, shape (N, k)
    mode : {"refined", "grid"}
    resolution : int, optional
        The outer loop's grid points per angle (default :data:`GRID_DEFAULT`).
    spread : float, optional
        The task's length scale in image units: the grid is refined further by
        :func:`design_size` (within :data:`GRID_MAX_POINTS`).
    """
    chain = man.chain
    if mode == "grid":
        return nearest_points(man, q, "grid", resolution)
    exact = _closed_form(man, q)
    if exact is not None:
        return exact
    base = GLOBAL_GRID_FACTOR * (resolution or GRID_DEFAULT["refined"][chain.closed])
    n = grid_points(chain, int(np.ceil(base * design_size(man, spread))), GLOBAL_MAX_POINTS)
    _, _, sq, candidates, _, shape, periodic = _search_grid(man, q, n)
    N = q.shape[0]
    cells = _basin_cells(sq, shape, periodic, GLOBAL_BASINS)  # (K, N)
    K = cells.shape[0]
    joints, s, br = candidates(cells, np.broadcast_to(np.arange(N), cells.shape))
    br = None if br is None else br.reshape(-1)
    step = _crank_step(man, n)
    res = refine(man, np.tile(q, (K, 1)), joints.reshape(K * N, -1), s.reshape(-1), br, step)
    best = np.argmin(res.sqdist.reshape(K, N), axis=0) * N + np.arange(N)
    return Nearest(res.joints[best], res.sign[best], res.D[best], res.sqdist[best],
                   None if res.branch is None else res.branch[best])


def _refine_from_warm(
    man: Manifold, q: Array, warm: Nearest, sq: Array, first: NDArray[np.int_],
    candidates: Candidates, basins: Callable[[Array], NDArray[np.int_]], kept: NDArray[np.int_] | None,
    step: float,
) -> Nearest:
    """Refine the warm points, then the grid basins only of the points that they may lose.

    A grid basin competes with a point's refined warm candidate only where the grid's best
    cell is already nearer: a basin's minimum lies below its cells, so elsewhere the warm
    basin is kept as the loop moves (a stale basin is caught by :func:`global_nearest`
    when the loop ends, see :func:`solver.synthesis.multistart.run_start`).  The basins are found
    only for those points: ``sq`` is (G, N), ``first`` (N,) each point's best cell,
    ``candidates(cells, points)`` the joints, signs and branches of cells, and ``basins``
    the grid basins' cells (K, M) of columns (G, M).
    """
    N = q.shape[0]
    wj, ws, wb = warm.joints, warm.sign, warm.branch
    if kept is not None:
        # Only a warm point on the chosen circuit may compete; the others restart from
        # their best grid cell.
        assert wb is not None  # a kept circuit: a closed chain's, whose points carry branches
        on = _on_kept(man, wj, wb, kept)
        j0, s0, b0 = candidates(first, np.arange(N))
        assert b0 is not None
        wj = np.where(on[:, None], wj, j0)
        ws, wb = np.where(on, ws, s0), np.where(on, wb, b0)
    near = refine(man, q, wj, ws, wb, step)
    challenged = np.flatnonzero(sq.min(0) < near.sqdist)
    if challenged.size == 0:
        return near
    cells = basins(sq[:, challenged])  # (K, M)
    joints, s, br = candidates(cells, np.broadcast_to(challenged, cells.shape))
    K = joints.shape[0]
    loc = np.concatenate([np.arange(N), np.tile(challenged, K)])
    cand = np.concatenate([near.joints, joints.reshape(-1, joints.shape[2])])
    signs = np.concatenate([near.sign, s.reshape(-1)])
    branch = None if br is None else np.concatenate([near.branch, br.reshape(-1)])
    res = refine(man, q[loc], cand, signs, branch, step)
    order = np.lexsort((res.sqdist, loc))
    first_row = order[np.r_[True, loc[order][1:] != loc[order][:-1]]]  # best row per location
    return Nearest(res.joints[first_row], res.sign[first_row], res.D[first_row],
                   res.sqdist[first_row], None if res.branch is None else res.branch[first_row])


def _basin_cells(sq: Array, shape: tuple[int, ...], periodic: tuple[int, ...], k: int) -> NDArray[np.int_]:
    """Up to ``k`` grid cells per point, (k, N): the best local minima of the grid.

    ``shape`` is the grid's layout and ``periodic`` its angle axes (a closed chain's
    leading axis is its branch, which is not periodic).  Basins of the distance can be narrower than a grid cell
    along one direction (the translation part of the metric scales with the task), so the
    single best cell is not always in the nearest point's basin; every basin's best cell is
    a local minimum.
    """
    k = min(k, sq.shape[0])
    if len(shape) == 2 and periodic == (0, 1) and shape[0] == shape[1] and switch.on():
        return torus_basin_cells(np.ascontiguousarray(sq), shape[0], k)
    if len(shape) == 2 and periodic == (1,) and shape[0] == 2 and switch.on():
        return circle_basin_cells(np.ascontiguousarray(sq), shape[1], k, np.arange(sq.shape[1]))
    # Point-major (N, G): every pass below runs along contiguous rows.
    N = sq.shape[1]
    rows = np.ascontiguousarray(sq.T)
    shaped = rows.reshape((N,) + shape)
    is_min = np.ones(shaped.shape, dtype=bool)
    for axis in periodic:
        for shift in (1, -1):
            is_min &= shaped <= np.roll(shaped, shift, axis=axis + 1)
    ranked = np.where(is_min.reshape(rows.shape), rows, np.inf)
    cells = np.argpartition(ranked, k - 1, axis=1)[:, :k]  # (N, k)
    # Fill cells that are not minima (fewer than k basins) with the overall best cell.
    filler = np.argmin(rows, axis=1)[:, None]
    return np.where(np.isfinite(np.take_along_axis(ranked, cells, 1)), cells, filler).T


def refine(
    man: Manifold, q: Array, joints: Array, sign: Array, branch: Array | None = None,
    max_angle_step: float = 1.0, max_steps: int = NEWTON_MAX_STEPS,
) -> Nearest:
    """Damped Newton on the joints of every point at once, from ``joints`` (N, n_joints).

    ``branch`` (N,) holds a closed chain's closure branch per point (fixed during the
    refinement); None for open chains.

    The step solves ``(H + mu I) dx = -grad`` with ``H = 2 (J J^T + sum_k r_k D_k'')``,
    ``mu`` lifting ``H`` to positive definite.  A trial point is evaluated with its
    derivatives, so an accepted step costs one evaluation; a step that does not decrease the
    distance (or leaves a closed chain's assembly region) is halved.
    """
    loop = _loop_kernels(man)
    if branch is not None and loop is not None:  # the same steps, compiled
        return loop.refine(man, q, joints, sign, branch, max_angle_step, max_steps)
    dyad = _dyad_kernels(man)
    compiled = dyad.refine() if dyad is not None and branch is None and max_angle_step == 1.0 else None
    if compiled is not None:  # the same steps, compiled
        return compiled(man.params, q, joints, sign, max_steps)
    target = sign[:, None] * q
    angles = man.chain.angles
    nj = joints.shape[1]
    eye = np.eye(nj)

    def at(x: Array) -> tuple[Array, NDArray[np.bool_], Array, Array, Array, Array]:
        D, valid, J, Hd = man.evaluate(x, 2, branch)
        r = D - target
        return D, valid, J, Hd, r, (r**2).sum(1)

    x = joints.copy()
    D, valid, J, Hd, r, f = at(x)
    f = np.where(valid, f, np.inf)  # a start that cannot be assembled never wins
    edge = np.zeros(len(x), dtype=bool)  # a step ran off the crank's assembly region
    for _ in range(max_steps):
        g = 2 * np.einsum("njk,nk->nj", J, r)
        H = 2 * (np.einsum("njk,nik->nji", J, J) + np.einsum("njik,nk->nji", Hd, r))
        lo = _min_eigenvalue(H)
        scale = np.abs(H).max(axis=(1, 2)) + 1e-300
        mu = np.where(lo < 1e-10 * scale, 1e-8 * scale - lo, 0.0)
        new = -np.linalg.solve(H + mu[:, None, None] * eye, g[..., None])[..., 0]
        big = np.abs(new[:, angles]).max(1)
        new *= np.minimum(1.0, max_angle_step / np.maximum(big, 1e-300))[:, None]
        tol = NEWTON_TOL * (1 + np.abs(x).max(1))
        # Stop where the step cannot lower f measurably: its predicted decrease -g.dx is
        # below f's rounding (relative, and absolute at the floor of |D - q|).
        predicted = -(g * new).sum(1)
        floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(D).max(1))) ** 2
        # A point that met a dead point is done here: it walks on along the circuit below.
        pending = (np.abs(new).max(1) > tol) & (predicted > floor) & ~edge
        if not pending.any():
            break
        step = np.where(pending[:, None], new, 0.0)
        moved = False
        for _ in range(MAX_HALVINGS):
            trial = x + step
            Dt, vt, Jt, Hdt, rt, ft = at(trial)
            hit = pending & ~vt
            edge |= hit
            ok = pending & vt & (ft <= f * (1 + 1e-14) + 1e-300)
            if ok.any():
                moved = True
                keep = [ok.reshape((-1,) + (1,) * (a.ndim - 1)) for a in (D, J, Hd)]
                x = np.where(ok[:, None], trial, x)
                D, J, Hd, r = (np.where(k, b, a) for k, a, b in
                               zip(keep + [ok[:, None]], (D, J, Hd, r), (Dt, Jt, Hdt, rt)))
                f = np.where(ok, ft, f)
            # Rejected rows halve their step; a row whose step falls below tol has converged.
            pending &= ~ok & ~(hit & man.chain.closed)
            step = np.where(pending[:, None], step / 2, 0.0)
            pending &= np.abs(step).max(1) > tol
            if not pending.any():
                break
        if not moved:
            break
    # Copies: the walk must not write into the caller's signs and branches.
    near = Nearest(x, sign.copy(), D, f, None if branch is None else branch.copy())
    return walk_on(man, q, near, edge, max_angle_step, max_steps) if man.chain.closed else near


def walk_on(man: Manifold[ClosedChain], q: Array, near: Nearest, edge: NDArray[np.bool_], max_angle_step: float,
            max_steps: int) -> Nearest:
    """The points of a closed chain's refinement that met a dead point (``edge`` (N,)) walk on
    along the circuit, where it is smooth (:func:`_refine_circuit`); ``near`` takes each walk
    that ends nearer, in place."""
    stuck = np.flatnonzero(edge & np.isfinite(near.sqdist))
    if stuck.size == 0:
        return near
    assert near.branch is not None  # a closed chain's points carry their branches
    walked = _refine_circuit(man, q[stuck], near.joints[stuck], near.sign[stuck], near.branch[stuck],
                             max_angle_step, max_steps)
    better = walked.sqdist < near.sqdist[stuck]
    rows = stuck[better]
    near.joints[rows], near.sign[rows] = walked.joints[better], walked.sign[better]
    near.D[rows], near.sqdist[rows] = walked.D[better], walked.sqdist[better]
    assert walked.branch is not None
    near.branch[rows] = walked.branch[better]
    return near


def _tangents(F_x: Array) -> Array:
    """Orthonormal bases (N, 2m, m) of the null spaces of closure Jacobians (N, m, 2m)."""
    if F_x.shape[1] == 1:
        t = np.stack([-F_x[:, 0, 1], F_x[:, 0, 0]], -1)
        return (t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300))[..., None]
    _, _, Vt = np.linalg.svd(F_x, full_matrices=True)
    return Vt[:, F_x.shape[1] :, :].transpose(0, 2, 1)


def _refine_circuit(
    man: Manifold[ClosedChain], q: Array, joints: Array, sign: Array, branch: Array | None,
    max_angle_step: float, max_steps: int,
) -> Nearest:
    """Newton along a closed chain's circuit, in the open chain's joints ``x`` (N, 2m).

    The distance is minimised on the curve ``F(x) = 0`` (:meth:`ClosedChain.on_circuit`),
    which is smooth where the crank is at a dead point: a point whose nearest location lies
    past the dead point walks on to the other branch instead of stopping at the kink that
    the crank parameterisation has there.  The step is Newton's in the tangent space,
    ``u = -(T^T L T)^-1 T^T grad g`` with ``T`` the tangent basis, ``L = hess g - lam F_xx``
    the Lagrangian's Hessian and ``lam`` the least-squares multiplier of
    ``grad g = F_x^T lam``; the trial ``x + T u`` is projected back onto the circuit.
    """
    chain = man.chain
    m = chain.family.m
    target = sign[:, None] * q
    angles = chain.dyad.angles
    x, ok = chain.open_joints(man, joints, branch)
    eye = np.eye(m)

    def at(x: Array) -> tuple[dict[str, Array], Array, Array]:
        c = chain.on_circuit(man, x)
        r = c["D"] - target
        return c, r, (r**2).sum(1)

    c, r, f = at(x)
    f = np.where(ok, f, np.inf)
    for _ in range(max_steps):
        g = 2 * np.einsum("nak,nk->na", c["D_x"], r)
        H = 2 * (np.einsum("nak,nbk->nab", c["D_x"], c["D_x"]) + np.einsum("nabk,nk->nab", c["D_xx"], r))
        F_x = c["F_x"]
        G = F_x @ F_x.transpose(0, 2, 1) + 1e-300 * eye
        lam = np.linalg.solve(G, np.einsum("nea,na->ne", F_x, g)[..., None])[..., 0]
        L = H - np.einsum("ne,neab->nab", lam, c["F_xx"])
        T = _tangents(F_x)
        gt = np.einsum("nam,na->nm", T, g)
        Ht = np.einsum("nam,nab,nbl->nml", T, L, T)
        lo = _min_eigenvalue(Ht)
        scale = np.abs(Ht).max(axis=(1, 2)) + 1e-300
        mu = np.where(lo < 1e-10 * scale, 1e-8 * scale - lo, 0.0)
        u = -np.linalg.solve(Ht + mu[:, None, None] * eye, gt[..., None])[..., 0]
        dx = np.einsum("nam,nm->na", T, u)
        big = np.abs(dx[:, angles]).max(1)
        shrink = np.minimum(1.0, max_angle_step / np.maximum(big, 1e-300))
        dx *= shrink[:, None]
        u *= shrink[:, None]
        tol = NEWTON_TOL * (1 + np.abs(x).max(1))
        predicted = -(gt * u).sum(1)
        floor = NEWTON_RTOL * f + (1e-15 * (1 + np.abs(c["D"]).max(1))) ** 2
        pending = np.isfinite(f) & (np.abs(dx).max(1) > tol) & (predicted > floor)
        if not pending.any():
            break
        step = np.where(pending[:, None], dx, 0.0)
        moved = False
        for _ in range(CIRCUIT_HALVINGS):
            rows = np.flatnonzero(pending)
            trial, closes = chain.project(man, x[rows] + step[rows])
            # A projection that moves farther than half the step has left this circuit for
            # another component of F = 0 (they come close near a change point): halve.
            moved_off = np.abs(trial - x[rows] - step[rows]).max(1) > 0.5 * np.abs(step[rows]).max(1)
            closes &= ~moved_off
            ct = chain.on_circuit(man, trial)
            rt = ct["D"] - target[rows]
            ft = (rt**2).sum(1)
            good = closes & np.isfinite(ft) & (ft <= f[rows] * (1 + 1e-14) + 1e-300)
            if good.any():
                moved = True
                take = rows[good]
                x[take] = trial[good]
                f[take] = ft[good]
                r[take] = rt[good]
                for key in c:
                    c[key][take] = ct[key][good]
            pending[rows[good]] = False
            step = np.where(pending[:, None], step / 2, 0.0)
            pending &= np.abs(step).max(1) > tol
            if not pending.any():
                break
        if not moved:
            break
    theta, br = chain.closed_joints(man, x)
    # The curve is walked on the double cover of the joints (d' has half angles): a point
    # that went once round phi carries -D, which is the same displacement for the other sign.
    D = man.evaluate(theta, 0, br)[0]
    flip = np.where((D * c["D"]).sum(1) < 0, -1.0, 1.0)
    return Nearest(theta, sign * flip, D, f, br)


def _min_eigenvalue(H: Array) -> Array:
    """Smallest eigenvalue of symmetric (N, n, n) matrices; closed form for n <= 2."""
    n = H.shape[-1]
    if n == 1:
        return H[:, 0, 0]
    if n == 2:
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        return (a + c) / 2 - np.hypot((a - c) / 2, b)
    return np.asarray(np.linalg.eigvalsh(H)[:, 0], dtype=np.float64)
