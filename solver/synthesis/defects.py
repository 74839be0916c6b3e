"""Defects of a fitted design: can it be built, and driven through its locations?

A fit only measures distances; a designer also needs the mechanism to reach its locations in
one motion.  Every solution's report is computed by simulating the design along its
assembly circuits (:meth:`solver.chains.protocol.ClosedChain.loops`), not read off the fit:

- ``circuit``: every location's nearest point lies on one circuit, and the simulation finds
  no location nearer to another circuit (the fit searches one circuit by construction, so a
  design that needs two circuits shows only here);
- ``branch``: no dead point of the input (a singular position, where the loop closure's
  Jacobian in the passive joints vanishes: coupler and follower in line) lies between the
  first and the last location along the motion that visits them;
- ``order``: moving from the first location in one direction along the circuit reaches
  the others in the order given (otherwise ``order_reached`` says in which order, locations
  numbered from 1);
  ``direction`` is +1 where the input angle rises as the motion leaves the first location.
  A rocker's circuit turns the input back at its dead points: ``order`` follows the
  circuit, and ``branch`` says whether the motion passes a dead point on the way;
- ``mobility``: whether the input turns fully (``crank``) or rocks, its range, and the
  Grashof class (spatial 4C: of its spherical indicatrix);
- ``transmission_angle_deg``: the least and greatest angle between coupler and follower at
  the follower's moving joint, over the part of the motion used (planar and spherical);
- ``input_travel_deg``: the input's turn from each location to the next, in the reported
  direction; ``buildable``: circuit, branch and order all hold.

Open dyads have no circuit to leave: they report ``order``, ``order_reached``,
``direction`` and ``input_travel_deg`` of their crank angle, and ``buildable`` is ``order``.

"The part of the motion used" is the stretch from the first location to the last in the
ordered direction; where no direction orders the locations, the shortest stretch of the
circuit that holds them all.  Its length is the solution's input travel over the task,
which :func:`degeneracy` compares with :data:`MIN_TRAVEL_DEG`.
"""

from __future__ import annotations

from typing import Any, Literal, TypeAlias, get_args

import numpy as np
from numpy.typing import NDArray

from solver.chains.protocol import Chain, ClosedChain, Loop, Manifold
from solver.nearest import Nearest, design_size, grid_distances, refine
from solver.shared import Array

MIN_TRAVEL_DEG = 5.0
"""A solution whose input turns through less than this over the whole task is degenerate:
all its locations sit within a few degrees of input, a slider or a locked joint in disguise."""

MIN_TRAVEL_SPREAD = 0.05
"""A solution whose input slides less than this many task spreads over the whole task is
degenerate, as :data:`MIN_TRAVEL_DEG` says for a turn (5 degrees of a crank of the task's
size move its pin about 0.09 spreads)."""

MAX_LINK_RATIO = 20.0
"""A closed chain whose longest link is more than this many times its shortest is degenerate
(planar lengths; spherical link angles folded into [0, 90] degrees)."""

MAX_SIZE = 20.0
"""A design reaching farther than this many task spreads from the locations' centroid (its
largest pivot distance or link length) is degenerate: far too large for its task."""

Requirement: TypeAlias = Literal["circuit", "branch", "order", "crank", "grashof", "not_degenerate"]
"""What ``options.require`` may ask of every returned solution."""

OpenRequirement: TypeAlias = Literal["order", "not_degenerate"]
"""The requirements a dyad has (no circuit, branch, crank rotation or Grashof class)."""

REQUIREMENTS: tuple[str, ...] = get_args(Requirement)
"""What ``options.require`` may ask of every returned solution (:data:`Requirement`)."""

CLOSED_ONLY: tuple[str, ...] = tuple(r for r in REQUIREMENTS if r not in get_args(OpenRequirement))
"""Requirements that only a closed chain (4R, 4C) has: ``circuit``, ``branch``, ``crank``, ``grashof``."""

GRASHOF_CLASSES = ("crank-rocker", "rocker-crank", "double-crank", "double-rocker")
"""Classes with ``s + l < p + q`` strictly (a change point is not Grashof)."""

SIMULATION_STEP_DEG = 0.5
"""Loop coordinate step of the simulation at a design of the task's size; a larger design
has narrower distance basins (:func:`solver.nearest.design_size`) and is stepped finer."""

MAX_SIMULATION_SAMPLES = 20_000
"""Most samples of one circuit in the simulation."""

