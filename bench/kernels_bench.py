"""Compiled nested objectives (the chains' kernels) against the numpy reference, on one core.

For each open chain's example task (``examples/<chain>.json``, through ``parse_synthesis`` and
``prepare``), in this process:

- per evaluation: ``Problem.fun_grad`` with the kernel and without it
  (:data:`solver.jit.ENABLED`) at a design just moved from the one evaluated before (as
  in the outer loop, whose last points planar_rr's scan follows), median over ``--designs``
  designs from ``sample_dyad`` of the best of ``--repeat`` timings, and the largest relative
  differences of ``f`` and ``grad`` between the two;
- per start: :func:`solver.synthesis.multistart.run_start` of starts ``0 .. --starts - 1`` with the
  whole outer loop compiled (``compiled loop``, :meth:`solver.synthesis.task.Problem.descend`),
  with the compiled objective driven by the Python loop (``python loop``) and with the
  numpy reference (``reference``): the median wall time and the ratios, the best
  objective of each and how many starts reach within 1e-6 of the best;
- a profile of ``--profile`` kernel starts: where a start's time goes once the kernel is in;
- for each closed chain (``planar_4r``, ``spherical_4r``, ``spatial_4c``) the same per-start
  comparison over ``--closed-starts`` starts: the compiled inner solve
  (the chains' :class:`~solver.chains.protocol.LoopKernels`) against the numpy reference, which takes seconds a start.

Then the compile time: a fresh interpreter with an empty ``NUMBA_CACHE_DIR`` runs
:func:`solver.warm_kernels` (it compiles), and a second one with the same directory
(it loads the cache); each prints its import and warm times.

    python bench/kernels_bench.py [--designs 50] [--repeat 5] [--starts 32] [--profile 16]
                                  [--closed-starts 6]
"""

from __future__ import annotations

from common import time_to_best  # noqa: F401  # first: it pins one core before numpy loads

# isort: split

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from solver import jit, warm_kernels
from solver.chains import OpenChain
from solver.synthesis.multistart import run_start
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import Problem, Task, prepare

ROOT = Path(__file__).resolve().parents[1]
REACH = 1e-6
"""A start reaches the best when its objective is within this fraction of it."""


def example_task(chain_name: str, starts: int) -> Task:
    body = json.loads((ROOT / "examples" / f"{chain_name}.json").read_text())
    return prepare(parse_synthesis(body | {"starts": starts}))


