"""The ``motionsynth`` command: solve, evaluate, plot, demo, serve and worker.

Results go to stdout as JSON (or to ``-o FILE``), and everything meant for a person to
stderr: progress, then a short summary.  Bad input exits with status 2 and a message naming
the field; there is no traceback, not even when stdout closes early (``... | head``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections.abc import Callable
from typing import Any, NoReturn

from pydantic import ValidationError

EXIT_BAD_INPUT = 2


def _fail(message: str) -> NoReturn:
    print(f"motionsynth: error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def format_validation_error(exc: ValidationError) -> str:
    """One line per problem: ``field.path: message``."""
    from solver.synthesis.schema import error_list

    lines: list[str] = []
    merged: dict[str, int] = {}  # message -> its line, for locations that share one
    for e in error_list(exc):
        index = re.fullmatch(r"locations\.(\d+)", e["field"])
        if index and e["message"] in merged:
            k = merged[e["message"]]
            lines[k] = re.sub(r"^locations\.([\d, ]+)", rf"locations.\g<1>, {index[1]}", lines[k])
            continue
        if index:
            merged[e["message"]] = len(lines)
        lines.append(f"{e['field']}: {e['message']}")
    return "invalid request:\n  " + "\n  ".join(lines)


def _read_json(path: str) -> Any:
    try:
        text = sys.stdin.read() if path == "-" else open(path, encoding="utf-8").read()
    except OSError as exc:
        _fail(f"cannot read {path}: {exc.strerror}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        _fail(f"{path} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}")


def _parse(path: str, parser: Callable[[Any], Any]) -> Any:
    body = _read_json(path)
    try:
        return parser(body)
    except ValidationError as exc:
        _fail(format_validation_error(exc))


class ProgressBar:
    """Starts done, the best objective so far and an estimate of the time left, on stderr."""

    WIDTH = 30

    def __init__(self) -> None:
        # The rate is measured from the first update on, so that whatever came before it
        # (a kernel compile, a service starting) does not inflate the time left.
        self.first: tuple[float, int] | None = None
        self.best: float | None = None

    def __call__(self, done: int, total: int, best: float | None = None) -> None:
        if best is not None and (self.best is None or best < self.best):
            self.best = best
        filled = self.WIDTH * done // max(total, 1)
        shown = "-" if self.best is None else f"{self.best:.4e}"
        now = time.perf_counter()
        if self.first is None:
            self.first = (now, done)
        t0, done0 = self.first
        left = ""
        if done0 < done < total:
            left = f"~{(now - t0) / (done - done0) * (total - done):.0f} s left"
        end = "\n" if done >= total else ""
        print(f"\r[{'#' * filled}{'.' * (self.WIDTH - filled)}] {done}/{total} starts  "
              f"best {shown}  {left:<14}", end=end, file=sys.stderr, flush=True)


def _emit(result: dict[str, Any], output: str | None = None) -> None:
    """The JSON on stdout, or into ``output``."""
    if output is None:
        json.dump(result, sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
        sys.stdout.flush()
        return
    try:
        with open(output, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2, allow_nan=False)
            f.write("\n")
    except OSError as exc:
        _fail(f"cannot write {output}: {exc.strerror}")


def _write_picture(path: str, make: Callable[[str], bytes]) -> None:
    from solver.plot import format_of

    try:
        fmt = format_of(path)
    except ValueError as exc:
        _fail(str(exc))
    _write_file(path, make(fmt))


def _write_file(path: str, data: bytes) -> None:
    try:
        with open(path, "wb") as f:
            f.write(data)
    except OSError as exc:
        _fail(f"cannot write {path}: {exc.strerror}")


def _check_picture_name(path: str | None) -> None:
    # Before a long run, not after it.
    if path is not None and not path.lower().endswith((".svg", ".png")):
        _fail(f"{path}: the picture's name must end in .svg or .png")


def _finish(result: dict[str, Any], request: Any, args: argparse.Namespace) -> None:
    """The picture if asked, the JSON (traces only with ``--traces``), then the summary on
    stderr."""
    from service.summary import summary

    result = dict(result)
    # The locations make the result file drawable on its own (motionsynth plot RESULT).
    result["locations"] = [loc.model_dump(mode="json", exclude_none=True) for loc in request.locations]
    if not args.traces:
        result.pop("traces", None)
    if args.plot and result.get("best"):
        from solver.plot import design_picture
        from solver.synthesis.motion import solution_request
        from solver.synthesis.schema import parse_evaluate

        body = parse_evaluate(solution_request(result, result["locations"], 1))
        _write_picture(args.plot, lambda fmt: design_picture(body, fmt))
    _emit(result, args.output)
    if not args.quiet:
        # After the JSON, so that in a terminal the run ends with what a person reads.
        print(summary(result), file=sys.stderr)
        if args.output:
            print(f"result JSON written to {args.output}", file=sys.stderr)


def is_result(body: Any) -> bool:
    """Whether a JSON body is a synthesis result (it carries its ``request``)."""
    return isinstance(body, dict) and {"chain", "solutions", "request"} <= set(body)


def task_of(body: Any) -> Any:
    """The request of a body that is a request or a result holding one (``result.request``):
    a downloaded result can be solved again."""
    return body["request"] if is_result(body) else body


def cmd_solve(args: argparse.Namespace) -> None:
    from solver.synthesis.multistart import prepare, run_start, summarize
    from solver.synthesis.schema import parse_synthesis

    _check_picture_name(args.plot)
    request = _parse(args.file, lambda body: parse_synthesis(task_of(body)))
    bar = None if args.quiet else ProgressBar()
    # multistart.solve's loop, with each start's objective for the progress bar.
    t0 = time.perf_counter()
    from worker.warmup import warm_solver

    warm_solver(quiet=args.quiet)
    task = prepare(request)
    results = []
    for i in range(task.total_starts):
        results.append(run_start(task, i))
        if bar is not None:
            bar(i + 1, task.total_starts, results[-1]["objective"])
    _finish(summarize(task, results, time.perf_counter() - t0), request, args)


def cmd_evaluate(args: argparse.Namespace) -> None:
    from solver.errors import SolverError
    from solver.synthesis.evaluate import evaluate
    from solver.synthesis.schema import parse_evaluate

    request = _parse(args.file, parse_evaluate)
    try:
        result = evaluate(request)
    except SolverError as exc:
        _fail(str(exc))
    _emit(result, args.output)


def cmd_plot(args: argparse.Namespace) -> None:
    from solver.errors import SolverError
    from solver.plot import design_picture, trace_picture
    from solver.synthesis.motion import solution_request
    from solver.synthesis.schema import parse_evaluate, parse_synthesis

    result = _read_json(args.file)
    if not isinstance(result, dict) or not {"chain", "solutions", "options"} <= set(result):
        _fail(f"{args.file} is not a motionsynth result (it needs chain, solutions and options)")
    dxf = args.output.lower().endswith(".dxf")
    if dxf and args.trace:
        _fail(f"{args.output}: the convergence is drawn to .svg or .png, not .dxf")
    if args.trace:
        if not result.get("traces"):
            _fail(f"{args.file} has no traces: solve with --traces")
        _write_picture(args.output, lambda fmt: trace_picture(result["traces"], result["solutions"], fmt))
        return
    locations = result.get("locations") or (result.get("request") or {}).get("locations")
    if args.request is not None:
        locations = _parse(args.request, parse_synthesis).model_dump(mode="json")["locations"]
    if not locations:
        _fail(f"{args.file} holds no locations: pass the request with --request FILE")
    try:
        body = solution_request(result, locations, args.solution)
    except ValueError as exc:
        _fail(f"--solution: {exc}")
    try:
        request = parse_evaluate(body)
    except ValidationError as exc:
        _fail(format_validation_error(exc))
    try:
        if dxf:
            from solver.dxf import design_dxf

            _write_file(args.output, design_dxf(request))
        else:
            _write_picture(args.output, lambda fmt: design_picture(request, fmt))
    except SolverError as exc:
        _fail(str(exc))


def cmd_demo(args: argparse.Namespace) -> None:
    from service.demo_client import run
    from solver.synthesis.schema import parse_synthesis

    _check_picture_name(args.plot)
    # The file is checked before any service starts.
    request = _parse(args.file, parse_synthesis)
    bar = None if args.quiet else ProgressBar()
    view = run(request.model_dump(mode="json"), args.workers,
               bar or (lambda done, total, best: None))
    if view["status"] != "finished":
        print(f"motionsynth: synthesis {view['status']}: {view.get('error')}", file=sys.stderr)
        raise SystemExit(1)
    if not args.quiet:
        print(f"finished {view['id']}", file=sys.stderr)
    _finish(view["result"], request, args)


def cmd_serve(args: argparse.Namespace) -> None:
    from service.embedded import serve_command

    serve_command(args)


def cmd_worker(args: argparse.Namespace) -> None:
    from worker.main import worker_command

    worker_command(args)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("motionsynth")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def _result_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", metavar="FILE", help="write the result JSON here, not to stdout")
    p.add_argument("--traces", action="store_true",
                   help="keep every start's convergence trace in the JSON (left out by default)")
    p.add_argument("--plot", metavar="FILE.svg|.png", help="also draw the best design to this file")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress and no summary on stderr")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="motionsynth",
        description="Approximate motion synthesis of dyads and linkages (Larochelle, DETC2003).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="synthesise from a request file; result JSON on stdout")
    p.add_argument("file", help="request JSON file (or a result: its request is solved again), "
                   "or - for standard input")
    _result_options(p)
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("evaluate", help="distances of a given design: {chain, locations, design}")
    p.add_argument("file", help="request JSON file, or - for standard input")
    p.add_argument("-o", "--output", metavar="FILE", help="write the JSON here, not to stdout")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("plot", help="draw a result's design (or its convergence) to SVG or PNG, "
                       "or a planar design to DXF for CAD")
    p.add_argument("file", help="result JSON of solve or demo, or - for standard input")
    p.add_argument("-o", "--output", required=True, metavar="FILE.svg|.png|.dxf",
                   help=".dxf: the planar mechanism at location 1, true scale, on named layers")
    p.add_argument("--solution", type=int, default=1, metavar="K",
                   help="draw the K-th distinct solution (default 1: the best)")
    p.add_argument("--trace", action="store_true",
                   help="draw the convergence of every start instead (needs solve --traces)")
    p.add_argument("--request", metavar="FILE",
                   help="the request, for a result that holds neither its request nor its locations (an old one)")
    p.set_defaults(func=cmd_plot)
    p = sub.add_parser("serve", help="the HTTP API; without REDIS_URL also a store and workers")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=None,
                   help="embedded mode: worker processes (default: one per core)")
    p.set_defaults(func=cmd_serve)
    p = sub.add_parser("demo", help="run a request through the embedded service, print its result")
    p.add_argument("file", help="request JSON file, e.g. examples/planar_rr.json")
    p.add_argument("--workers", type=int, default=None, help="default: one per core")
    _result_options(p)
    p.set_defaults(func=cmd_demo)
    p = sub.add_parser("worker", help="an rq worker against REDIS_URL")
    p.add_argument("--burst", action="store_true", help="exit when the queue is empty")
    p.add_argument("--name", default=None, help="worker name (default: rq's)")
    p.set_defaults(func=cmd_worker)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except KeyboardInterrupt:
        raise SystemExit(130) from None
    except BrokenPipeError:
        # The reader of stdout went away (``| head``): say nothing more, and keep Python
        # from failing again when it flushes stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