CLOSURE_SLACK = 1e-12
"""How far past +-1 the cosine of a transmission angle may round where the loop just closes
(at a dead point, the triangle of coupler, follower and diagonal is flat)."""

NEARER_TOLERANCE = 1e-6
"""Another circuit is nearer to a location when it lowers the squared distance by more than
this fraction of it (and by more than :data:`NEARER_FLOOR`): ties are not a defect."""

NEARER_FLOOR = 1e-14

POSITION_TOLERANCE = 1e-9
"""Loop coordinates (radians) closer than this are one place."""


# -- order along a loop ---------------------------------------------------------------------
def _backward_steps(rel: Array) -> int:
    """How often a motion meets location ``i + 1`` before location ``i``."""
    return int(np.sum(np.diff(rel) < -POSITION_TOLERANCE))


def _wrap(x: Array, period: float) -> Array:
    """``x`` modulo a loop's ``period``; unchanged on a line (``period`` inf: an unbounded
    slide, which does not come round)."""
    return x % period if np.isfinite(period) else x


def order_along(s: Array, period: float) -> dict[str, Any]:
    """The order in which a motion along a loop reaches places ``s`` (N,) from ``s[0]``;
    ``period`` inf: along a line, which a motion only runs one way along.

    Returns
    -------
    dict
        ``holds`` (bool), ``direction`` (+1 or -1 along ``s``: the ordered one, else the one
        that meets fewer locations before their predecessors), ``reached`` (location indices
        in the order met), ``steps`` (N - 1,) the travel from each location to the next in
        that direction (where the order does not hold, the shorter way, negative against
        it) and
        ``used`` ``(start, direction, length)`` the stretch of the loop used.
    """
    tol = POSITION_TOLERANCE
    best: tuple[tuple[bool, int, bool], dict[str, Any]] | None = None
    for d in (1, -1):
        rel = _wrap(d * (s - s[0]), period)
        rel = np.where(rel > period - tol, 0.0, rel)
        holds = bool(np.all(np.diff(rel) >= -tol))
        reached = np.argsort(rel, kind="stable")
        key = (not holds, _backward_steps(rel), d < 0)
        if best is None or key < best[0]:
            steps = _wrap(d * np.diff(s), period)
            if holds:
                steps = np.where(steps > period - tol, 0.0, steps)
            else:  # the motion turns back: each step the shorter way, signed
                steps = np.where(steps > period / 2, steps - period, steps)
            best = (key, {"holds": holds, "direction": d, "reached": reached, "steps": steps,
                          "used": (float(s[0]), d, float(rel.max()))})
    assert best is not None
    out = best[1]
    if not out["holds"]:
        # No direction orders them: the shortest stretch that holds them all.
        ordered = np.sort(_wrap(s, period))
        if not np.isfinite(period):  # a line's: from the least to the greatest
            out["used"] = (float(ordered[0]), 1, float(ordered[-1] - ordered[0]))
            return out
        gaps = np.diff(np.r_[ordered, ordered[0] + period])
        k = int(np.argmax(gaps))
        out["used"] = (float(ordered[(k + 1) % len(ordered)]), 1, float(period - gaps[k]))
    return out


def _inside(points: Array, used: tuple[float, int, float], period: float) -> NDArray[np.bool_]:
    """Which loop coordinates ``points`` lie strictly inside the stretch ``used``."""
    start, d, length = used
    rel = _wrap(d * (points - start), period)
    return (rel > POSITION_TOLERANCE) & (rel < length - POSITION_TOLERANCE)


# -- the simulation ---------------------------------------------------------------------------
def _step(man: Manifold, spread: float) -> float:
    return np.radians(SIMULATION_STEP_DEG) / design_size(man, spread)


def _samples(man: Manifold, spread: float, length: float, least: int, extra: int = 0) -> int:
    """How many samples step a stretch of loop coordinate ``length`` (:func:`_step`), at
    least ``least`` and at most :data:`MAX_SIMULATION_SAMPLES`; ``extra`` counts an end."""
    return int(min(MAX_SIMULATION_SAMPLES, max(least, np.ceil(length / _step(man, spread)) + extra)))


def _loop_joints(chain: ClosedChain, loop: Loop, s: Array) -> tuple[Array, Array]:
    theta, branch = loop.place(s)
    joints = np.zeros((len(s), chain.n_joints))
    joints[:, 0] = theta
    return joints, branch


