"""The convergence picture's labels of the optima (solver.plot.trace_figure, pure)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Annotation, Text

from solver import plot


def _run(objectives: list[float]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """One start per optimum, descending from 1e2 to it in 20 iterations."""
    starts = [{"index": i, "trace": list(np.geomspace(1e2, f, 20))} for i, f in enumerate(objectives)]
    solutions = [{"rank": i + 1, "objective": f, "starts": [i]} for i, f in enumerate(objectives)]
    return starts, solutions


def _labels(objectives: list[float]) -> dict[int, Any]:
    """Each optimum's label by rank, as drawn: its box in pixels and where its leader points."""
    fig = plot.trace_figure(*_run(objectives))
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    ax = fig.axes[0]
    out = {}
    for a in ax.texts:
        assert isinstance(a, Annotation)
        gid = a.get_gid() or ""
        if gid.startswith("optimum_label-"):
            level = ax.transData.transform((0.0, a.xy[1]))[1]
            # Text's extent, the words alone (an Annotation's own adds its leader).
            out[int(gid.split("-")[1])] = (Text.get_window_extent(a, renderer), level, a.get_text())
    return out


# The paper's planar 4R kind of run: exact-fit optima near 1e-30 beside approximate ones near
# 1e-3, so that on a log axis of some 30 decades each cluster is a point or two high.
CLUSTERED = [1.0e-30, 2.0e-30, 4.0e-30, 1.00e-3, 1.05e-3, 1.10e-3]


def test_every_marked_optimum_is_labelled_and_no_two_labels_overlap() -> None:
    labels = _labels(CLUSTERED)
    assert sorted(labels) == list(range(1, plot.MARKED_OPTIMA + 1))
    boxes = [box for box, _, _ in labels.values()]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert a.y1 <= b.y0 or b.y1 <= a.y0, (a, b)
    for rank, (_, _, text) in labels.items():
        assert text.startswith(f"#{rank} {CLUSTERED[rank - 1]:.3e} (1)")
    # Each cluster keeps its order: a lower objective, a lower label.
    middles = [(labels[r][0].y0 + labels[r][0].y1) / 2 for r in sorted(labels)]
    assert middles[:3] == sorted(middles[:3]) and middles[3:] == sorted(middles[3:])


def test_a_label_with_room_sits_at_its_level() -> None:
    labels = _labels([1e-12, 1e-3])  # nine decades apart: no need to move either
    for box, level, _ in labels.values():
        assert (box.y0 + box.y1) / 2 == pytest.approx(level, abs=1.0)


def test_the_picture_renders_with_its_labels() -> None:
    svg = plot.trace_picture(*_run(CLUSTERED), "svg")
    assert all(f'id="optimum_label-{r}"'.encode() in svg for r in range(1, 7))
