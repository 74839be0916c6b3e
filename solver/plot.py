"""Pictures of a mechanism and of a run's convergence, drawn with matplotlib (Agg, no pyplot).

Pure: a design on a task (or a run's result) in, SVG or PNG bytes out.  Every desired
location, achieved location and pivot (axis, line) is one SVG group with an id, so that tests
and front ends that restyle the picture can find them:

- ``desired-<i>``, ``achieved-<i>`` and ``error-<i>`` for location ``i`` (0-based);
- ``pivot-<name>`` for each joint, named as in the motion (``fixed_pivot``, ``O``,
  ``fixed_axis_1``, ``moving_line``, ...), and ``link-<a>-<b>`` for each link;
- ``coupler-curve`` (planar 4R: the moving frame's origin over the fitted circuit);
- in the convergence picture ``trace-<start>`` per start, ``optimum-<rank>`` per distinct
  solution and ``optimum_label-<rank>`` for its label.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from solver.shared import Array
from solver.synthesis import motion as mo

FORMATS = {"svg": "image/svg+xml", "png": "image/png"}
"""Picture formats and their media types."""

DESIRED, ACHIEVED, LINK, GROUND, ERROR = "#1f5fbf", "#d9480f", "#333333", "#2b8a3e", "#c92a2a"

PNG_DPI = 110

MARKED_OPTIMA = 6
"""Distinct optima marked in the convergence picture, best first."""

LABEL_POINTS = 7
"""Font size of the optima's labels in the convergence picture."""

LABEL_SPACING = 1.3
"""Least distance between two optima's labels, in lines of their font."""


def render(fig: Figure, fmt: str) -> bytes:
    """The figure as ``"svg"`` or ``"png"`` bytes (no timestamp in the SVG: stable output)."""
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {sorted(FORMATS)}, not {fmt!r}")
    buf = io.BytesIO()
    metadata = {"Date": None} if fmt == "svg" else None
    fig.savefig(buf, format=fmt, dpi=PNG_DPI, bbox_inches="tight", metadata=metadata)
    return buf.getvalue()


def format_of(path: str) -> str:
    """``"svg"`` or ``"png"`` from a file name; ValueError for any other suffix."""
    suffix = path.rsplit(".", 1)[-1].lower() if "." in path else ""
    if suffix not in FORMATS:
        raise ValueError(f"{path}: the picture's name must end in .svg or .png")
    return suffix


# -- the mechanism --------------------------------------------------------------------------------
def design_picture(request: Any, fmt: str = "svg", title: str | None = None) -> bytes:
    """Picture of a validated evaluate request's design on its locations."""
    return render(mechanism_figure(request, title), fmt)


def mechanism_figure(request: Any, title: str | None = None) -> Figure:
    """The figure of :func:`design_picture`; raises ``InfeasibleDesign`` like ``evaluate``."""
    fitted = mo.fit(request)
    path = mo.circuit(fitted)
    D, valid = fitted.manifold.evaluate(path.joints, 0, path.branch)
    D_path = D[valid]
    f = sum(r["squared_distance"] for r in fitted.rows)
    label = title or f"{fitted.chain.name}: f = {f:.4e}"
    drawing = fitted.chain.family.drawing
    fig = Figure(figsize=(7.0, 6.0))
    if drawing == "plane":
        ax = fig.add_subplot()
        _planar(ax, fitted, D_path)
    else:
        ax = fig.add_subplot(projection="3d", proj_type="ortho")
        _spatial(ax, fitted, D_path, sphere=drawing == "sphere")
    ax.set_title(label, fontsize=11)
    return fig


def _desired_frames(fitted: mo.Fitted) -> tuple[Array, Array]:
    q = fitted.q * fitted.near.sign[:, None]
    return mo.frames(fitted.chain, q, fitted.length)