def per_evaluation(task: Task, designs: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    params = [task.chain.family.sample_dyad(rng, task.q) for _ in range(designs)]
    times: dict[bool, list[float]] = {True: [], False: []}
    values: dict[bool, list[tuple[float, np.ndarray]]] = {True: [], False: []}
    for on in (True, False):
        jit.ENABLED = on
        for p in params:
            best = np.inf
            moved = p + 1e-9 * (1 + np.abs(p))
            for _ in range(repeat):
                # An evaluation of the outer loop: the design before it is the warm one
                # (planar_rr's scan follows its points), and a fresh problem each time, as
                # the reference path caches its last design.
                problem = Problem(task)
                problem.fun_grad(p)
                t0 = time.perf_counter()
                out = problem.fun_grad(moved)
                best = min(best, time.perf_counter() - t0)
            times[on].append(best)
            values[on].append(out)
    jit.ENABLED = True
    df = max(abs(a[0] - b[0]) / abs(b[0]) for a, b in zip(values[True], values[False]))
    dg = max(float(np.abs(a[1] - b[1]).max() / np.abs(b[1]).max())
             for a, b in zip(values[True], values[False]))
    k, r = float(np.median(times[True])), float(np.median(times[False]))
    print(f"  per evaluation ({designs} designs, best of {repeat}): kernel {k * 1e6:8.1f} us, "
          f"reference {r * 1e6:8.1f} us, ratio {r / k:5.1f}x; "
          f"max rel diff f {df:.1e}, grad {dg:.1e}")


def _configure(label: str) -> None:
    """``compiled loop``: the open chains' whole outer loop compiled (Problem.descend);
    ``python loop``: the same objective, compiled, driven by solver.descent.bfgs.bfgs;
    ``reference``: the numpy reference objective (no kernel)."""
    jit.ENABLED = label != "reference"
    jit.LOOP_ENABLED = label == "compiled loop"


def per_start(task: Task, starts: int) -> None:
    loop = isinstance(task.chain, OpenChain) and task.chain.kernels.descent is not None
    labels = (["compiled loop"] if loop else []) + ["python loop", "reference"]
    runs: dict[str, list[dict]] = {}
    for label in labels:
        _configure(label)
        runs[label] = []
        for i in range(starts):
            t0 = time.perf_counter()
            r = run_start(task, i)
            r["wall_s"] = time.perf_counter() - t0
            runs[label].append(r)
    _configure("compiled loop")
    best = min(r["objective"] for rs in runs.values() for r in rs if r["objective"] is not None)
    med = {label: float(np.median([r["wall_s"] for r in rs])) for label, rs in runs.items()}
    for label, rs in runs.items():
        obj = [r["objective"] for r in rs if r["objective"] is not None]
        reach = sum(o <= best * (1 + REACH) for o in obj)
        evals = float(np.median([r["evaluations"] for r in rs]))
        print(f"  per start ({starts} starts) {label:13s}: median {med[label] * 1e3:7.2f} ms, "
              f"median evaluations {evals:4.0f}, best {min(obj):.9e}, reach best {reach}/{starts}")
    fast = labels[0]
    for other in labels[1:]:
        same = sum(a["objective"] is not None and b["objective"] is not None
                   and abs(a["objective"] - b["objective"]) <= 1e-9 * abs(b["objective"])
                   for a, b in zip(runs[fast], runs[other]))
        print(f"  per start ratio {other} / {fast}: {med[other] / med[fast]:5.1f}x; "
              f"starts with the same objective (1e-9 rel): {same}/{starts}")


def profile(task: Task, starts: int) -> None:
    prof = cProfile.Profile()
    prof.enable()
    for i in range(starts):
        run_start(task, i)
    prof.disable()
    stats = pstats.Stats(prof)
    total = stats.total_tt  # type: ignore[attr-defined]
    print(f"  profile of {starts} kernel starts (cumulative, {total / starts * 1e3:.2f} ms per start "
          "under the profiler):")
    wanted = {("task.py", "descend"), ("bfgs.py", "bfgs"), ("task.py", "fun_grad"), ("kernels.py", "fun_grad"),
              ("task.py", "gauss_newton_inverse"), ("report.py", "design_report"),
              ("report.py", "readable"), ("multistart.py", "start_design"),
              ("points.py", "global_nearest"), ("report.py", "nearest_record")}
    rows = []
    for (path, _, name), (_, _, _, ct, _) in stats.stats.items():  # type: ignore[attr-defined]
        if (Path(path).name, name) in wanted:
            rows.append((ct, f"{Path(path).name}:{name}"))
    for ct, label in sorted(rows, reverse=True):
        print(f"    {label:32s} {ct / starts * 1e3:7.3f} ms per start ({ct / total:5.1%})")


COMPILE_SCRIPT = """
import time
t0 = time.perf_counter()
from solver import warm_kernels
import solver.warmup
t1 = time.perf_counter()
print(f"import {t1 - t0:.2f} s, warm_kernels {warm_kernels():.2f} s")
"""


def compile_times() -> None:
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        for label in ("cold cache (compiles)", "warm cache (loads)"):
            out = subprocess.run([sys.executable, "-c", COMPILE_SCRIPT], env=env, cwd=ROOT,
                                 capture_output=True, text=True, check=True).stdout.strip()
            print(f"  {label:22s}: {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--starts", type=int, default=32)
    ap.add_argument("--profile", type=int, default=16)
    ap.add_argument("--closed-starts", type=int, default=6)
    args = ap.parse_args()
    if not jit.COMPILED:
        sys.exit("numba is missing or MOTIONSYNTH_NO_JIT is set: nothing compiled to bench")
    print(f"warm_kernels in this process: {warm_kernels():.2f} s")
    for name in ("planar_rr", "spherical_rr", "spatial_cc"):
        task = example_task(name, args.starts)
        print(f"{name} example, {len(task.q)} locations:")
        per_evaluation(task, args.designs, args.repeat)
        per_start(task, args.starts)
        if args.profile:
            profile(task, args.profile)
    for name in ("planar_4r", "spherical_4r", "spatial_4c"):
        if args.closed_starts:
            task = example_task(name, args.closed_starts)
            print(f"{name} example, {len(task.q)} locations:")
            per_start(task, args.closed_starts)
    print("compile time, fresh interpreters:")
    compile_times()


if __name__ == "__main__":
    main()
