"""The compiled slider dyads (solver.chains.slider.kernels) against the numpy reference, finite
differences and sliders built by hand.

The reference is ``Problem.fun_grad`` with the kernels switched off: the closed-form nearest
points of :mod:`solver.chains.slider.exact` and the chain's envelope gradient.  The compiled
descent's starts equal the Python driver's bit for bit in ``tests/solver/test_outer.py``
(every chain with a compiled descent, these two included).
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
from solver.chains.kernels import DyadKernels
from solver.synthesis.multistart import run_start
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import Problem, Task, prepare
from tests.solver.test_slider import DESIGN, exact_task, manifold_of

ROOT = Path(__file__).resolve().parents[2]
SCALES = (1e-3, 1.0, 1e3)
CHAIN_NAMES = ["planar_pr", "planar_rp"]

pytestmark = pytest.mark.skipif(not jit.COMPILED, reason="numba is missing or MOTIONSYNTH_NO_JIT is set")


def _task(chain_name: str, q: np.ndarray) -> Task:
    return Task(None, CHAINS[chain_name], q, 1.0, "refined", None, [], 0, 0, 200)


def _cases(chain_name: str, designs: int = 10):
    """(task, design) pairs: random tasks of 10 locations at every scale, designs from
    ``sample_dyad``."""
    rng = np.random.default_rng(11)
    for scale in SCALES:
        for _ in range(3):
            q = planar_quaternion_from_pose(rng.normal(0.0, scale, 10), rng.normal(0.0, scale, 10),
                                            rng.uniform(-np.pi, np.pi, 10))
            task = _task(chain_name, np.ascontiguousarray(q))
            for _ in range(designs):
                yield scale, task, task.chain.family.sample_dyad(rng, task.q)


def _reference(task: Task, params: np.ndarray, monkeypatch: pytest.MonkeyPatch):
    with monkeypatch.context() as m:
        m.setattr(jit, "ENABLED", False)
        problem = Problem(task)
        f, grad = problem.fun_grad(params)
        return f, grad, problem.nearest(params)


def _gradient_rounding(f: float, D: np.ndarray) -> float:
    """The gradient's rounding scale: ``2 sum |r_i| |dD_i/dp|`` with ``|r_i| <= sqrt(f)`` and
    ``|dD/dp|`` of the order of ``|D|`` (at a task scale of 1e3 a slide's last bits move ``r``
    by ``1e-13`` against ``dD/dp ~ 1e3``)."""
    return 2 * np.sqrt(f) * np.abs(D).max() * len(D)


@pytest.mark.parametrize("chain_name", CHAIN_NAMES)
def test_the_kernel_matches_the_reference(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    kernel = CHAINS[chain_name].kernels.exact
    angle = 1 - CHAINS[chain_name].family.slide_joint
    for scale, task, params in _cases(chain_name):
        f0, g0, near = _reference(task, params, monkeypatch)
        f, g, joints, sign, D, sq = kernel(params, task.q)
        assert abs(f - f0) <= 1e-12 * f0, scale
        assert np.linalg.norm(g - g0) <= 1e-8 * np.linalg.norm(g0) + 1e-12 * _gradient_rounding(f0, D), scale
        # the angle is wrapped to [0, 2 pi) on both paths, and the sign goes with it
        assert np.abs(np.angle(np.exp(1j * (joints[:, angle] - near.joints[:, angle])))).max() < 1e-9
        np.testing.assert_allclose(joints[:, 1 - angle], near.joints[:, 1 - angle], rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_array_equal(sign, near.sign)
        np.testing.assert_allclose(D, near.D, rtol=0, atol=1e-12 * (1 + scale))
        np.testing.assert_allclose(sq, near.sqdist, rtol=1e-9, atol=1e-15 * f0)


@pytest.mark.parametrize("chain_name", CHAIN_NAMES)
def test_the_kernels_gradient_matches_finite_differences(chain_name: str) -> None:
    kernel = CHAINS[chain_name].kernels.exact
    length = CHAINS[chain_name].family.length_params
    for k, (scale, task, p) in enumerate(_cases(chain_name, designs=3)):
        g = kernel(p, task.q)[1]
        fd = np.empty(4)
        for i in range(4):
            h = 1e-5 * (max(abs(p[i]), scale) if length[i] else 1.0)
            e = np.zeros(4)
            e[i] = h
            fd[i] = (kernel(p + e, task.q)[0] - kernel(p - e, task.q)[0]) / (2 * h)
        assert np.linalg.norm(fd - g) <= 1e-5 * np.linalg.norm(g), (k, scale, p)


@pytest.mark.parametrize("chain_name", CHAIN_NAMES)
def test_the_kernel_rebuilds_a_slider_built_by_hand(chain_name: str) -> None:
    """On an exact task (slides -2 to 2 in equal steps) every distance is 0, ``D`` is the pose
    and the slides step as the hand-built ones do."""
    n = 8
    locs = exact_task(chain_name, n)
    q = planar_quaternion_from_pose(*np.array([[loc["x"], loc["y"], np.radians(loc["theta_deg"])]
                                               for loc in locs]).T)
    params = manifold_of(chain_name, DESIGN[chain_name]).params
    f, g, joints, sign, D, sq = CHAINS[chain_name].kernels.exact(params, np.ascontiguousarray(q))
    assert f < 1e-24 and sq.max() < 1e-24
    assert np.linalg.norm(g) < 1e-11  # an exact fit is a minimum
    np.testing.assert_allclose(D * sign[:, None], q, atol=1e-12)
    slides = joints[:, CHAINS[chain_name].family.slide_joint]
    np.testing.assert_allclose(np.abs(np.diff(slides)), 4.0 / (n - 1), rtol=1e-10)


@pytest.mark.parametrize("chain_name", CHAIN_NAMES)
def test_the_solver_uses_the_compiled_objective_and_loop(chain_name: str) -> None:
    _, task, params = next(_cases(chain_name))
    kernels = CHAINS[chain_name].kernels
    assert kernels.objective() is not None and kernels.compiled_descent() is not None
    f, g = Problem(task).fun_grad(params)
    fk, gk = kernels.exact(params, task.q)[:2]
    assert f == fk and np.array_equal(g, gk)


@pytest.mark.parametrize("chain_name", CHAIN_NAMES)
def test_compiled_starts_end_where_the_numpy_ones_do(chain_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The example's starts, compiled and with the numpy reference alone (the chain's record
    emptied): the same optima, but for descents that part at rounding level."""
    body = json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())
    task = prepare(parse_synthesis(body | {"starts": 8, "seed": 2}))
    compiled = [run_start(task, i)["objective"] for i in range(8)]
    monkeypatch.setattr(task.chain, "kernels", DyadKernels())
    numpy_path = [run_start(task, i)["objective"] for i in range(8)]
    same = sum(abs(a - b) <= 1e-9 * b for a, b in zip(compiled, numpy_path))
    assert same >= 6, (compiled, numpy_path)
    assert min(compiled) == pytest.approx(min(numpy_path), rel=1e-9)