def _planar(ax: Axes, fitted: mo.Fitted, D_path: Array) -> None:
    Rd, td = _desired_frames(fitted)
    Ra, ta = mo.frames(fitted.chain, fitted.near.D, fitted.length)
    spread = max(float(np.sqrt(((td - td.mean(0)) ** 2).sum(1).mean())), 1e-9)
    size = 0.12 * spread
    for i in range(len(td)):
        _frame(ax, td[i], Rd[i], size, DESIRED, "-", f"desired-{i}")
        _frame(ax, ta[i], Ra[i], size, ACHIEVED, "--", f"achieved-{i}")
        (err,) = ax.plot(*np.stack([td[i], ta[i]]).T, color=ERROR, lw=1.5)
        err.set_gid(f"error-{i}")
        ax.annotate(str(i + 1), td[i], xytext=(-9, 4), textcoords="offset points",
                    color=DESIRED, fontsize=8)
    if fitted.chain.closed:
        _, t_path = mo.frames(fitted.chain, D_path, fitted.length)
        (curve,) = ax.plot(*t_path.T, color=ACHIEVED, lw=0.8, alpha=0.6)
        curve.set_gid("coupler-curve")
    pts, _ = mo.joint_points(fitted, fitted.near.D[:1])
    names, links = mo.joint_names(fitted)
    _moving_paths(ax, fitted, D_path, names)
    fixed_joints = ("O", "C", "fixed_pivot")
    for a, b in links:
        on_line = a if _line_point(a) else b if _line_point(b) else None
        block = b if on_line == a else a
        if on_line is not None and block in ("slider", "B", "fixed_pivot", "C", "B1", "B2"):
            # a slider's line, through its block
            _slide(ax, pts[on_line][0], pts[block][0], world=block not in fixed_joints)
            continue
        ground = a in ("O", "C") and b in ("O", "C")
        (line,) = ax.plot(*np.stack([pts[a][0], pts[b][0]]).T, color=GROUND if ground else LINK,
                          lw=1.0 if ground else 2.5, ls=":" if ground else "-")
        line.set_gid(f"link-{a}-{b}")
    body = [pts[n][0] for n in names if n in ("A", "B", "moving_pivot", "slider", "B1", "B2")] + [ta[0]]
    ax.fill(*np.array(body).T, color=LINK, alpha=0.12)
    for n in names:
        if _line_point(n):
            continue
        fixed = n in fixed_joints
        (marker,) = ax.plot(*pts[n][0], marker="^" if fixed else "o", ms=10 if fixed else 7,
                            color=GROUND if fixed else LINK, mfc="white" if not fixed else GROUND)
        marker.set_gid(f"pivot-{n}")
        ax.annotate(n.replace("_", " "), pts[n][0], xytext=(6, -10), textcoords="offset points",
                    fontsize=8, color=GROUND if fixed else LINK)
    lo, hi = _view(np.concatenate([td, ta]), np.array([p[0] for p in pts.values()]))
    # Widen the narrower side to the axes' own shape, so that the picture fills them.
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    half = np.maximum(half, half[::-1] * np.array([PLANAR_ASPECT, 1 / PLANAR_ASPECT]))
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.plot([], [], color=DESIRED, label="desired location")
    ax.plot([], [], color=ACHIEVED, ls="--", label="achieved (nearest) location")
    ax.plot([], [], color=ERROR, label="error")
    ax.legend(loc="best", fontsize=8)


def _line_point(name: str) -> bool:
    """Whether a joint name is a slider line's point (``line_point``; a PRRP's
    ``line1_point``, ``line2_point``), drawn as its line rather than as a pivot."""
    return name.startswith("line") and name.endswith("_point")


def _slide(ax: Axes, point: Array, block: Array, world: bool) -> None:
    """A slider's line through ``point`` and its block at ``block`` (2,): a world line (PR,
    RRRP) drawn as ground, a moving one (RP, RRPR) as a link, reaching past both; the block
    a square on the line, turned with it."""
    d = block - point
    size = float(np.linalg.norm(d))
    if size <= 1e-12:
        return
    ends = np.stack([point - 0.6 * d, block + 0.6 * d])
    (line,) = ax.plot(*ends.T, color=GROUND if world else LINK, lw=1.5 if world else 2.5, ls="-.")
    line.set_gid("slide-line")
    u, n = d / size, np.array([-d[1], d[0]]) / size
    h = 0.06 * size
    corners = block + h * np.array([u + n, -u + n, -u - n, u - n, u + n])
    (box,) = ax.plot(*corners.T, color=LINK, lw=1.5)
    box.set_gid("slide-block")
    mid = (point + block) / 2
    ax.annotate("slide", (float(mid[0]), float(mid[1])), xytext=(4, 4), textcoords="offset points", fontsize=8,
                color=GROUND if world else LINK)


def _frame(ax: Any, origin: Array, R: Array, size: float, color: str, ls: str, gid: str) -> None:
    """One location as a single polyline: x axis, back to the origin, y axis (and z axis)."""
    ends = origin + size * R.T  # rows: the frame's axes in the world
    path = [ends[0], origin, ends[1]] + ([origin, ends[2]] if len(origin) == 3 else [])
    (line,) = ax.plot(*np.array(path).T, color=color, ls=ls, lw=1.6)
    line.set_gid(gid)