def nearest_on_loops(man: Manifold, q: Array, spread: float, skip: int = -1) -> Array:
    """Squared distance (L, N) of each location to each circuit of a closed chain.

    Each circuit is sampled along its loop coordinate (slides solved exactly), each
    location's best sample is refined by Newton steps on that circuit, and the smaller of
    the two is kept.  The circuit labelled ``skip`` is left out (its row stays inf).
    """
    chain = man.chain
    assert isinstance(chain, ClosedChain)
    loops = chain.loops(man)
    out = np.full((len(loops), len(q)), np.inf)
    for loop in loops:
        if loop.label == skip:
            continue
        n = _samples(man, spread, loop.extent, 16)
        joints, branch = _loop_joints(chain, loop, np.arange(n) * loop.extent / n)
        sq, sign, slides = grid_distances(man, joints, branch, q)
        cell = np.argmin(sq, axis=0)
        idx = np.arange(len(q))
        start = joints[cell].copy()
        if slides is not None:
            start[:, chain.slides] = slides[cell, idx]
        res = refine(man, q, start, sign[cell, idx], branch[cell], 3 * loop.extent / n)
        assert res.branch is not None  # refined on branches, so returned with them
        label, _ = chain.loop_of(man, res.joints[:, 0], res.branch)
        refined = np.where(label == loop.label, res.sqdist, np.inf)
        out[loop.label] = np.minimum(sq[cell, idx], refined)
    return out


def transmission_cosines(man: Manifold, joints: Array) -> Array | None:
    """The cosines (S,) of :func:`transmission_angles` at crank joints (S, m), every sample's
    (where the loop does not close, beyond +-1 by more than :data:`CLOSURE_SLACK`); None for
    a family without joint places (spatial)."""
    chain = man.chain
    fam = chain.family.as_rotary()
    if fam is None:
        return None
    nd, m = chain.n_dyad, fam.m
    p1, p2 = man.params[:nd], man.params[nd:]
    # Row 0 a reference pose of the coupler (crank angle 0), rows 1-3 the crank at 0, pi/2, pi.
    x = np.zeros((4, 2 * m))
    x[1:, 0] = (0.0, np.pi / 2, np.pi)
    D1, _ = chain.dyad.manifold(p1).evaluate(x)
    D2, _ = chain.dyad.manifold(p2).evaluate(x[:1])  # one pose of the follower
    _, A3 = fam.joint_places(p1, D1)
    _, B = fam.joint_places(p2, D1[:1])
    C, B2 = fam.joint_places(p2, D2)
    c0 = (A3[1] + A3[3]) / 2
    c1, c2 = (A3[1] - A3[3]) / 2, A3[2] - c0
    theta = joints[:, :1]
    A = c0 + np.cos(theta) * c1 + np.sin(theta) * c2
    coupler, follower = fam.side(A3[:1], B), fam.side(C, B2)
    return fam.corner_cos(coupler, follower, fam.side(A, C[:1]))


def _angles_of(cos: Array) -> Array | None:
    """Degrees of the cosines that close the loop (None where none does)."""
    closes = np.abs(cos) <= 1.0 + CLOSURE_SLACK
    if not closes.any():
        return None
    return np.degrees(np.arccos(np.clip(cos[closes], -1.0, 1.0)))


def transmission_angles(man: Manifold, joints: Array) -> Array | None:
    """Angles (S,) in degrees between coupler and follower at the follower's moving joint,
    at crank joints (S, m); None for a family without joint places (spatial).  Planar: at
    pivot ``B`` between ``BA`` and ``BC``; spherical: at axis ``B`` between the great
    circles to ``A`` and to ``C``.  Samples where the loop does not close are left out.

    It is the corner at ``B`` of the triangle ``ABC`` (:meth:`corner_cos`), whose sides
    ``BA`` (the coupler) and ``BC`` (the follower) are rigid, and whose third side runs from
    the crank's moving joint ``A`` to the follower's fixed one ``C``.  So the loop closure
    is not solved at each sample: ``A`` moves with the crank angle alone (the driving dyad
    at ``phi = 0``), and the two assembly branches, mirror images, have the same corner.

    ``A`` turns rigidly about the crank's fixed joint (a plane's point about a pivot, a
    sphere's axis about an axis), so each of its coordinates is a trigonometric polynomial
    of degree one in the crank angle:
    ``A(theta) = c0 + c1 cos(theta) + c2 sin(theta)``, with ``c0 = (A(0) + A(pi)) / 2``,
    ``c1 = (A(0) - A(pi)) / 2`` and ``c2 = A(pi/2) - c0`` from three places of the dyad.
    So the dyad is placed at those three angles only, not at each of the S samples (a
    design's report samples up to 20,000 crank angles); ``A`` agrees with placing the
    dyad at each sample to rounding.
    """
    cos = transmission_cosines(man, joints)
    return None if cos is None else _angles_of(cos)