FALLBACK = """
import json, sys
import numpy as np
from solver import jit
from solver.chains import CHAINS
assert not jit.COMPILED
out = []
for name, params, q in json.load(sys.stdin):
    f, g, joints, sign = CHAINS[name].kernels.exact(np.array(params), np.array(q))[:4]
    out.append([f, g.tolist(), joints.tolist(), sign.tolist()])
print(json.dumps(out))
"""


def test_the_uncompiled_kernels_give_the_same_numbers() -> None:
    """``MOTIONSYNTH_NO_JIT=1`` runs the very same functions as plain Python."""
    cases = [(name, params.tolist(), task.q.tolist()) for name in CHAIN_NAMES
             for k, (_, task, params) in enumerate(_cases(name, designs=1)) if k % 3 == 0]
    env = os.environ | {"MOTIONSYNTH_NO_JIT": "1", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-c", FALLBACK], input=json.dumps(cases), env=env,
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    plain = json.loads(run.stdout)
    assert len(plain) == len(cases)
    for (name, params, q), (f0, g0, j0, s0) in zip(cases, plain):
        f, g, joints, sign, D, _ = CHAINS[name].kernels.exact(np.array(params), np.array(q))
        # equal but for libm's and LLVM's last bits
        assert abs(f - f0) <= 1e-12 * f0
        assert np.linalg.norm(g - np.array(g0)) <= 1e-8 * np.linalg.norm(g0) + 1e-12 * _gradient_rounding(f0, D)
        np.testing.assert_allclose(joints, np.array(j0), rtol=1e-9, atol=1e-9)
        assert sign.tolist() == s0