def _spatial(ax: Any, fitted: mo.Fitted, D_path: Array, sphere: bool) -> None:
    Rd, td = _desired_frames(fitted)
    Ra, ta = mo.frames(fitted.chain, fitted.near.D, fitted.length)
    if sphere:
        # A rotation is drawn as a small frame at the image of the body's z axis on the sphere.
        td = Rd[:, :, 2]
        ta = Ra[:, :, 2]
        size, reach = 0.18, 1.0
        u, v = np.mgrid[0 : 2 * np.pi : 25j, 0 : np.pi : 13j]
        ax.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v),
                          color="#bbbbbb", lw=0.3)
    pts, dirs = mo.joint_points(fitted, fitted.near.D[:1])
    if sphere:
        lo, hi = -np.ones(3), np.ones(3)
    else:
        lo, hi = _view(np.concatenate([td, ta]), np.array([p[0] for p in pts.values()]))
        size = 0.05 * float((hi - lo).max())  # frames visible in the view, whatever its scale
        reach = float((hi - lo).max())
    for i in range(len(td)):
        _frame(ax, td[i], Rd[i], size, DESIRED, "-", f"desired-{i}")
        _frame(ax, ta[i], Ra[i], size, ACHIEVED, "--", f"achieved-{i}")
        (err,) = ax.plot(*np.stack([td[i], ta[i]]).T, color=ERROR, lw=1.5)
        err.set_gid(f"error-{i}")
        ax.text(*td[i], f" {i + 1}", color=DESIRED, fontsize=8)
    names, links = mo.joint_names(fitted)
    _moving_paths(ax, fitted, D_path, names)
    for a, b in links:
        if sphere:
            arc = _great_circle(pts[a][0], pts[b][0])
        else:
            arc = np.stack([pts[a][0], pts[b][0]])
        (line,) = ax.plot(*arc.T, color=LINK, lw=2.5)
        line.set_gid(f"link-{a}-{b}")
    for n in names:
        fixed = n.startswith("fixed")
        color = GROUND if fixed else LINK
        p = pts[n][0]
        if sphere:
            axis = np.stack([np.zeros(3), 1.25 * p])  # the joint axis through the centre
        else:
            axis = np.stack([p - reach * dirs[n][0], p + reach * dirs[n][0]])  # the joint line
        ax.plot(*axis.T, color=color, lw=1.0, ls="-." if fixed else "-")
        (marker,) = ax.plot(*p, marker="^" if fixed else "o", ms=8, color=color)
        marker.set_gid(f"pivot-{n}")
        ax.text(*p, " " + n.replace("_", " "), fontsize=7, color=color)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-9) * 1.1
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    # The isometric view: the world's three axes equally foreshortened.
    ax.view_init(elev=35.264, azim=-45)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.plot([], [], color=DESIRED, label="desired")
    ax.plot([], [], color=ACHIEVED, ls="--", label="achieved (nearest)")
    ax.legend(loc="upper left", fontsize=8)


PLANAR_ASPECT = 1.25
"""Width over height of a planar picture's axes."""

VIEW_REACH = 10.0
"""Joints farther than this many task sizes from the task stay out of view (degenerate
designs put pivots near infinity, and the task would shrink to a dot)."""


def _view(task: Array, joints: Array) -> tuple[Array, Array]:
    """Corners of the view: the task's locations and the joints near enough to them."""
    centre = task.mean(0)
    size = max(float(np.abs(task - centre).max()), 1e-9)
    near = joints[np.abs(joints - centre).max(1) <= VIEW_REACH * size]
    shown = np.concatenate([task, near])
    margin = 0.08 * max(float((shown.max(0) - shown.min(0)).max()), size)
    return shown.min(0) - margin, shown.max(0) + margin


def _moving_paths(ax: Any, fitted: mo.Fitted, D_path: Array, names: list[str]) -> None:
    """The paths of the moving joints over the circuit, faintly (``path-<name>``)."""
    along, _ = mo.joint_points(fitted, D_path)
    for n in names:
        if n.startswith("moving") or n in ("A", "B"):
            (line,) = ax.plot(*along[n].T, color=LINK, lw=0.6, ls=":", alpha=0.6)
            line.set_gid(f"path-{n}")


def _great_circle(a: Array, b: Array, n: int = 40) -> Array:
    """Points (n, 3) of the shorter great-circle arc between unit vectors ``a`` and ``b``."""
    omega = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
    if omega < 1e-9:
        return np.stack([a, b])
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (np.sin((1 - t) * omega) * a + np.sin(t * omega) * b) / np.sin(omega)


