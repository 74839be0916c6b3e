"""The compiled open-chain kernels (solver.chains.rotary.exact_kernels, solver.chains.spatial.dyad_kernels)
against the numpy reference path.

The reference is ``Problem.fun_grad`` with the kernels switched off: the closed-form
nearest points of :mod:`solver.chains.rotary.exact` and the envelope gradient of the chain.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver import jit
from solver.algebra import planar_quaternion_from_pose
from solver.chains import CHAINS
from solver.chains.rotary import exact_kernels
from solver.synthesis.task import Problem, Task

ROOT = Path(__file__).resolve().parents[2]
SCALES = (1e-3, 1.0, 1e3)

pytestmark = pytest.mark.skipif(not jit.COMPILED, reason="numba is missing or MOTIONSYNTH_NO_JIT is set")


def _exact(chain_name: str):
    """``(params, q) -> (f, grad, joints, sign)`` of a chain's exact kernel."""
    kernel = CHAINS[chain_name].kernels.exact
    return lambda params, q: kernel(params, q)[:4]


def _task(chain_name: str, q: np.ndarray) -> Task:
    return Task(None, CHAINS[chain_name], q, 1.0, "refined", None, [], 0, 0, 200)


def _random_task(chain_name: str, rng: np.random.Generator, scale: float, n: int = 10) -> Task:
    """A task of ``n`` random locations; planar translations of size ``scale``."""
    if chain_name == "planar_rr":
        q = planar_quaternion_from_pose(rng.normal(0.0, scale, n), rng.normal(0.0, scale, n),
                                        rng.uniform(-np.pi, np.pi, n))
    else:
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    return _task(chain_name, np.ascontiguousarray(q))


def _cases(chain_name: str, designs: int = 15):
    """(task, design) pairs: random tasks at every scale (spherical: one, rotations have no
    scale), each with designs from ``sample_dyad``."""
    rng = np.random.default_rng(7)
    for scale in SCALES if chain_name == "planar_rr" else (1.0,):
        for _ in range(4):
            task = _random_task(chain_name, rng, scale)
            for _ in range(designs):
                yield task, task.chain.family.sample_dyad(rng, task.q)


def _reference(task: Task, params: np.ndarray, monkeypatch: pytest.MonkeyPatch):
    with monkeypatch.context() as m:
        m.setattr(jit, "ENABLED", False)
        problem = Problem(task)
        f, grad = problem.fun_grad(params)
        return f, grad, problem.nearest(params)


