"""The compiled kernels of the closed chains (their LoopKernels records) against the numpy
reference: :func:`solver.nearest.refine` (the crank Newton and the circuit walk), the grid's
distances, and for the 4R and the slider four-bars the closure, its circuits and the gradient."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver import jit
from solver.chains import CHAINS
from solver.nearest import points as inner
from solver.synthesis.multistart import prepare
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.starts import start_design
from solver.synthesis.task import Problem

ROOT = Path(__file__).resolve().parents[2]
SLIDER_LOOPS = ["planar_rrrp", "planar_rrpr"]
"""The slider four-bars: the 4R's kernels with a slider dyad driven (solver.chains.slider.loop_kernels)."""

pytestmark = pytest.mark.skipif(not jit.COMPILED, reason="numba is missing or MOTIONSYNTH_NO_JIT is set")


def _task(chain_name: str):
    return prepare(parse_synthesis(json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())))


def _rows(task, rng: np.random.Generator, trials: int = 12, per_location: int = 4):
    """Perturbed starts of the example, each with random crank angles, signs and branches."""
    N = len(task.q)
    for trial in range(trials):
        params, branch = start_design(task, trial)
        params = params * (1 + 0.3 * rng.normal(size=params.size))
        M = per_location * N
        joints = rng.uniform(0, 2 * np.pi, (M, 1))
        if task.chain.n_joints == 2:  # a 4C's slide d1
            joints = np.column_stack([joints, rng.normal(0.0, 0.3, M)])
        yield (task.chain.manifold(params, branch), np.tile(task.q, (per_location, 1)),
               joints, rng.choice([-1.0, 1.0], M), rng.choice([-1.0, 1.0], M),
               float(rng.choice([1.0, 3 * 2 * np.pi / 180])))


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_refinement_is_the_reference(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    task = _task(chain_name)
    rng = np.random.default_rng(3)
    walked = 0
    for man, q, joints, sign, branch, step in _rows(task, rng):
        given = (joints.copy(), sign.copy(), branch.copy())
        fast = inner.refine(man, q, joints, sign, branch, step)
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref = inner.refine(task.chain.manifold(man.params, man.branch), q, joints, sign, branch, step)
        for a, b in zip(given, (joints, sign, branch)):
            assert np.array_equal(a, b), "refine wrote into its arguments"
        both_inf = np.isinf(fast.sqdist) & np.isinf(ref.sqdist)
        assert np.all(both_inf | np.isclose(fast.sqdist, ref.sqdist, rtol=1e-9, atol=1e-300))
        live = ~both_inf
        assert np.allclose(fast.joints[live], ref.joints[live], rtol=0, atol=1e-6)
        assert np.array_equal(fast.branch[live], ref.branch[live])
        assert np.array_equal(fast.sign[live], ref.sign[live])
        assert np.allclose(fast.D[live], ref.D[live], rtol=0, atol=1e-9)
        walked += int((fast.branch != branch)[live].sum())  # only the walk changes a branch
    assert walked > 0, "no row walked past a dead point: the circuit walk went untested"


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_closure_coefficients(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    task = _task(chain_name)
    params, branch = start_design(task, 0)
    theta = np.zeros((37, 2 * task.chain.n_joints))  # open joints; only the crank angle counts
    theta[:, 0] = np.linspace(0, 2 * np.pi, 37)
    if task.chain.n_joints == 2:  # a 4C's slides, which its real closure does not see
        theta[:, 1], theta[:, 3] = np.linspace(-1, 1, 37), 0.3
    fast = task.chain._closure_abc(task.chain.manifold(params, branch), theta)
    monkeypatch.setattr(jit, "ENABLED", False)
    ref = task.chain._closure_abc(task.chain.manifold(params, branch), theta)
    for a, b in zip(fast, ref):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("enabled", [True, False])
def test_projection_closes_at_any_scale(enabled: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """The closure's tolerance follows the size of its terms, which grows with the square of
    the design's: a design 1000 times larger closes where the small one does."""
    monkeypatch.setattr(jit, "ENABLED", enabled)
    chain = CHAINS["planar_4r"]
    params = np.array([0.0, 0.0, -0.3, 0.1, 1.0, 2.0, 0.2, 0.4, -0.2, 1.8])
    for scale in (1.0, 1e3):
        man = chain.manifold(params * scale, 1)
        x, ok = chain.open_joints(man, np.linspace(0.1, 6.0, 25)[:, None])
        assert ok.sum() >= 5
        near = x[ok] + 1e-3 * np.array([1.0, -1.0])
        projected, closes = chain.project(man, near)
        assert closes.all(), scale
        assert np.abs(projected - near).max() < 1e-2


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_grid_distances(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    task = _task(chain_name)
    grid, branch = inner.joint_grid(task.chain, 90)
    rng = np.random.default_rng(11)
    assembled = 0
    for trial in range(6):
        params, br = start_design(task, trial)
        # Perturbed: a seed of two equal dyads has a closure that vanishes identically, whose
        # phi is rounding noise in either path.
        params = params * (1 + 0.1 * rng.normal(size=params.size))
        fast = inner.grid_distances(task.chain.manifold(params, br), grid, branch, task.q)
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref = inner.grid_distances(task.chain.manifold(params, br), grid, branch, task.q)
        assert np.array_equal(np.isinf(fast[0]), np.isinf(ref[0]))
        live = np.isfinite(ref[0])
        assembled += bool(live.any())  # a perturbed slider four-bar may assemble nowhere
        assert np.allclose(fast[0][live], ref[0][live], rtol=1e-10, atol=1e-13)
        assert np.array_equal(fast[1][live], ref[1][live])
        if ref[2] is not None:  # the slides solved on the grid
            assert np.allclose(fast[2][live], ref[2][live], rtol=1e-9, atol=1e-12)
    assert assembled >= 3


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_circuit_arcs(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Dead points and assembled arcs of random designs, rocking ones among them."""
    task = _task(chain_name)
    rng = np.random.default_rng(5)
    ends_seen = set()
    for trial in range(40):
        params, branch = start_design(task, trial % 8)
        params = params * (1 + 0.4 * rng.normal(size=params.size))
        ends, assembles = task.chain.circuit_arcs(task.chain.manifold(params, branch))
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref_ends, ref_assembles = task.chain.circuit_arcs(task.chain.manifold(params, branch))
        assert ends.shape == ref_ends.shape
        assert np.allclose(ends, ref_ends, rtol=0, atol=1e-10)
        assert np.array_equal(assembles, ref_assembles)
        ends_seen.add(ends.size)
    assert {0, 2} <= ends_seen


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_gradient(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled Lagrange-form gradient is the reference's, which matches finite
    differences of the objective (``test_outer_gradient_matches_finite_differences`` in
    tests/solver/test_planar.py and test_spherical.py, which run it compiled)."""
    task = _task(chain_name)
    for trial in range(6):
        params, br = start_design(task, trial)
        man = task.chain.manifold(params, br)
        near = inner.global_nearest(man, task.q)
        r = near.D - near.sign[:, None] * task.q
        fast = man.sqdist_gradient(near.joints, near.branch, r)
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref = task.chain.manifold(params, br).sqdist_gradient(near.joints, near.branch, r)
        assert fast.shape == ref.shape
        assert np.allclose(fast, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_compiled_circuit_choice_is_the_reference() -> None:
    """:func:`best_circuit` against the reference's sums over labelled rows, ties included."""
    from solver.nearest.grid_kernels import best_circuit

    rng = np.random.default_rng(2)
    for trial in range(300):
        G, N, n_labels = 2 * int(rng.integers(2, 8)), int(rng.integers(1, 5)), int(rng.integers(1, 4))
        sq = rng.choice([0.5, 1.0, 2.0], (G, N)) if trial % 3 == 0 else rng.random((G, N))
        sq[rng.random(G) < 0.3] = np.inf
        labels = rng.integers(-1, n_labels, G)
        valid = np.isfinite(sq[:, 0]) & (labels >= 0)
        sums = {c: np.where((valid & (labels == c))[:, None], sq, np.inf).min(0).sum()
                for c in np.unique(labels[labels >= 0])}
        expected = min(sums, key=sums.__getitem__) if sums else -1
        assert best_circuit(sq, labels.astype(np.int64), int(labels.max()) + 1) == expected


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c", *SLIDER_LOOPS])
def test_compiled_objective_is_the_numpy_paths(chain_name: str) -> None:
    """The 4R's objective compiled whole (``LoopKernels.objective``) against the numpy path
    around the same kernels (``Problem.fun_grad`` without it), from the same warm points at
    designs near and far from the warm one's: ``f`` and the gradient to rounding, the same
    basins (branches, and each point's signed ``D``)."""
    task = _task(chain_name)
    rng = np.random.default_rng(5)
    moved = compared = forks = 0
    for trial in range(12):
        params, branch = start_design(task, trial)
        fast, ref = Problem(task, branch), Problem(task, branch)
        assert fast._loop is not None
        ref._loop = None  # the numpy path
        ref.fun(params)
        for scale in (0.003, 0.03, 0.1, 0.3):
            warm = ref.warm
            p = params * (1 + scale * rng.normal(size=params.size))
            fast.warm = ref.warm = warm
            f_ref, g_ref = ref.fun_grad(p)
            f_fast, g_fast = fast.fun_grad(p)
            assert np.isfinite(f_fast) == np.isfinite(f_ref)
            if not np.isfinite(f_ref):
                continue
            compared += 1
            # q and -q are one location: a tie of the two covers' candidates may take either sign
            signed = [w.sign[:, None] * w.D for w in (fast.warm, ref.warm)]
            same = np.isclose(*signed, rtol=0, atol=1e-6).all(1)  # flat minima stop within 1e-8
            if not same.all():
                # A point whose search meets a dead point of the crank may end on either side
                # of it, as rounding decides (the compiled and numpy sums differ in their last
                # bits, and by CPU). Seen once here, a spatial_4c point on an AMD EPYC: the
                # numpy path stopped at the dead point (gradient 3.1 along the crank), the
                # compiled walk went on to a point 0.037 nearer. Tolerated for one point of
                # one design, on which every other point must agree.
                forks += 1
                assert forks == 1 and (~same).sum() == 1, (trial, scale, np.flatnonzero(~same))
                rest = [w.sqdist[same].sum() for w in (fast.warm, ref.warm)]
                assert rest[0] == pytest.approx(rest[1], rel=1e-9)
                ref.warm = warm
                continue
            assert f_fast == pytest.approx(f_ref, rel=1e-9)
            assert np.allclose(g_fast, g_ref, rtol=1e-6, atol=1e-9 * np.abs(g_ref).max())
            assert np.array_equal(fast.warm.branch, ref.warm.branch)
            turn = np.angle(np.exp(1j * (fast.warm.joints - ref.warm.joints)))  # one crank angle mod 2 pi
            assert np.allclose(turn, 0.0, rtol=0, atol=1e-6)
            moved += int((ref.warm.branch != warm.branch).sum())
            ref.warm = warm
    assert compared > 20 and moved > 0, "no point changed branch: the circuit choice went untested"


def test_compiled_circle_basins_are_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """:func:`circle_basin_cells` picks the reference's basin cells of a closed chain's grid
    (two crank circles), least first, padded with the least cell."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        n, N, k = int(rng.integers(3, 12)), int(rng.integers(1, 4)), int(rng.integers(1, 5))
        sq = rng.random((2 * n, N))
        sq[rng.random(2 * n) < 0.3] = np.inf
        fast = inner._basin_cells(sq, (2, n), (1,), k)
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref = inner._basin_cells(sq, (2, n), (1,), k)
        assert fast.shape == ref.shape
        assert np.array_equal(np.sort(fast, 0), np.sort(ref, 0))
        for col in range(N):  # least first, then the padding (the least cell)
            cells = list(fast[:, col])
            least = int(np.argmin(sq[:, col]))
            basins = cells[: next((i for i in range(k) if i and cells[i] == least), k)]
            assert list(np.sort(sq[basins, col], kind="stable")) == list(sq[basins, col])


@pytest.mark.parametrize("chain_name", ["planar_4r", "spherical_4r", "spatial_4c"])
def test_compiled_objective_gradient_matches_finite_differences(chain_name: str) -> None:
    """The gradient of the objective compiled whole against central differences of its own
    ``f``, every evaluation from the same warm points (for small steps, the same basins)."""
    from solver.chains.protocol import LoopKernels

    task = _task(chain_name)
    kernels = task.chain.compiled()
    assert kernels is not None and kernels.objective is not None
    checked = 0
    for trial in range(4):
        params, branch = start_design(task, trial)
        problem = Problem(task, branch)
        problem._loop = None
        if not np.isfinite(problem.fun(params)):
            continue
        joints, sign = LoopKernels.loop_points(problem.warm)[:2]
        q = LoopKernels.loop_task(task.q, branch)

        def f(p: np.ndarray, q: np.ndarray = q, joints: np.ndarray = joints, sign: np.ndarray = sign) -> float:
            return float(kernels.objective(p, q, joints, sign, joints)[0])

        value, grad = kernels.objective(params, q, joints, sign, joints)[:2]
        assert value == pytest.approx(problem.fun(params), rel=1e-9)
        h = 1e-6 * max(1.0, float(np.abs(params).max()))
        unit = np.eye(params.size)
        num = np.array([(f(params + h * e) - f(params - h * e)) / (2 * h) for e in unit])
        assert np.allclose(grad, num, rtol=1e-5, atol=1e-6 * (1 + np.abs(num).max()))
        checked += 1
    assert checked >= 2
