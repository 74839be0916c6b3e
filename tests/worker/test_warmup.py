"""The one warm-up every program runs: its message before a compile, and ``quiet``."""

from __future__ import annotations

import logging
from collections.abc import Callable

import pytest

from solver.warmup import COMPILING
from worker import warmup


def _compiling_cache(on_compile: Callable[[str], None] | None = None) -> float:
    # What the solver's warm_kernels does with an empty numba cache, without the minutes.
    if on_compile is not None:
        on_compile(COMPILING)
    return 2.5


def test_a_compile_is_announced_on_stderr_and_its_time_logged(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(warmup, "warm_kernels", _compiling_cache)
    with caplog.at_level(logging.INFO, logger=warmup.__name__):
        assert warmup.warm_solver() == 2.5
    assert capsys.readouterr().err == f"motionsynth: {COMPILING}\n"
    assert "solver kernels ready in 2.5 s" in caplog.messages


def test_quiet_prints_nothing(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(warmup, "warm_kernels", _compiling_cache)
    assert warmup.warm_solver(quiet=True) == 2.5
    assert capsys.readouterr() == ("", "")


def test_a_warm_process_returns_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    # The suite's conftest has warmed the real kernels: nothing to compile, nothing to say.
    assert warmup.warm_solver() == 0.0
    assert capsys.readouterr().err == ""