def transmission_range(man: Manifold, joints: Array) -> dict[str, float] | None:
    """The least and greatest of :func:`transmission_angles` (``min``, ``max``, degrees).

    ``arccos`` decreases, so they are the angles of the greatest and the least closing
    cosine: two angles are taken, not S, and they are the same numbers."""
    cos = transmission_cosines(man, joints)
    if cos is None:
        return None
    on = cos[np.abs(cos) <= 1.0 + CLOSURE_SLACK]
    if not on.size:
        return None
    mu = _angles_of(np.array([on.max(), on.min()]))
    assert mu is not None  # both close
    return {"min": float(mu[0]), "max": float(mu[1])}


def _deg(x: Array | float) -> Any:
    return np.degrees(x).tolist() if isinstance(x, np.ndarray) else float(np.degrees(x))


def _order_report(order: dict[str, Any], sense: float = 1.0) -> dict[str, Any]:
    """``sense``: +1 where increasing loop coordinate turns the input's angle up at the
    first location (a rocking loop's branch -1 turns it down)."""
    return {"order": order["holds"], "order_reached": (order["reached"] + 1).tolist(),
            "direction": int(order["direction"] * sense), "input_travel_deg": _deg(order["steps"])}


def closed_defects(man: Manifold, q: Array, near: Nearest, sqdist: Array, spread: float,
                   design: dict[str, Any], unit: float = 1.0, driving: str = "O") -> dict[str, Any]:
    """The defects report of a closed chain's design (module docstring).

    Parameters
    ----------
    man : Manifold
        The design, in the solver's frame.
    q : ndarray, shape (N, k)
        The task's image points (solver frame).
    near : Nearest
        The fit's nearest points (crank joints and branches).
    sqdist : ndarray, shape (N,)
        Their squared distances.
    spread : float
        The task's spread (image units), which sets the simulation's step.
    design : dict
        The readable design (for its Grashof class).
    unit : float
        The task's length unit per image unit (a slider's stroke).
    driving : str
        The input: ``"O"`` the crank (the loop's coordinate), else one of the chain's
        :attr:`~solver.chains.protocol.ClosedChain.inputs`, whose ``branch``, ``order``
        direction, ``mobility``, dead points and travel are :func:`input_defects`'.
    """
    chain = man.chain
    assert isinstance(chain, ClosedChain)
    loops = chain.loops(man)
    branch = near.branch if near.branch is not None else np.full(len(q), float(man.branch))
    label, s = chain.loop_of(man, near.joints[:, 0], branch)
    on = label[label >= 0]
    fit_loop = int(np.bincount(on).argmax()) if on.size else -1
    # The circuit each location is nearest on; ties go to the fit's.
    need = np.where(label >= 0, label, -1)
    if fit_loop >= 0 and len(loops) > 1:
        others = nearest_on_loops(man, q, spread, skip=fit_loop)
        nearer = others.min(0) < sqdist * (1 - NEARER_TOLERANCE) - NEARER_FLOOR
        need = np.where(nearer, others.argmin(0), need)
    circuit = bool(fit_loop >= 0 and np.all(need == fit_loop))
    grashof = design.get("grashof", design.get("spherical_grashof"))
    out: dict[str, Any] = {"circuit": circuit, "circuits": len(loops),
                           "circuit_of_location": need.tolist()}
    if fit_loop < 0:
        return out | {"branch": False, "order": False, "order_reached": None, "direction": None,
                      "input_travel_deg": None, "dead_points_passed_deg": None,
                      "mobility": {"input": None, "grashof": grashof},
                      "transmission_angle_deg": None, "task_travel_deg": None,
                      **({"task_travel": None} if chain.input_slide else {}), "buildable": False}
    loop = loops[fit_loop]
    mine = label == fit_loop
    order = order_along(s, loop.period)
    order["holds"] = bool(order["holds"] and mine.all())
    start, d, length = order["used"]
    k = _samples(man, spread, length, 2, 1)
    joints, places = _loop_joints(chain, loop, start + d * np.linspace(0.0, length, k))
    if driving in chain.inputs:
        report = input_defects(man, loop, s, order, driving, spread, unit)
        report["branch"] = bool(mine.all() and report["branch"])
        report["order"] = order["holds"]
        report["mobility"]["grashof"] = grashof
        return out | report | {"buildable": bool(circuit and report["branch"] and order["holds"])} \
            | chain.motion_report(man, joints, unit, driving, places)
    dead = loop.dead_points
    passed = dead[_inside(dead, order["used"], loop.period)]
    branch_ok = bool(mine.all() and passed.size == 0)
    sense = 1.0 if loop.branch is not None or branch[0] > 0 else -1.0
    if chain.input_slide:
        out |= _slide_report(loop, order, passed, near.joints[0, 0], sense, unit) | {
            "branch": branch_ok, "buildable": bool(circuit and branch_ok and order["holds"])}
        out["mobility"]["grashof"] = grashof
        return out | chain.motion_report(man, joints, unit, driving, places)
    if loop.branch is not None:
        mobility = {"input": "crank", "range_deg": [0.0, 360.0], "grashof": grashof}
    else:
        lo = np.degrees(loop.lo) % 360.0
        mobility = {"input": "rocker", "range_deg": [lo, lo + np.degrees(loop.width)],
                    "grashof": grashof}
    mu = transmission_range(man, joints)
    out |= _order_report(order, sense) | {
        "branch": branch_ok,
        "dead_points_passed_deg": [float(np.degrees(loop.place(np.array([p]))[0][0]) % 360.0)
                                   for p in passed],
        "mobility": mobility,
        "transmission_angle_deg": mu,
        "task_travel_deg": _deg(length),
        "buildable": bool(circuit and branch_ok and order["holds"]),
    } | chain.motion_report(man, joints, unit, driving, places)
    return out


