"""The closed-form nearest points of the RR dyads against brute force and the refined search.

Each chain gets 200 random designs with random tasks: planar tasks at translation scales
1e-3, 1 and 1e3, designs from the family's sampler and at random, with tiny, huge and zero
links, pivots at the frames' origins, and tasks on the manifold (distance zero).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from solver.algebra import planar_quaternion_from_pose
from solver.chains import CHAINS
from solver.chains.protocol import Manifold, frame_matrices
from solver.chains.rotary.exact import planar_rr_nearest, spherical_rr_nearest
from solver.nearest import Nearest, nearest_points, refine

DESIGNS = 200
LOCATIONS = 5
BRUTE_GRID = 360
"""Brute-force points per half angle: every point of a 360 x 360 grid of ``(delta, sigma)``
in ``[0, 2 pi)^2`` against both signs of q, then Newton in the joints from the best."""

SIGMA_GRID = 2**14
"""Points of the planar brute force over ``sigma`` alone (:func:`brute_force_sigma`)."""

CLOSED_FORMS = {"planar_rr": planar_rr_nearest, "spherical_rr": spherical_rr_nearest}


def _planar_case(rng: np.random.Generator, i: int) -> tuple[Manifold, np.ndarray]:
    scale = (1e-3, 1.0, 1e3)[i % 3]
    q = planar_quaternion_from_pose(*(rng.normal(0.0, scale, LOCATIONS) for _ in range(2)),
                                    rng.uniform(-np.pi, np.pi, LOCATIONS))
    kind = (i // 3) % 6
    if kind == 0:
        p = CHAINS["planar_rr"].family.sample_dyad(rng, q)
    else:
        p = rng.normal(0.0, scale, 5)
        p[4] *= {1: 1.0, 2: 1e-6, 3: 1e3, 4: 0.0, 5: 1.0}[kind]
        if kind == 5:
            p[[0, 1] if i % 2 else [2, 3]] = 0.0  # a pivot at its frame's origin
    return CHAINS["planar_rr"].manifold(p), q


def _spherical_case(rng: np.random.Generator, i: int) -> tuple[Manifold, np.ndarray]:
    q = rng.normal(size=(LOCATIONS, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    kind = i % 5
    if kind == 0:
        p = CHAINS["spherical_rr"].family.sample_dyad(rng, q)
    else:
        p = rng.uniform(-np.pi, np.pi, 5)
        p[4] = {1: p[4], 2: 1e-7, 3: np.pi - 1e-7, 4: 0.0}[kind]
    return CHAINS["spherical_rr"].manifold(p), q


CASES = {"planar_rr": _planar_case, "spherical_rr": _spherical_case}


def _on_manifold(rng: np.random.Generator, man: Manifold, q: np.ndarray) -> np.ndarray:
    """Replace two of the task's points by manifold points, one with its sign flipped."""
    D = man.evaluate(rng.uniform(0.0, 2 * np.pi, (2, 2)))[0]
    q = q.copy()
    q[:2] = D * np.array([[1.0], [-1.0]])
    return q


@cache
def _cases(name: str) -> list[tuple[Manifold, np.ndarray]]:
    rng = np.random.default_rng(2026)
    out = []
    for i in range(DESIGNS):
        man, q = CASES[name](rng, i)
        if i % 7 == 0:
            q = _on_manifold(rng, man, q)
        out.append((man, q))
    return out


def _floor(q: np.ndarray) -> np.ndarray:
    """The rounding floor of a squared distance to q (N, k): (1e-12 |q|)^2 per point."""
    return (1e-12 * (1.0 + np.abs(q).max(1))) ** 2