# -- a run's result -------------------------------------------------------------------------------
def trace_picture(starts: list[dict[str, Any]], solutions: list[dict[str, Any]], fmt: str = "svg") -> bytes:
    """Objective against iteration for every start (log scale).

    Parameters
    ----------
    starts : list of dict
        Per start ``index`` and ``trace`` (objective per iteration; None where not finite).
    solutions : list of dict
        The distinct solutions, ranked (``objective``, ``starts``); may be empty while a run
        goes on.  The best start is highlighted and each optimum marked.
    """
    return render(trace_figure(starts, solutions), fmt)


def trace_figure(starts: list[dict[str, Any]], solutions: list[dict[str, Any]]) -> Figure:
    """The figure of :func:`trace_picture`."""
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.add_subplot()
    finals = {s["index"]: _last_positive(s["trace"]) for s in starts}
    ranked = [i for i, v in sorted(finals.items(), key=lambda kv: (np.inf if kv[1] is None else kv[1]))]
    best = solutions[0]["starts"][0] if solutions else (ranked[0] if ranked else None)
    for s in starts:
        y = np.array([np.nan if v is None or v <= 0 else v for v in s["trace"]], dtype=float)
        if not np.isfinite(y).any():
            continue
        is_best = s["index"] == best
        (line,) = ax.plot(np.arange(len(y)), y, color=ACHIEVED if is_best else DESIRED,
                          lw=2.2 if is_best else 0.8, alpha=1.0 if is_best else 0.35,
                          zorder=3 if is_best else 2,
                          label=f"best start ({s['index']})" if is_best else None)
        line.set_gid(f"trace-{s['index']}")
    marked = solutions[:MARKED_OPTIMA]
    for rank, sol in enumerate(marked, 1):
        ends = [(len(s["trace"]) - 1, finals[s["index"]]) for s in starts
                if s["index"] in sol["starts"] and finals.get(s["index"])]
        ax.axhline(sol["objective"], color=LINK, lw=0.4, ls=":", zorder=1)
        if ends:
            x, y = np.array(ends, dtype=float).T
            (mark,) = ax.plot(x, y, ls="none", marker="o", ms=5, mfc="none", color=LINK, zorder=4)
            mark.set_gid(f"optimum-{rank}")
    if any(finals.values()):
        ax.set_yscale("log")
    _label_optima(ax, [sol["objective"] for sol in marked], [len(sol["starts"]) for sol in marked])
    ax.set_xlabel("outer iteration")
    ax.set_ylabel("objective f (sum of squared distances)")
    ax.set_title(f"{len(starts)} starts, {len(solutions)} distinct optima", fontsize=10)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    if best is not None:
        ax.legend(loc="upper right", fontsize=8)
    return fig


def _label_optima(ax: Axes, objectives: list[float], counts: list[int]) -> None:
    """Label each optimum to the right of the axes, at its level where there is room.

    Optima a few orders of magnitude apart on a log axis spanning tens of them sit a fraction
    of a point apart, so each label is moved off its level (joined back to it by a leader)
    until it is ``LABEL_SPACING`` lines from the next: a sweep upwards from the lowest, then
    one downwards from the axes' top for any pushed above it.
    """
    if not objectives:
        return
    fig = ax.get_figure()
    assert fig is not None
    ax.autoscale_view()  # the limits the picture is drawn with, so that levels map to points
    to_points = 72.0 / fig.dpi
    at = [float(ax.transData.transform((0.0, max(f, 1e-300)))[1]) * to_points for f in objectives]
    top = float(ax.transAxes.transform((0.0, 1.0))[1]) * to_points
    gap = LABEL_SPACING * LABEL_POINTS
    order = sorted(range(len(at)), key=lambda i: at[i])
    place = [at[i] for i in order]
    for k in range(1, len(place)):
        place[k] = max(place[k], place[k - 1] + gap)
    place[-1] = min(place[-1], max(top, at[order[-1]]))
    for k in range(len(place) - 2, -1, -1):
        place[k] = min(place[k], place[k + 1] - gap)
    for k, i in enumerate(order):
        label = ax.annotate(f"#{i + 1} {objectives[i]:.3e} ({counts[i]})",
                            (1.0, max(objectives[i], 1e-300)), xycoords=("axes fraction", "data"),
                            xytext=(10, place[k] - at[i]), textcoords="offset points",
                            fontsize=LABEL_POINTS, va="center", annotation_clip=False,
                            arrowprops={"arrowstyle": "-", "lw": 0.4, "color": LINK, "shrinkA": 0, "shrinkB": 1})
        label.set_gid(f"optimum_label-{i + 1}")


def _last_positive(trace: list[float | None]) -> float | None:
    for v in reversed(trace):
        if v is not None and v > 0:
            return float(v)
    return None
