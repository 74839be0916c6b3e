"""The motion of a fitted mechanism: its circuit, the body's poses and the joints' places.

A design on a task (the body ``POST /v1/evaluate`` takes) moves its body along one circuit:

- a closed chain (4R, 4C) on the crank angles where it can be assembled: all of them on the
  design's branch when the crank turns fully round, otherwise one arc traced out on one branch
  and back on the other (they meet at the arc's dead points), which is the circuit that the
  inner problem fits (:func:`solver.nearest.nearest_points`); a 4C's crank slide, which the
  closure leaves free, follows the nearest slides of the locations along the circuit;
- an open chain (RR, CC) has two (four) free joints, so its motion is the path through the
  nearest joints of the locations, in the task's order, each joint turning the short way.

Every sample gives the joint values, the body's pose in the request's location format, and
the world coordinates of the joints (planar: pivots; spherical: axis points on the unit
sphere; spatial: the feet of each link's common normal on its joint lines).  The nearest
joints of each location are samples themselves, so the motion passes through every nearest
manifold point exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.chains import CHAINS, Chain, ClosedChain
from solver.chains.protocol import Manifold
from solver.errors import InfeasibleDesign
from solver.nearest import Nearest
from solver.shared import Array
from solver.synthesis.report import design_report
from solver.synthesis.task import from_user, task_from

DEFAULT_SAMPLES = 120
"""Samples along the circuit when a request names no number."""

MAX_SAMPLES = 5000
"""Most samples of one motion (the answer is a few hundred bytes per sample)."""


@dataclass
class Fitted:
    """A design on a task: its manifold and the nearest point of each location.

    Everything here is in the user's world frame (a ``"centred"`` task searches its nearest
    points in its own frame; the joints are the same in both).

    Attributes
    ----------
    chain : Chain
    q : ndarray, shape (N, k)
        The desired image points, translations divided by ``length``.
    length : float
        The characteristic length.
    manifold : Manifold
    near : Nearest
        Nearest manifold points of the locations.
    rows : list of dict
        Per location ``squared_distance``, ``distance`` and ``joints``, as evaluate reports.
    design : dict
        The readable design.
    """

    chain: Chain
    q: Array
    length: float
    manifold: Manifold
    near: Nearest
    rows: list[dict[str, Any]]
    design: dict[str, Any]


def fit(request: Any) -> Fitted:
    """The nearest points of a validated evaluate request's design, as ``evaluate`` finds them.

    Raises
    ------
    InfeasibleDesign
        When a closed chain's design cannot be assembled at any crank angle.
    """
    task = task_from(request, request.locations, request.options)
    if task.metric != "image" and task.chain is not CHAINS[request.chain]:
        # A projected metric's nearest points are poses of the design's spherical image:
        # the motion and pictures show the planar design's own poses, matched to the
        # locations in the image metric at the same length and frame.
        options = request.options.model_copy(update={"metric": "image", "frame": task.frame,
                                                     "characteristic_length": task.length})
        return fit(request.model_copy(update={"options": options}))
    chain, fam = task.chain, task.chain.family
    params, branch = fam.params_from_design(request.design, chain.closed, task.length)
    rows, near = design_report(task, from_user(task, params, branch)[0], branch)
    if not np.all(np.isfinite(near.sqdist)):
        raise InfeasibleDesign("design: the linkage cannot be assembled at any crank angle")
    man = chain.manifold(params, branch)
    # The same joints on the user's frame's manifold: the nearest points as the user sees them.
    near = replace(near, D=man.evaluate(near.joints, 0, near.branch)[0])
    q = fam.image_points(request.locations, task.length)
    design = fam.design(params, chain.closed, branch, task.length)
    return Fitted(chain, q, task.length, man, near, rows, design)


# -- poses ----------------------------------------------------------------------------------------
def frames(chain: Chain, D: Array, length: float) -> tuple[Array, Array]:
    """Rotations and translations of image points ``D`` (N, k), in the task's units.

    Returns ``R`` (N, 2, 2) and ``t`` (N, 2) for planar chains, ``R`` (N, 3, 3) and ``t``
    (N, 3) otherwise (spherical: ``t = 0``): the family's :meth:`frames`.
    """
    return chain.family.frames(D, length)


def poses(chain: Chain, D: Array, length: float) -> list[dict[str, Any]]:
    """Image points ``D`` (N, k) as locations in the request's format (the family's
    :meth:`locations`: planar ``{x, y, theta_deg}``; spherical ``{quaternion}``, scalar last;
    spatial ``{quaternion, translation}``; a quaternion's sign with a non-negative scalar)."""
    return chain.family.locations(D, length)