def _slide_report(loop: Loop, order: dict[str, Any], passed: Array, first: float, sense: float,
                  unit: float) -> dict[str, Any]:
    """The order, travel, dead points and mobility of a slide input that is the loop's own
    coordinate (a PRRP's first slide), as :func:`input_defects` reports a slide: lengths in
    task units (``unit`` per image unit), dead points and ``range`` measured along the slide
    from its place ``first`` (image units) at the first location; ``range`` None where the
    slide is unbounded (parallel slides: each branch a line)."""
    at_dead = loop.place(passed)[0] if passed.size else np.zeros(0)
    span = [float((loop.lo - first) * unit), float((loop.lo + loop.width - first) * unit)]
    return {"order": order["holds"], "order_reached": (order["reached"] + 1).tolist(),
            "direction": int(order["direction"] * sense), "input_travel": (order["steps"] * unit).tolist(),
            "input_travel_deg": None, "dead_points_passed": ((at_dead - first) * unit).tolist(),
            "dead_points_passed_deg": None,
            "mobility": {"input": "slider", "range": span if loop.bounded else None},
            "transmission_angle_deg": None, "task_travel": float(order["used"][2] * unit),
            "task_travel_deg": None}


# -- another joint as the input -----------------------------------------------------------------
def _input_along(man: Manifold, loop: Loop, s: Array, driving: str) -> Array:
    """The input ``driving`` at loop coordinates ``s`` (S,), in the order given: angles
    unwrapped along it (so ``s`` must step finely); a sample where rounding leaves the loop
    open takes its neighbours' value."""
    chain = man.chain
    theta, branch = loop.place(s)
    v = chain.input_values(man, theta[:, None], branch, driving)
    ok = np.isfinite(v)
    if not ok.all():
        if not ok.any():
            raise ValueError(f"{chain.name}: the loop does not close along its circuit")
        v = np.interp(np.arange(len(v)), np.flatnonzero(ok), v[ok])
    return np.unwrap(v) if chain.inputs[driving] == "angle" else v