@pytest.mark.parametrize("chain_name", ["planar_rr", "spherical_rr"])
def test_kernel_matches_the_reference(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    kernel = _exact(chain_name)
    for task, params in _cases(chain_name):
        f0, g0, near = _reference(task, params, monkeypatch)
        f, g, joints, sign = kernel(params, task.q)
        assert abs(f - f0) <= 1e-10 * f0
        assert np.linalg.norm(g - g0) <= 1e-8 * np.linalg.norm(g0)
        # The joints are wrapped to [0, 2 pi) on both paths, and the sign goes with them.
        turn = np.angle(np.exp(1j * (joints - near.joints)))
        assert np.abs(turn).max() < 1e-6
        np.testing.assert_array_equal(sign, near.sign)


def _scan(params: np.ndarray, q: np.ndarray, warm: np.ndarray | None = None):
    """The planar loop's scan, ``(f, grad, joints, sign)``, without warm points (or with them)."""
    if warm is None:
        warm = np.full((q.shape[0], 2), np.nan)
    return exact_kernels.planar_rr_warm_objective(params, q, warm, np.ones(q.shape[0]), 0)[:4]


def test_problem_uses_the_kernel() -> None:
    task, params = next(_cases("spherical_rr"))
    f, g = Problem(task).fun_grad(params)
    fk, gk, _, _ = _exact("spherical_rr")(params, task.q)
    assert f == fk and np.array_equal(g, gk)
    assert CHAINS["planar_rr"].kernels.objective() is None  # it follows warm points
    assert CHAINS["spatial_cc"].kernels.objective() is None


def test_problem_follows_the_planar_scan_from_warm_points() -> None:
    """The first evaluation of a planar_rr descent is the exact search; the next ones the
    scan with the last points as warm candidates."""
    task, params = next(_cases("planar_rr"))
    problem = Problem(task)
    f0, _ = problem.fun_grad(params)
    fe, _, joints, _ = _exact("planar_rr")(params, task.q)
    assert f0 == pytest.approx(fe, rel=1e-12)
    moved = params + 1e-3
    f1, g1 = problem.fun_grad(moved)
    fk, gk, _, _ = _scan(moved, task.q, np.hstack([joints, joints]))
    assert f1 == fk and np.array_equal(g1, gk)


def test_the_loop_scan_finds_the_exact_nearest_points_but_where_a_basin_is_narrow() -> None:
    """The outer loop's scan is never below the exact search, and equal to it on almost every
    random design; with the exact points as its warm points, on every one."""
    equal = total = 0
    for task, params in _cases("planar_rr", designs=40):
        f, g, joints, _ = _exact("planar_rr")(params, task.q)
        fs, gs, js, _ = _scan(params, task.q)
        assert fs >= f * (1 - 1e-12)
        total += 1
        if abs(fs - f) <= 1e-10 * f:
            equal += 1
            assert np.linalg.norm(gs - g) <= 1e-8 * np.linalg.norm(g)
            assert np.abs(np.angle(np.exp(1j * (js - joints)))).max() < 1e-6
        fw, _, jw, _ = _scan(params, task.q, joints)
        assert abs(fw - f) <= 1e-10 * f
        assert np.abs(np.angle(np.exp(1j * (jw - joints)))).max() < 1e-6
    assert equal >= 0.95 * total, (equal, total)


LOOP = [("planar_rr", _exact("planar_rr")), ("planar_rr", _scan),
        ("spherical_rr", _exact("spherical_rr"))]


@pytest.mark.parametrize("chain_name, kernel", LOOP, ids=["planar_rr", "planar_rr-scan", "spherical_rr"])
def test_gradient_matches_finite_differences(chain_name: str, kernel) -> None:
    rng = np.random.default_rng(3)
    for scale in SCALES if chain_name == "planar_rr" else (1.0,):
        task = _random_task(chain_name, rng, scale)
        size = scale if chain_name == "planar_rr" else 1.0
        for _ in range(5):
            p = task.chain.family.sample_dyad(rng, task.q)
            _, g, _, _ = kernel(p, task.q)
            fd = np.empty(5)
            for i in range(5):
                h = 1e-5 * max(abs(p[i]), size)
                e = np.zeros(5)
                e[i] = h
                fd[i] = (kernel(p + e, task.q)[0] - kernel(p - e, task.q)[0]) / (2 * h)
            assert np.linalg.norm(fd - g) <= 1e-5 * np.linalg.norm(g), (scale, p)


FALLBACK = """
import json, sys
import numpy as np
from solver import jit
from solver.chains import CHAINS
from solver.chains.rotary import exact_kernels
assert not jit.COMPILED
cases = json.load(sys.stdin)
out = []
for name, params, q in cases:
    params, q = np.array(params), np.array(q)
    warm = np.full((len(q), 2), np.nan)
    exact = CHAINS[name].kernels.exact(params, q)[:4]
    loop = (exact_kernels.planar_rr_warm_objective(params, q, warm, np.ones(len(q)), 0)[:4]
            if name == "planar_rr" else exact)
    for f, g, joints, sign in (exact, loop):
        out.append([f, g.tolist(), joints.tolist(), sign.tolist()])
print(json.dumps(out))
"""


def test_uncompiled_fallback_gives_the_same_numbers() -> None:
    """``MOTIONSYNTH_NO_JIT=1`` runs the very same functions as plain Python."""
    cases = []
    for name in ("planar_rr", "spherical_rr"):
        for k, (task, params) in enumerate(_cases(name, designs=1)):
            if k % 2 == 0:
                cases.append((name, params.tolist(), task.q.tolist()))
    env = os.environ | {"MOTIONSYNTH_NO_JIT": "1", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-c", FALLBACK], input=json.dumps(cases), env=env,
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    plain = json.loads(run.stdout)
    compiled = [(name, kernel, params, q) for name, params, q in cases
                for kernel in (_exact(name), _scan if name == "planar_rr" else _exact(name))]
    assert len(compiled) == len(plain)
    for (_name, kernel, params, q), (f0, g0, j0, s0) in zip(compiled, plain):
        f, g, joints, sign = kernel(np.array(params), np.array(q))
        # Equal but for libm's and LLVM's last bits, which the rounding of a small
        # residual r in 2 sum r . dD/dp magnifies in the gradient: the reference's bounds.
        assert abs(f - f0) <= 1e-12 * f0
        assert np.linalg.norm(g - np.array(g0)) <= 1e-8 * np.linalg.norm(g0)
        assert np.abs(np.angle(np.exp(1j * (joints - np.array(j0))))).max() < 1e-8
        assert sign.tolist() == s0


WARM_IN_A_FRESH_PROCESS = """
import json, time
from solver.warmup import warm_kernels, warm_up_calls
compiled = lambda: [bool(k.signatures) for k, _ in warm_up_calls()]
before = compiled()
t0 = time.perf_counter()
first = warm_kernels()
took = time.perf_counter() - t0
again = warm_kernels()
print(json.dumps({"before": before, "after": compiled(), "first": first, "took": took, "again": again}))
"""


@pytest.mark.compile
def test_warm_kernels_reports_the_time_it_took_once() -> None:
    """In a process of its own: the suite's conftest has warmed the kernels of this one, so
    here a warm_kernels that returned anything would pass."""
    run = subprocess.run([sys.executable, "-c", WARM_IN_A_FRESH_PROCESS], capture_output=True,
                         text=True, timeout=900, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert not any(out["before"]) and all(out["after"])  # it compiled or loaded every kernel
    assert 0.0 < out["first"] <= out["took"]  # the seconds it took, no more
    assert out["again"] == 0.0  # once per process


WARM_THEN_SOLVE = """
import json, sys
from pathlib import Path
from solver import compiled_algebra, warm_kernels
from solver.chains.planar import family as planar
from solver.chains.rotary import dprime as rotary_dprime, exact_kernels, loop_kernels as rotary_loop
from solver.chains.spatial import dprime as spatial_dprime, dyad_kernels, loop_kernels as spatial_loop
from solver.chains.spatial import family as spatial
from solver.chains.spherical import family as spherical
from solver.chains.slider import kernels as slider_kernels, loop_kernels as slider_loop
from solver.descent import bfgs, compiled
from solver.nearest import grid_kernels
from solver.synthesis.multistart import prepare, run_start
from solver.synthesis.schema import parse_synthesis

MODULES = (compiled_algebra, rotary_dprime, exact_kernels, rotary_loop, spatial_dprime, dyad_kernels, spatial_loop,
           grid_kernels, bfgs, compiled, planar, spherical, spatial, slider_kernels, slider_loop)

def signatures():
    return {(m.__name__, n): list(getattr(m, n).signatures) for m in MODULES
            for n in dir(m) if hasattr(getattr(m, n), "signatures")}

warm_kernels()
before = signatures()
for path in sorted(Path(sys.argv[1]).glob("*.json")):
    body = json.loads(path.read_text())
    if "chain" in body:
        task = prepare(parse_synthesis(dict(body, starts=2, seed=0)))
        run_start(task, 0)
        run_start(task, 1)
print(json.dumps(sorted(f"{m}.{n}" for (m, n), sigs in signatures().items() if sigs != before[m, n])))
"""


def test_the_warm_up_covers_every_type_a_solve_passes() -> None:
    """A kernel type first met in a request is compiled, or loaded from the disk cache, by
    every forked horse again: the warm-up must have met every type the six chains pass
    (numpy's read-only flag counts as a type)."""
    done = subprocess.run(
        [sys.executable, "-c", WARM_THEN_SOLVE, str(ROOT / "examples")],
        capture_output=True, text=True, check=True, cwd=ROOT, timeout=1200,
    )
    assert json.loads(done.stdout.strip().splitlines()[-1]) == []


def test_narrow_basins_at_a_large_scale(monkeypatch: pytest.MonkeyPatch) -> None:
    """Designs 0.1 to 10 times the task's size, translations of 1e3: pairs of roots of
    ``P`` closer than its rounding resolves, which only the double-root candidates find
    (without them f was up to 13% too large on 59 of 1000 such designs).  Only f is
    compared: there the reference's own gradient moves by 1e-7 when the design moves by
    4e-16, so no path's gradient is known to 1e-8."""
    rng = np.random.default_rng(11)
    kernel = _exact("planar_rr")
    for _ in range(8):
        task = _random_task("planar_rr", rng, 1e3, 12)
        for _ in range(10):
            params = task.chain.family.sample_dyad(rng, task.q) * rng.uniform(0.1, 10)
            f0, _, _ = _reference(task, params, monkeypatch)
            assert abs(kernel(params, task.q)[0] - f0) <= 1e-10 * f0


# -- spatial_cc: the compiled warm refinement, grid search and basins -----------------------------
def _cc_cases(count: int = 12):
    """(task, design, warm nearest points at a nearby design) on the CC example and on a
    random task ten times its size."""
    from solver.synthesis.multistart import prepare
    from solver.synthesis.schema import parse_synthesis

    rng = np.random.default_rng(11)
    task = prepare(parse_synthesis(json.loads((ROOT / "examples/spatial_cc.json").read_text())))
    chain = task.chain
    for k in range(count):
        q = task.q.copy()
        if k % 2:
            q[:, 4:] *= 10.0  # translations ten times larger
        t = _task("spatial_cc", np.ascontiguousarray(q))
        p = chain.family.sample_dyad(rng, t.q)
        with pytest.MonkeyPatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            from solver.nearest import nearest_points

            warm = nearest_points(chain.manifold(p), t.q, "refined")
        yield t, p + 1e-2 * rng.normal(size=p.size), warm


def test_cc_warm_refinement_matches_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    from solver.nearest import refine

    for task, p, warm in _cc_cases():
        man = task.chain.manifold(p)
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            ref = refine(man, task.q, warm.joints, warm.sign, None, 1.0)
            r = ref.D - ref.sign[:, None] * task.q
            g_ref = man.sqdist_gradient(ref.joints, None, r).sum(0)
        f, g, near = CHAINS["spatial_cc"].kernels.warm_objective()(p, task.q, warm, warm)
        assert abs(f - ref.objective) <= 1e-10 * ref.objective
        np.testing.assert_allclose(near.sqdist, ref.sqdist, rtol=1e-9, atol=1e-18)
        assert np.abs(near.joints - ref.joints).max() < 1e-6
        assert np.linalg.norm(g - g_ref) <= 1e-8 * np.linalg.norm(g_ref)
        # and solver.nearest.refine dispatches to the same kernel
        fast = refine(man, task.q, warm.joints, warm.sign, None, 1.0)
        np.testing.assert_array_equal(fast.sqdist, near.sqdist)


def test_cc_warm_gradient_matches_finite_differences() -> None:
    for task, p, warm in list(_cc_cases(6)):
        objective = CHAINS["spatial_cc"].kernels.warm_objective()
        _, g, near = objective(p, task.q, warm, warm)
        fd = np.empty(p.size)
        for i in range(p.size):
            h = 1e-6 * max(abs(p[i]), 1.0)
            e = np.zeros(p.size)
            e[i] = h
            # from the converged points: the envelope theorem's f, not another basin's
            fd[i] = (objective(p + e, task.q, near, near)[0] - objective(p - e, task.q, near, near)[0]) / (2 * h)
        assert np.linalg.norm(fd - g) <= 1e-5 * np.linalg.norm(g)


def test_cc_grid_distances_and_basins_match_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    from solver.nearest.points import _basin_cells, grid_distances, joint_grid

    for n in (24, 61):
        grid, _ = joint_grid(CHAINS["spatial_cc"], n)
        for task, p, _ in list(_cc_cases(4)):
            man = task.chain.manifold(p)
            with monkeypatch.context() as m:
                m.setattr(jit, "ENABLED", False)
                sq0, s0, _ = grid_distances(man, grid, None, task.q)
                cells0 = _basin_cells(sq0, (n, n), (0, 1), 8)
            sq, s, _ = grid_distances(man, grid, None, task.q)
            np.testing.assert_allclose(sq, sq0, rtol=1e-9, atol=1e-12 * sq0.max())
            assert (s == s0).mean() > 0.999  # a tie of the two signs may round either way
            cells = _basin_cells(sq0, (n, n), (0, 1), 8)
            # the same minima; argpartition leaves its k in any order
            np.testing.assert_array_equal(np.sort(sq0[cells, np.arange(sq0.shape[1])], 0),
                                          np.sort(sq0[cells0, np.arange(sq0.shape[1])], 0))


@pytest.mark.parametrize("family", ["planar", "spherical", "spatial"])
def test_compiled_dprime_is_the_numpy_one(family: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """d' and its derivatives, compiled row by row, against the numpy terms."""
    from solver.chains.rotary.dprime import rotary_dprime
    from solver.chains.spatial.dprime import spatial_dprime

    rng = np.random.default_rng(5)
    for shape in [(), (7,), (3, 5)]:
        if family == "spatial":
            x, link = rng.normal(size=shape + (4,)), rng.normal(size=2)
            fast = [spatial_dprime(x, link, order) for order in range(3)]
        else:
            x = rng.normal(size=shape + (2,))
            link = (0.3, 1.0, 0.5, 0.0) if family == "planar" else tuple(rng.normal(size=4))
            fast = [rotary_dprime(x, link, order) for order in range(3)]
        with monkeypatch.context() as m:
            m.setattr(jit, "ENABLED", False)
            f = spatial_dprime if family == "spatial" else rotary_dprime
            slow = [f(x, link, order) for order in range(3)]
        for a, b in zip(fast, slow):
            assert len(a) == len(b)
            for u, v in zip(a, b):
                assert u.shape == v.shape
                np.testing.assert_allclose(u, v, rtol=1e-14, atol=1e-15)