# -- joint places ---------------------------------------------------------------------------------
def _dyads(fitted: Fitted) -> list[Array]:
    p = fitted.manifold.params
    return [p[part] for _, part in fitted.chain.parts]



def joint_names(fitted: Fitted) -> tuple[list[str], list[tuple[str, str]]]:
    """Names of the joint points, and the links between them (pairs of names)."""
    return fitted.chain.family.joint_labels(fitted.chain.closed)

def joint_points(fitted: Fitted, D: Array) -> tuple[dict[str, Array], dict[str, Array]]:
    """World places of the joints at image points ``D`` (N, k), in the task's units.

    Returns
    -------
    points : dict of name -> ndarray, shape (N, 2) or (N, 3)
        Planar: the pivots; spherical: the axes' points on the unit sphere; spatial: the
        feet of each dyad's common normal on its fixed and moving lines.
    directions : dict of name -> ndarray, shape (N, 3)
        Spatial only: the joint lines' unit directions (empty for the other families).
    """
    chain, L = fitted.chain, fitted.length
    at = frames(chain, D, L)
    points: dict[str, Array] = {}
    directions: dict[str, Array] = {}
    for i, p in enumerate(_dyads(fitted)):
        pts, dirs = chain.family.joint_points(p, D, at, L, i, chain.closed)
        points.update(pts)
        directions.update(dirs)
    return points, directions



# -- the circuit ----------------------------------------------------------------------------------
@dataclass
class Circuit:
    """Samples along a fitted mechanism's circuit.

    Attributes
    ----------
    kind : str
        ``"full-rotation"``, ``"rocking"`` (one arc, out on one branch and back on the other),
        ``"line"`` (an unbounded slide: a window of a branch that runs without end)
        or ``"path"`` (an open chain's path through the locations' nearest joints).
    joints : ndarray, shape (S, n_joints)
        The chain's joint variables at each sample.
    branch : ndarray, shape (S,), or None
        A closed chain's branch at each sample.
    at_location : ndarray of int, shape (N,)
        The sample that is each location's nearest point.
    """

    kind: str
    joints: Array
    branch: Array | None
    at_location: NDArray[np.int_]


def circuit(fitted: Fitted, samples: int = DEFAULT_SAMPLES) -> Circuit:
    """About ``samples`` points along the circuit, plus one at each location's nearest joints."""
    if isinstance(fitted.chain, ClosedChain):
        return _closed_circuit(fitted, fitted.chain, samples)
    return _open_path(fitted, samples)


def _open_path(fitted: Fitted, samples: int) -> Circuit:
    x = fitted.near.joints.copy()
    angles = fitted.chain.angles
    # Each angle turns the short way from one location to the next.
    steps = np.diff(x, axis=0)
    steps[:, angles] = (steps[:, angles] + np.pi) % (2 * np.pi) - np.pi
    x = np.concatenate([x[:1], x[:1] + np.cumsum(steps, axis=0)])
    n = len(x)
    per = max(1, int(np.ceil((samples - 1) / max(n - 1, 1))))
    s = np.arange((n - 1) * per + 1) / per  # location i at s = i
    joints = np.stack([np.interp(s, np.arange(n), x[:, j]) for j in range(x.shape[1])], -1)
    return Circuit("path", joints, None, np.arange(n) * per)


def _closed_circuit(fitted: Fitted, chain: ClosedChain, samples: int) -> Circuit:
    """Samples along the loop (:meth:`ClosedChain.loops`) that holds the first location's
    nearest point: a full turn from it on its branch, or its arc out and back."""
    man, near = fitted.manifold, fitted.near
    m = chain.family.m
    theta_i = near.joints[:, 0]
    branch_i = near.branch if near.branch is not None else np.full(len(theta_i), float(man.branch))
    label, s_i = chain.loop_of(man, theta_i, branch_i)
    loops = chain.loops(man)
    if not loops or label[0] < 0:
        raise InfeasibleDesign("design: the linkage cannot be assembled at its nearest points")
    loop = loops[label[0]]
    period = loop.extent  # an unbounded slide's window
    if loop.branch is not None:
        kind = "full-rotation" if loop.bounded else "line"
        origin = s_i[0]  # the full turn starts at the first location
    else:
        kind, origin = "rocking", 0.0
    s_i = loop.wrap(s_i - origin)
    s = np.concatenate([np.arange(samples) * period / samples, s_i])
    order = np.argsort(s, kind="stable")
    s = s[order]
    at_location = np.empty(len(theta_i), dtype=int)
    at_location[order[order >= samples] - samples] = np.nonzero(order >= samples)[0]
    theta, branch = loop.place(s + origin)
    # The locations' own samples keep their nearest branch and joints exactly.
    theta[at_location] = theta_i
    branch[at_location] = branch_i
    joints = np.zeros((len(s), chain.n_joints))
    joints[:, 0] = theta
    if m == 2:
        # The crank's slide is free: it follows the locations' nearest slides.
        ks = np.argsort(s_i)
        joints[:, 1] = np.interp(s, s_i[ks], near.joints[ks, 1], period=period)
        joints[at_location, 1] = near.joints[:, 1]
    return Circuit(kind, joints, branch, at_location)