def input_dead_points(man: Manifold, loop: Loop, driving: str, spread: float
                      ) -> tuple[Array, Array, Array, int]:
    """Where the input ``driving`` stops being monotone along a circuit: its dead points.

    The circuit does not depend on the input; along it (loop coordinate ``s``) the passive
    joints' Jacobian for this input is singular exactly where the input's rate ``dv/ds``
    changes sign, a local extremum of ``v(s)``.  The circuit is sampled as
    :func:`nearest_on_loops` samples it, and each sign change of the differences is placed
    at the vertex of the parabola through its three samples.

    Returns
    -------
    dead : ndarray, shape (P,)
        Loop coordinates of the dead points.
    values : ndarray, shape (P,)
        The input there (image units, or radians in ``[0, 2 pi)``).
    samples : ndarray, shape (S,)
        The input along the circuit's samples (unwrapped angles).
    turns : int
        How often an angle input turns round over one period of the circuit (0 for a slide).
    """
    n = _samples(man, spread, loop.extent, 16)
    h = loop.extent / n
    grid = np.arange(n, dtype=float) * h
    v = _input_along(man, loop, grid, driving)
    angular = man.chain.inputs[driving] == "angle"
    closing = v[0] - v[-1]
    if angular:  # the sample after the last is the first, a whole number of turns on
        closing = (closing + np.pi) % (2 * np.pi) - np.pi
    dv = np.r_[np.diff(v), closing]
    prev = np.roll(dv, 1)
    ext = np.flatnonzero(prev * dv < 0)
    curve = dv[ext] - prev[ext]
    shift = -h * (dv[ext] + prev[ext]) / (2 * np.where(curve != 0, curve, 1.0))
    dead = np.asarray(loop.wrap(grid[ext] + np.clip(shift, -h, h)), dtype=float)
    values = _input_along(man, loop, dead, driving) if dead.size else np.zeros(0)
    if angular and values.size:
        values = values % (2 * np.pi)
    turns = int(np.rint(dv.sum() / (2 * np.pi))) if angular else 0
    return dead, values, v, turns


def input_defects(man: Manifold, loop: Loop, s: Array, order: dict[str, Any], driving: str,
                  spread: float, unit: float = 1.0) -> dict[str, Any]:
    """``branch``, ``direction``, ``mobility``, the dead points passed and the travel of
    the input ``driving`` on the circuit ``loop`` through locations at loop coordinates
    ``s`` (N,), whose order along it is ``order`` (:func:`order_along`).

    Keys are the crank's: ``branch`` holds when no dead point of this input
    (:func:`input_dead_points`) lies inside the stretch used; ``direction`` is +1 where the
    input rises as the motion leaves the first location; ``mobility`` is ``crank`` for an
    angle that turns fully and monotonically round the circuit, else ``rocker`` with its
    ``range_deg``, or ``slider`` with its ``range`` (task units).  An angle reports
    ``dead_points_passed_deg``, ``input_travel_deg`` and ``task_travel_deg`` (its total
    turn over the stretch used, back and forth); a slide ``dead_points_passed``,
    ``input_travel`` and ``task_travel`` in task units (``unit`` per image unit), and a
    ``task_travel_deg`` of None; its dead points and ``range`` are measured along the
    slide's direction from its place at the first location (an origin no frame moves).
    """
    angular = man.chain.inputs[driving] == "angle"
    period = loop.period
    dead, at_dead, around, turns = input_dead_points(man, loop, driving, spread)
    inside = _inside(dead, order["used"], period)
    start, d, length = order["used"]
    k = _samples(man, spread, length, 2, 1)
    # The stretch used, with the locations on it, unwrapped as one motion.
    rel = np.r_[np.linspace(0.0, length, k), np.minimum(_wrap(d * (s - start), period), length)]
    ordered = np.argsort(rel, kind="stable")
    v = np.empty(len(rel))
    v[ordered] = _input_along(man, loop, start + d * rel[ordered], driving)
    path, at = v[:k], v[k:]
    h = min(_step(man, spread), loop.extent / 4)
    leave = _input_along(man, loop, s[0] + order["direction"] * np.array([0.0, h]), driving)
    sense = 1 if leave[1] >= leave[0] else -1
    steps = sense * np.diff(at)
    travel = float(np.abs(np.diff(path)).sum())
    if not angular:  # measured from the first location, whatever the frame's origin
        mobility: dict[str, Any] = {"input": "slider", "range": [float((around.min() - at[0]) * unit),
                                                                 float((around.max() - at[0]) * unit)]}
        return {"branch": not inside.any(), "order_reached": (order["reached"] + 1).tolist(),
                "direction": sense, "dead_points_passed": ((at_dead[inside] - at[0]) * unit).tolist(),
                "dead_points_passed_deg": None, "mobility": mobility,
                "input_travel": (steps * unit).tolist(), "task_travel": travel * unit,
                "task_travel_deg": None}
    if dead.size == 0 and abs(turns) == 1:
        mobility = {"input": "crank", "range_deg": [0.0, 360.0]}
    else:
        lo = float(np.degrees(around.min()))
        mobility = {"input": "rocker", "range_deg": [lo % 360.0, lo % 360.0 + float(np.degrees(np.ptp(around)))]}
    return {"branch": not inside.any(), "order_reached": (order["reached"] + 1).tolist(),
            "direction": sense, "dead_points_passed_deg": _deg(at_dead[inside]) if inside.any() else [],
            "mobility": mobility, "input_travel_deg": _deg(steps), "task_travel_deg": _deg(travel)}


