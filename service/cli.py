"""The ``motionsynth`` command: solve, evaluate, serve and worker.

Bad input exits with status 2 and a message naming the field; there is no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Callable, NoReturn

from pydantic import ValidationError

EXIT_BAD_INPUT = 2


def _fail(message: str) -> NoReturn:
    print(f"motionsynth: error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def format_validation_error(exc: ValidationError) -> str:
    """One line per problem: ``field.path: message``."""
    from solver.schema import error_list

    lines = [f"{e['field']}: {e['message']}" for e in error_list(exc)]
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


def _progress_bar(done: int, total: int) -> None:
    width = 30
    filled = width * done // max(total, 1)
    end = "\n" if done >= total else ""
    print(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} starts", end=end,
          file=sys.stderr, flush=True)


def _emit(result: dict[str, Any]) -> None:
    json.dump(result, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def cmd_solve(args: argparse.Namespace) -> None:
    from solver.multistart import solve
    from solver.schema import parse_synthesis

    request = _parse(args.file, parse_synthesis)
    _emit(solve(request, progress=None if args.quiet else _progress_bar))


def cmd_evaluate(args: argparse.Namespace) -> None:
    from solver.errors import SolverError
    from solver.evaluate import evaluate
    from solver.schema import parse_evaluate

    request = _parse(args.file, parse_evaluate)
    try:
        result = evaluate(request)
    except SolverError as exc:
        _fail(str(exc))
    _emit(result)


def cmd_serve(args: argparse.Namespace) -> None:
    from service.embedded import serve_command

    serve_command(args)


def cmd_demo(args: argparse.Namespace) -> None:
    from service.demo import main as demo

    demo([args.file] + ([] if args.workers is None else ["--workers", str(args.workers)]))


def cmd_worker(args: argparse.Namespace) -> None:
    from worker.main import worker_command

    worker_command(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="motionsynth",
        description="Approximate motion synthesis of dyads and linkages (Larochelle, DETC2003).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="synthesise from a request file; result JSON on stdout")
    p.add_argument("file", help="request JSON file, or - for standard input")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("evaluate", help="distances of a given design: {chain, locations, design}")
    p.add_argument("file", help="request JSON file, or - for standard input")
    p.set_defaults(func=cmd_evaluate)
    p = sub.add_parser("serve", help="the HTTP API; without REDIS_URL also a store and workers")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=None,
                   help="embedded mode: worker processes (default: one per core)")
    p.set_defaults(func=cmd_serve)
    p = sub.add_parser("demo", help="run a request through the embedded service, print its result")
    p.add_argument("file", help="request JSON file, e.g. examples/planar_rr.json")
    p.add_argument("--workers", type=int, default=None, help="default: one per core")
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


if __name__ == "__main__":
    main()