def solution_request(result: dict[str, Any], locations: list[Any], solution: int = 1) -> dict[str, Any]:
    """The evaluate body of a result's ``solution``-th distinct solution (1 = the best).

    The result's ``options`` are passed on, so that evaluating the body reproduces the
    solution's objective (its characteristic length above all).

    Raises
    ------
    ValueError
        When the result has no such solution.
    """
    solutions = result.get("solutions") or []
    if not 1 <= solution <= len(solutions):
        raise ValueError(f"solution must be between 1 and {len(solutions)}, not {solution}")
    # A group's solutions each name their own chain.
    return {"chain": solutions[solution - 1].get("chain", result["chain"]), "locations": locations,
            "design": solutions[solution - 1]["design"], "options": result["options"]}


# -- the motion as JSON ---------------------------------------------------------------------------
def _joint_values(fitted: Fitted, joints: Array, branch: Array | None) -> Array:
    """A closed chain's crank joints completed by its loop closure (the open-chain joints)."""
    chain = fitted.chain
    if isinstance(chain, ClosedChain):
        return chain.open_joints(fitted.manifold, joints, branch)[0]
    return joints


def _named_joints(fitted: Fitted, x: Array) -> list[dict[str, float]]:
    names = fitted.chain.family.joint_names
    out = []
    for row in x:
        out.append({
            name: float(np.degrees(v) % 360.0) if name.endswith("_deg") else float(v * fitted.length)
            for name, v in zip(names, row)
        })
    return out


def motion(request: Any, samples: int = DEFAULT_SAMPLES) -> dict[str, Any]:
    """The motion of a validated evaluate request's design, as JSON.

    Returns
    -------
    dict
        ``chain``, ``circuit`` (its kind), ``design``, ``links`` (pairs of joint names),
        ``samples`` (per sample: ``joints``, ``pose`` in the request's location format,
        ``points`` name -> world coordinates, and for spatial chains ``directions`` of the
        joint lines; closed chains also ``branch``) and ``locations`` (per desired location:
        ``sample``, the index of the sample that is its nearest point, ``fraction`` along the
        motion, ``distance`` and the ``achieved`` pose).
    """
    fitted = fit(request)
    path = circuit(fitted, samples)
    D, valid = fitted.manifold.evaluate(path.joints, 0, path.branch)
    # Dead points may fail the assembly test by a rounding error; the samples next to them
    # carry the motion, so they are dropped rather than reported broken.
    keep = valid.copy()
    keep[path.at_location] = True
    index = np.cumsum(keep) - 1
    D, joints = D[keep], path.joints[keep]
    branch = None if path.branch is None else path.branch[keep]
    D[index[path.at_location]] = fitted.near.D
    x = _joint_values(fitted, joints, branch)
    points, directions = joint_points(fitted, D)
    names, links = joint_names(fitted)
    pose = poses(fitted.chain, D, fitted.length)
    named = _named_joints(fitted, x)
    out_samples = []
    for k in range(len(D)):
        sample: dict[str, Any] = {
            "joints": named[k],
            "pose": pose[k],
            "points": {n: points[n][k].tolist() for n in names},
        }
        if directions:
            sample["directions"] = {n: directions[n][k].tolist() for n in names}
        if branch is not None:
            sample["branch"] = int(branch[k])
        out_samples.append(sample)
    achieved = poses(fitted.chain, fitted.near.D, fitted.length)
    last = max(len(D) - 1, 1)
    locations = [
        {"index": i, "sample": int(index[k]), "fraction": float(index[k] / last),
         "distance": fitted.rows[i]["distance"], "achieved": achieved[i]}
        for i, k in enumerate(path.at_location)
    ]
    return {
        "chain": fitted.chain.name,
        "circuit": path.kind,
        "design": fitted.design,
        "links": [list(pair) for pair in links],
        "samples": out_samples,
        "locations": locations,
        "characteristic_length": fitted.length,
    }