def open_defects(near: Nearest, slide: bool = False, length: float = 1.0) -> dict[str, Any]:
    """An open dyad's report: the order and travel of its input (joint 0), a crank angle, or
    with ``slide`` a slide (a PR dyad's), whose travel ``input_travel`` and ``task_travel``
    are lengths in the task's units (``length`` per image unit) and whose ``task_travel_deg``
    is None."""
    if not slide:
        order = order_along(near.joints[:, 0], 2 * np.pi)
        return _order_report(order) | {"task_travel_deg": _deg(order["used"][2]),
                                       "buildable": order["holds"]}
    s = near.joints[:, 0]
    # A slide does not wrap round: a period beyond twice its range makes every backward
    # step the shorter way, so order_along orders it as a line.
    order = order_along(s - s.min(), 4 * float(np.ptp(s)) + 1.0)
    return {"order": order["holds"], "order_reached": (order["reached"] + 1).tolist(),
            "direction": int(order["direction"]), "input_travel": (order["steps"] * length).tolist(),
            "task_travel": order["used"][2] * length, "task_travel_deg": None,
            "buildable": order["holds"]}


def defects(man: Manifold, q: Array, near: Nearest, sqdist: Array, spread: float,
            design: dict[str, Any], length: float = 1.0, driving: str = "O") -> dict[str, Any]:
    """The defects report of any chain's design (:func:`closed_defects`, :func:`open_defects`);
    ``length`` is the task's length unit per image unit (a slide's travel), ``driving`` a
    closed chain's input."""
    if man.chain.closed:
        return closed_defects(man, q, near, sqdist, spread, design, length, driving)
    return open_defects(near, bool(man.chain.slides[0]), length)


# -- degenerate designs -------------------------------------------------------------------------
def link_ratio(chain: Chain, design: dict[str, Any]) -> float | None:
    """Longest over shortest link of a planar or spherical closed chain (spherical link
    angles folded into [0, 90] degrees, which an axis reversal maps them to); None for
    dyads and for the spatial 4C, whose links pair a twist with a distance."""
    links = design.get("links")
    if not chain.closed or not links:
        return None
    v = chain.family.comparable_links(links)
    if v is None:
        return None
    return float(v.max() / v.min()) if v.min() > 0 else float("inf")


def size(chain: Chain, q: Array, params: Array, spread: float) -> float | None:
    """The design's reach over the task's spread: its largest length parameter (pivot
    distance or link length) with the world origin at the locations' centroid; None for a
    task without translations."""
    centre = centroid(chain, q)
    if centre is None or spread <= 0 or not chain.family.length_params.any():
        return None
    return reach(chain, centre, params) / spread


def centroid(chain: Chain, q: Array) -> Array | None:
    """The centroid of the locations' origins (None for a chain without translations)."""
    origins = chain.family.origins(q)
    return None if origins is None else origins.mean(0)


def reach(chain: Chain, centre: Array, params: Array) -> float:
    """The largest length parameter of a design (``params`` of the chain or of one of its
    dyads) with the world origin moved to ``centre``: how far it reaches from the task,
    whatever the user's origin (0 for a chain without lengths)."""
    mask = chain.length_mask
    if params.size < mask.size:  # one dyad of a closed chain (a seed)
        mask = mask[: params.size]
        shifted = chain.parts[0][0].shift_dyad(params, centre)
    else:
        shifted = chain.shift(params, centre)
    if not mask.any():
        return 0.0
    return float(np.abs(shifted[mask]).max())