def brute_force(man: Manifold, q: np.ndarray) -> Nearest:
    """Best point of a BRUTE_GRID^2 grid of the half angles, then Newton in the joints.

    ``D(delta, sigma) = U(delta) + V(sigma)`` (eq. 16: ``d'`` is a function of ``delta``
    beside one of ``sigma``), so ``U`` and ``V`` come from ``man.evaluate`` on two lines of
    joints and the grid's distances from their products.
    """
    t = np.linspace(0.0, 2 * np.pi, BRUTE_GRID, endpoint=False)
    V = man.evaluate(np.column_stack([t, t]))[0]  # delta = 0
    U = man.evaluate(np.column_stack([t, -t]))[0] - V[0]  # sigma = 0, less D(0, 0)
    # The split itself, checked at random half angles.
    delta, sigma = np.random.default_rng(0).uniform(0, 2 * np.pi, (2, 8))
    split = (man.evaluate(np.column_stack([delta, -delta]))[0] - V[0]
             + man.evaluate(np.column_stack([sigma, sigma]))[0])
    D = man.evaluate(np.column_stack([sigma + delta, sigma - delta]))[0]
    assert np.abs(D - split).max() <= 1e-12 * (1 + np.abs(D).max())
    UV = (U * U).sum(1)[:, None] + (V * V).sum(1)[None, :] + 2 * U @ V.T
    Uq, Vq = U @ q.T, V @ q.T
    cells, signs = [], []
    for k in range(len(q)):
        Dq = Uq[:, k, None] + Vq[None, :, k]
        cell = int(np.argmin(UV - 2 * np.abs(Dq)))
        cells.append(cell)
        signs.append(1.0 if Dq.flat[cell] >= 0 else -1.0)
    delta, sigma = t[np.array(cells) // BRUTE_GRID], t[np.array(cells) % BRUTE_GRID]
    start = np.column_stack([sigma + delta, sigma - delta])
    return refine(man, q, start, np.array(signs))


def _stationary(man: Manifold, near: Nearest, q: np.ndarray, rtol: float) -> np.ndarray:
    """Where (N,) the gradient of ``|D - s q|^2`` by the joints vanishes.

    Judged along the half angles, ``d/dsigma = d/dtheta + d/dphi`` and ``d/ddelta =
    d/dtheta - d/dphi``: with a tiny link ``D`` barely moves with ``delta``, and a gradient
    by theta and phi alone would not see that direction.  ``g = 2 D_u . r`` with
    ``r = D - s q`` must be below ``rtol`` times its Cauchy-Schwarz bound
    ``2 |D_u| |r|``, plus the bound's rounding floor.
    """
    D, _, J = man.evaluate(near.joints, 1)
    r = D - near.sign[:, None] * q
    Ju = np.stack([J[:, 0] + J[:, 1], J[:, 0] - J[:, 1]], 1)  # (N, 2, k): sigma, delta
    g = 2 * np.einsum("njk,nk->nj", Ju, r)
    size = np.linalg.norm(Ju, axis=2) + 1e-15 * np.linalg.norm(J, axis=2).max(1)[:, None]
    floor = 1e-15 * (1 + np.abs(q).max(1))
    return np.all(np.abs(g) <= 2 * size * (rtol * np.linalg.norm(r, axis=1) + floor)[:, None], axis=1)


def brute_force_sigma(man: Manifold, q: np.ndarray) -> Nearest:
    """A planar dyad's best point on a dense grid of ``sigma``, then Newton in the joints.

    For fixed ``sigma`` the points ``U(delta) + V(sigma)`` are a circle in the translation
    components (``U`` does not move the rotation components), whose nearest point to a
    target is on the ray from its centre.  The circle is found from three manifold points,
    independently of :mod:`solver.chains.rotary.exact`; the grid resolves the narrow basins of
    large tasks that a 2D grid misses.
    """
    t = np.linspace(0.0, 2 * np.pi, SIGMA_GRID, endpoint=False)
    V = man.evaluate(np.column_stack([t, t]))[0]  # delta = 0
    ring = man.evaluate(np.array([[0.0, 0.0], [np.pi / 2, -np.pi / 2], [np.pi, -np.pi]]))[0] - V[0]
    assert np.abs(ring[:, 2:]).max() <= 1e-12 * (1 + np.abs(V).max())
    centre = (ring[0, :2] + ring[2, :2]) / 2
    radius = np.linalg.norm(ring[0, :2] - centre)
    sq = []
    for sgn in (1.0, -1.0):
        tx = sgn * q[None, :, 0] - V[:, None, 0] - centre[0]  # (S, N)
        ty = sgn * q[None, :, 1] - V[:, None, 1] - centre[1]
        rz, rw = sgn * q[None, :, 2] - V[:, None, 2], sgn * q[None, :, 3] - V[:, None, 3]
        sq.append((np.hypot(tx, ty) - radius) ** 2 + rz * rz + rw * rw)
    cell = np.argmin(np.minimum(*sq), axis=0)
    rows = np.arange(len(q))
    sign = np.where(sq[0][cell, rows] <= sq[1][cell, rows], 1.0, -1.0)
    # The circle point on the ray to the target, and the delta that reaches it.
    w = (sign[:, None] * q - V[cell])[:, :2] - centre
    r0, r1 = ring[0, :2] - centre, ring[1, :2] - centre
    delta = np.arctan2(w @ r1, w @ r0)
    sigma = t[cell]
    return refine(man, q, np.column_stack([sigma + delta, sigma - delta]), sign)


@pytest.mark.parametrize("name", CLOSED_FORMS)
def test_never_worse_than_brute_force_and_agrees_where_it_converged(name: str) -> None:
    agree = converged = 0
    for man, q in _cases(name):
        cf = CLOSED_FORMS[name](man, q)
        brute = [brute_force(man, q)] + ([brute_force_sigma(man, q)] if name == "planar_rr" else [])
        best = np.argmin([b.sqdist for b in brute], axis=0)
        bf = brute[0]
        for k, b in enumerate(brute[1:], 1):
            bf = Nearest(*(np.where((best == k).reshape((-1,) + (1,) * (x.ndim - 1)), y, x)
                           for x, y in zip((bf.joints, bf.sign, bf.D, bf.sqdist),
                                           (b.joints, b.sign, b.D, b.sqdist))))
        tol = 1e-10 * bf.sqdist + _floor(q)
        assert np.all(cf.sqdist <= bf.sqdist + tol), (man.params, q, cf.sqdist, bf.sqdist)
        # Converged: Newton ended on a stationary point (it stalls short of an exact fit
        # where a tiny link leaves one direction nearly flat).
        done = _stationary(man, bf, q, 1e-6)
        converged += int(done.sum())
        agree += int((done & (np.abs(cf.sqdist - bf.sqdist) <= tol)).sum())
    # Newton stalls along delta on the tiny links (about 5% of the planar points); where a
    # converged brute force differs, its grid missed a basin narrower than a cell, and the
    # closed form is lower (asserted above).
    assert converged >= 0.9 * DESIGNS * LOCATIONS
    assert agree >= 0.99 * converged, (agree, converged)


@pytest.mark.parametrize("name", CLOSED_FORMS)
def test_never_worse_than_the_refined_search(name: str) -> None:
    for man, q in _cases(name):
        cf, ref = CLOSED_FORMS[name](man, q), nearest_points(man, q)
        assert np.all(cf.sqdist <= ref.sqdist * (1 + 1e-10) + _floor(q)), (man.params, q)


@pytest.mark.parametrize("name", CLOSED_FORMS)
def test_reports_the_manifold_point_and_its_distance(name: str) -> None:
    for man, q in _cases(name):
        near = CLOSED_FORMS[name](man, q)
        assert near.joints.shape == (len(q), 2) and near.branch is None
        assert np.all((near.joints >= 0) & (near.joints < 2 * np.pi))
        assert set(np.unique(near.sign)) <= {-1.0, 1.0}
        D = man.evaluate(near.joints)[0]
        size = 1.0 + np.abs(q).max()
        assert np.abs(near.D - D).max() <= 1e-12 * size
        exact = ((D - near.sign[:, None] * q) ** 2).sum(1)
        assert np.all(np.abs(near.sqdist - exact) <= 1e-12 * exact + _floor(q))
        # The sign is the nearer of q and -q.
        other = ((D + near.sign[:, None] * q) ** 2).sum(1)
        assert np.all(near.sqdist <= other + _floor(q))


@pytest.mark.parametrize("name", CLOSED_FORMS)
def test_joints_are_stationary_minima(name: str) -> None:
    for man, q in _cases(name):
        near = CLOSED_FORMS[name](man, q)
        assert np.all(_stationary(man, near, q, 1e-8)), (man.params, q)
        # A minimum, not a saddle: the Hessian 2 (J J^T + sum_k r_k D_k'') is not negative.
        D, _, J, H = man.evaluate(near.joints, 2)
        r = D - near.sign[:, None] * q
        hess = 2 * (np.einsum("njk,nik->nji", J, J) + np.einsum("njik,nk->nji", H, r))
        lowest = np.linalg.eigvalsh(hess)[:, 0]
        assert np.all(lowest >= -1e-8 * np.abs(hess).max(axis=(1, 2))), (man.params, q, lowest)


def test_the_rr_dyads_alone_carry_a_closed_form() -> None:
    rng = np.random.default_rng(5)
    for name, solve in CLOSED_FORMS.items():
        chain = CHAINS[name]
        assert chain.exact is solve
        man, q = CASES[name](rng, 1)
        np.testing.assert_array_equal(chain.exact(man, q).joints, solve(man, q).joints)
    for name in ("planar_4r", "spherical_4r", "spatial_cc", "spatial_4c"):
        assert getattr(CHAINS[name], "exact", None) is None


def test_spatial_cc_couples_its_half_angles() -> None:
    """Why spatial_cc has no closed form (closed_form's docstring): with the slides solved
    exactly, the distance is not a sum of a function of delta and one of sigma."""
    rng = np.random.default_rng(11)
    chain = CHAINS["spatial_cc"]
    p = rng.normal(size=10)
    man = chain.manifold(p)
    M, _ = frame_matrices(chain.family, p)
    W = M[:4, :4].T @ M[4:, :4]
    assert np.abs(M[:4, :4].T @ M[:4, :4] - np.eye(4)).max() < 1e-12
    assert np.abs(W + W.T).max() < 1e-12  # skew, as transference says
    assert np.abs(W[:2, :2]).max() < 1e-12 and np.abs(W[2:, 2:]).max() < 1e-12
    assert np.abs(W[:2, 2:]).max() > 1e-3  # the coupling block kappa comes from
    q = np.zeros((1, 8))
    q[0, :4] = rng.normal(size=4)
    q[0, :4] /= np.linalg.norm(q[0, :4])
    q[0, 4:] = rng.normal(size=4)

    def reduced(delta: float, sigma: float) -> float:
        """``|D - q|^2`` at the half angles, minimised over the slides (it is quadratic)."""
        x = np.array([[sigma + delta, 0.0, sigma - delta, 0.0]])
        D0 = man.evaluate(x)[0][0]
        Dx = man.evaluate(x, 1)[2][0][[1, 3]]  # dD/d(d1, c1): D is affine in the slides
        slides, *_ = np.linalg.lstsq(Dx.T, q[0] - D0, rcond=None)
        return float(((D0 + slides @ Dx - q[0]) ** 2).sum())

    # The docstring's form: real part, then the dual residual along n(delta) and e(sigma).
    R = M[:4, :4]
    p_r, p_d = R.T @ q[0, :4], R.T @ q[0, 4:]
    alpha, a = p[8], p[9]
    L1, L2, dL1, dL2 = np.sin(alpha / 2), np.cos(alpha / 2), np.cos(alpha / 2) / 2, -np.sin(alpha / 2) / 2

    def docstring_form(delta: float, sigma: float) -> float:
        n, e = np.array([np.cos(delta), np.sin(delta)]), np.array([np.sin(sigma), np.cos(sigma)])
        kappa = n @ W[:2, 2:] @ e
        real = ((np.concatenate([L1 * n, L2 * e]) - p_r) ** 2).sum()
        return float(real + (a * dL1 + L2 * kappa - n @ p_d[:2]) ** 2
                     + (a * dL2 - L1 * kappa - e @ p_d[2:]) ** 2)

    d1, d2, s1, s2 = rng.uniform(0, 2 * np.pi, 4)
    for delta, sigma in ((d1, s1), (d2, s2), (d1, s2), (d2, s1)):
        assert docstring_form(delta, sigma) == pytest.approx(reduced(delta, sigma), rel=1e-10)
    mixed = reduced(d1, s1) + reduced(d2, s2) - reduced(d1, s2) - reduced(d2, s1)
    assert abs(mixed) > 1e-3