def degeneracy(chain: Chain, q: Array, params: Array, spread: float, design: dict[str, Any],
               task_travel_deg: float | None, limits: Any = None, task_travel: float | None = None,
               length: float = 1.0) -> dict[str, Any]:
    """``input_travel_deg``, ``input_travel``, ``link_ratio``, ``size``, ``degenerate`` and
    its ``reasons``.

    ``task_travel_deg`` is an angle input's travel over the task, ``task_travel`` a slide
    input's (task units, ``length`` per image unit), compared with :data:`MIN_TRAVEL_SPREAD`
    task spreads.  ``limits`` holds ``min_travel_deg``, ``max_link_ratio`` and ``max_size``
    (the request's ``options.degenerate``); None takes :data:`MIN_TRAVEL_DEG`,
    :data:`MAX_LINK_RATIO`, :data:`MAX_SIZE`.
    """
    min_travel = getattr(limits, "min_travel_deg", MIN_TRAVEL_DEG)
    min_slide = getattr(limits, "min_travel_spread", MIN_TRAVEL_SPREAD) * spread * length
    max_ratio = getattr(limits, "max_link_ratio", MAX_LINK_RATIO)
    max_size = getattr(limits, "max_size", MAX_SIZE)
    ratio = link_ratio(chain, design)
    reach = size(chain, q, params, spread)
    reasons = []
    if task_travel_deg is not None and task_travel_deg < min_travel:
        reasons.append(f"the input turns through only {task_travel_deg:.3g} deg over the whole "
                       f"task (under {min_travel:g}): a slider or a locked joint in disguise")
    if task_travel is not None and spread > 0 and task_travel < min_slide:
        reasons.append(f"the input slides only {task_travel:.3g} over the whole task (under "
                       f"{min_slide:.3g}, {min_slide / (spread * length):g} task spreads): a locked joint in disguise")
    if ratio is not None and ratio > max_ratio:
        reasons.append(f"its longest link is {ratio:.3g} times its shortest (over {max_ratio:g})")
    if reach is not None and reach > max_size:
        reasons.append(f"it reaches {reach:.3g} task spreads from the locations (over {max_size:g})")
    return {"input_travel_deg": task_travel_deg, "input_travel": task_travel, "link_ratio": ratio, "size": reach,
            "degenerate": bool(reasons), "reasons": reasons}


def why_not_buildable(report: dict[str, Any]) -> list[str]:
    """Why a ``defects`` report is not buildable, a short line per failing check (empty
    when it is); location numbers from 1."""
    if report.get("buildable"):
        return []
    out = []
    if report.get("circuit") is False:
        labels = np.asarray(report["circuit_of_location"])
        on = labels[labels >= 0]
        if on.size == 0:
            out.append("circuit: the linkage does not assemble at any location")
        else:
            main = np.bincount(on).argmax()
            off = np.flatnonzero(labels != main) + 1
            out.append(f"circuit: location{'s' if off.size > 1 else ''} "
                       f"{', '.join(map(str, off))} on another circuit")
    if report.get("branch") is False and report.get("dead_points_passed_deg"):
        out.append("branch: dead point passed at "
                   + ", ".join(f"{p:.1f}" for p in report["dead_points_passed_deg"]) + " deg")
    elif report.get("branch") is False and report.get("dead_points_passed"):
        out.append("branch: dead point of the slide passed at "
                   + ", ".join(f"{p:.4g}" for p in report["dead_points_passed"]))
    if report.get("order") is False and report.get("order_reached") is not None:
        out.append("order: locations reached " + " ".join(map(str, report["order_reached"])))
    return out


def unmet(require: list[str], report: dict[str, Any], degenerate: bool) -> list[str]:
    """The requirements (:data:`REQUIREMENTS`) a solution's ``defects`` report fails.

    A requirement the chain does not have (a dyad's circuit) is not checked here: requests
    that ask one are refused when they are validated.
    """
    failed = []
    for need in require:
        if need == "not_degenerate":
            ok = not degenerate
        elif need == "crank":
            ok = "mobility" not in report or report["mobility"]["input"] == "crank"
        elif need == "grashof":
            ok = "mobility" not in report or report["mobility"]["grashof"] in GRASHOF_CLASSES
        else:
            ok = bool(report.get(need, True))
        if not ok:
            failed.append(need)
    return failed
