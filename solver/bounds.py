"""Bounds on a design, enforced inside the outer optimisation (issue 11, section 2).

A request's ``options.bounds`` becomes a set of smooth constraint functions
``g_j(r) <= 0`` of the design parameters ``r`` (solver frame and units), each scaled to be
dimensionless (a pivot's distance outside its box in half-sides of the box, a length's
square over the largest allowed square, cosines as they are):

- ``fixed_pivot``, ``moving_pivot`` (planar): a box, ``(lo - p) / h <= 0`` and
  ``(p - hi) / h <= 0`` per coordinate with ``h`` half the box's smaller side, or a circle,
  ``(|p - c|^2 - R^2) / R^2 <= 0``, for every fixed pivot ``u`` (world, the user's frame) and
  moving pivot ``-v`` (moving frame);
- ``link_length`` (planar): ``(lo^2 - l^2) / hi^2 <= 0`` and ``(l^2 - hi^2) / hi^2 <= 0`` for
  every link ``l`` (dyad: the crank; 4R: ground ``|C - O|``, crank, coupler ``|A - B|`` and
  follower);
- ``fixed_axis``, ``moving_axis`` (spherical, spatial): ``cos^2(h) - (d . c)^2 <= 0`` for
  every joint axis direction ``d`` (a line: either sense) in a cone of axis ``c``, half angle
  ``h``;
- ``twist_deg`` (spherical, spatial): ``cos(l) - cos(lo) <= 0`` and ``cos(hi) - cos(l) <= 0``
  for every link angle ``l`` in ``[0, pi]`` (dyad: the twist; 4R, 4C: also ground
  ``angle(s1, s2)`` and coupler ``angle(w1, w2)``);
- ``min_transmission_angle_deg`` (planar and spherical closed chains):
  ``cos^2(mu) - cos^2(mu_min) <= 0``, i.e. ``mu`` in ``[mu_min, pi - mu_min]``, at the crank
  angles nearest each location's pose and at seven points between consecutive ones.  There
  the crank's moving pivot is the location's pose of ``A`` carried onto the crank's circle
  (cone), so ``mu`` is the mechanism's own transmission angle at that crank angle, by the law
  of cosines ``|AC|^2 = c^2 + f^2 - 2 c f cos(mu)`` (spherical: ``cos(AC) = cos(c) cos(f) +
  sin(c) sin(f) cos(mu)``); it is a smooth function of ``r`` alone.  This is the penalty's
  surrogate: whether a solution is within the bound is decided by the simulated motion
  (:func:`solver.defects.closed_defects`, ``transmission_angle_deg``).

``options.require`` ``"order"`` (or ``"branch"``) acts inside the optimisation too, for
planar and spherical chains: the crank's turns between consecutive locations (its angles at
the locations' poses, as above) must all go one way and add up to less than a turn,
``-d step_i / pi <= 0`` and ``(d sum_i step_i - 2 pi) / pi <= 0`` with ``d`` the sense of
their sum.  A crank that turns one way through the locations in order meets them in order,
and a rocker that does so passes no dead point between them (a dead point turns the crank
back); the filter on the simulated motion still decides (:func:`solver.defects.unmet`).

The penalty is ``P(r) = w sum_j max(0, g_j(r) + MARGIN)^2``: a squared hinge, smooth to
first order, zero well inside, that keeps the design :data:`MARGIN` inside so that a finite
weight lands within the bounds.  Its gradient ``2 w sum_j max(0, g_j + MARGIN) grad g_j``
takes ``grad g`` by complex-step differentiation: every ``g_j`` is written with analytic
operations only (no ``abs``, no branches), so ``Im g(r + i h e_k) / h`` with ``h = 1e-30`` is
``dg/dr_k`` to rounding, with no step-size error; all ``n`` components come from one batched
evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from solver.algebra import matrix_from_quaternion

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Term = Callable[[CArray], CArray]

BOUND_FIELDS: dict[str, tuple[str, ...]] = {
    "planar_rr": ("fixed_pivot", "moving_pivot", "link_length"),
    "planar_4r": ("fixed_pivot", "moving_pivot", "link_length", "min_transmission_angle_deg"),
    "spherical_rr": ("fixed_axis", "moving_axis", "twist_deg"),
    "spherical_4r": ("fixed_axis", "moving_axis", "twist_deg", "min_transmission_angle_deg"),
    "spatial_cc": ("fixed_axis", "moving_axis", "twist_deg"),
    "spatial_4c": ("fixed_axis", "moving_axis", "twist_deg"),
}
"""The bounds each chain has; a request giving another is refused by name."""

MARGIN = 1e-3
"""The penalty keeps a design this far inside each (scaled) bound, so that the descent's end,
which a finite weight leaves slightly outside the shrunk bound, is within the true one."""

TOLERANCE = 1e-9
"""A design is within a bound when its scaled ``g`` is at most this."""

STEP = 1e-30
"""The complex step."""

PULL_STEPS = 30
"""Gauss-Newton steps at most that pull a start inside the bounds."""

PULL_NEAR = 0.05
"""Bounds within this (scaled) of their edge take part in a pull's step, held where they are."""

WEIGHT = 10.0
"""The first penalty weight, times ``1 + f`` at the start of the descent."""

GROWTH = 100.0
"""Each penalty round multiplies the weight by this."""

ROUNDS = 3
"""Penalty rounds after the first, for a descent that ended outside the bounds."""

SOFT = ("order",)
"""Terms that steer the descent at the first weight, never raised: a requirement the filter
decides on the simulated motion, which a stiff penalty would meet by collapsing the crank's
turns to nothing (a degenerate design of huge objective)."""

BISECTIONS = 3
"""The transmission angle is penalised at ``2^BISECTIONS - 1`` crank angles between
consecutive locations."""

TRANSMISSION_MARGIN_DEG = 1.0
"""The penalty aims this much inside the transmission-angle bound: the simulated motion
between its samples dips a little lower."""


# -- complex-safe pieces ------------------------------------------------------------------------
def _sq(x: CArray) -> CArray:
    """``x . x`` over the last axis, without conjugation (analytic)."""
    return (x * x).sum(-1)


def _unit(x: CArray) -> CArray:
    return x / np.sqrt(_sq(x))[..., None]


def _direction(lam: CArray, beta: CArray) -> CArray:
    """``(sin b cos l, sin b sin l, cos b)`` (..., 3)."""
    return np.stack([np.sin(beta) * np.cos(lam), np.sin(beta) * np.sin(lam), np.cos(beta)], -1)


def _between(t: CArray) -> CArray:
    """Unit directions (B, K, d) at location directions ``t`` (B, N, d) and
    ``2^BISECTIONS - 1`` points between consecutive ones, by repeated bisection of the
    shorter arc."""
    ends = [t[:, :-1], t[:, 1:]]  # the arcs' ends, split in halves BISECTIONS times
    out = [t]
    for _ in range(BISECTIONS):
        mids = [_unit(a + b) for a, b in zip(ends[:-1], ends[1:])]
        out += mids
        ends = [x for pair in zip(ends[:-1], mids) for x in pair] + [ends[-1]]
    return np.concatenate(out, 1)


def _region(points: CArray, region: Any, length: float, centre: Array | None) -> CArray:
    """Scaled ``g`` (B, 4K or K) of points (B, K, 2), solver units, against a region given in
    the user's units (``centre``: the solver's origin in the user's frame, scaled)."""
    p = points * length if centre is None else (points + centre) * length
    if region.box is not None:
        lo, hi = np.asarray(region.box[0], float), np.asarray(region.box[1], float)
        h = float((hi - lo).min()) / 2
        return np.concatenate([(lo - p) / h, (p - hi) / h], -1).reshape(len(p), -1)
    c, r = np.asarray(region.circle.centre, float), float(region.circle.radius)
    return (_sq(p - c) - r * r) / (r * r)


def _range_sq(sq: CArray, lo: float, hi: float) -> CArray:
    return np.concatenate([(lo * lo - sq) / (hi * hi), (sq - hi * hi) / (hi * hi)], -1)


def _range_cos(cos: CArray, lo_deg: float, hi_deg: float) -> CArray:
    lo, hi = np.cos(np.radians(lo_deg)), np.cos(np.radians(hi_deg))
    return np.concatenate([cos - lo, hi - cos], -1)


def _steps(t: CArray, axis: CArray | None = None) -> CArray:
    """Signed turns (B, N - 1) from each unit direction ``t`` (B, N, d) to the next, the
    shorter way: ``2 atan(sin / (1 + cos))`` (analytic; ``sin`` about ``axis`` (B, 3) in 3D)."""
    a, b = t[:, :-1], t[:, 1:]
    if axis is None:
        sin = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    else:
        sin = (np.cross(a, b) * axis[:, None]).sum(-1)
    return 2 * np.arctan(sin / (1 + (a * b).sum(-1)))


def _monotone(steps: CArray) -> CArray:
    """Scaled ``g`` (B, N) of crank turns that all go one way and add up to less than a
    turn: ``-d step_i / pi <= 0`` and ``(d sum steps - 2 pi) / pi <= 0``, with ``d`` the
    sense of their sum (the sense the motion mostly goes)."""
    d = np.where(steps.sum(1).real >= 0, 1.0, -1.0)[:, None]
    forward = d * steps
    return np.concatenate([-forward / np.pi, (forward.sum(1, keepdims=True) - 2 * np.pi) / np.pi], 1)


# -- the terms of each family -------------------------------------------------------------------
def _dyads(P: CArray, nd: int) -> list[CArray]:
    return [P[:, k : k + nd] for k in range(0, P.shape[1], nd)]


def _planar_terms(task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
    nd, L, centre = task.chain.n_dyad, task.length, task.centre
    closed = task.chain.closed
    terms: list[tuple[str, Term]] = []
    origin, R = task.chain.family.poses(task.q)  # (N, 2), (N, 2, 2)

    def crank_at(P: CArray) -> CArray:
        """The crank's unit directions (B, N, 2) from ``O`` to ``A`` at each location's pose."""
        d1 = P[:, :nd]
        at = origin[None] + np.einsum("nij,bj->bni", R, -d1[:, 2:4])
        return _unit(at - d1[:, None, 0:2])

    if "order" in names:
        terms.append(("order", lambda P: _monotone(_steps(crank_at(P)))))
    # Fixed pivots u are world points (the frame's centre applies); moving pivots are -v.
    for name, sign, cols, shift in (("fixed_pivot", 1.0, slice(0, 2), centre),
                                    ("moving_pivot", -1.0, slice(2, 4), None)):
        region = getattr(bounds, name, None) if name in names else None
        if region is None:
            continue

        def pivots(P: CArray, region: Any = region, sign: float = sign, cols: slice = cols,
                   shift: Array | None = shift) -> CArray:
            return _region(np.stack([sign * d[:, cols] for d in _dyads(P, nd)], 1), region, L, shift)

        terms.append((name, pivots))
    if "link_length" in names and getattr(bounds, "link_length", None) is not None:
        lo, hi = bounds.link_length

        def lengths(P: CArray) -> CArray:
            ds = _dyads(P, nd)
            sq = [d[:, 4] ** 2 for d in ds]
            if closed:
                (u1, v1), (u2, v2) = (ds[0][:, 0:2], ds[0][:, 2:4]), (ds[1][:, 0:2], ds[1][:, 2:4])
                sq += [_sq(u2 - u1), _sq(v1 - v2)]
            return _range_sq(np.stack(sq, -1) * L * L, lo, hi)

        terms.append(("link_length", lengths))
    if (closed and "min_transmission_angle_deg" in names
            and getattr(bounds, "min_transmission_angle_deg", None) is not None):
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))

        def transmission(P: CArray) -> CArray:
            d1, d2 = _dyads(P, nd)
            O, A, a = d1[:, None, 0:2], -d1[:, 2:4], d1[:, 4]
            C, B, b = d2[:, None, 0:2], -d2[:, 2:4], d2[:, 4]
            crank = O + np.sqrt(a * a)[:, None, None] * _between(crank_at(P))
            c2, f2 = _sq(A - B)[:, None], (b * b)[:, None]
            cos = (c2 + f2 - _sq(crank - C)) / (2 * np.sqrt(c2) * np.sqrt(f2))
            return cos * cos - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
    return terms


def _axial_terms(task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
    """Spherical and spatial: the axes' directions and the link angles."""
    chain = task.chain
    nd, nf, closed = chain.n_dyad, chain.family.n_frame, chain.closed
    terms: list[tuple[str, Term]] = []
    q = task.q[:, :4]
    R = matrix_from_quaternion(q / np.linalg.norm(q, axis=1, keepdims=True))

    def crank_at(P: CArray) -> tuple[CArray, CArray]:
        """The crank's fixed axis (B, 3) and the unit tangents (B, N, 3) normal to it toward
        its moving axis at each location's pose (spherical: the crank's angle)."""
        s1, w1 = _direction(P[:, 0], P[:, 1]), _direction(P[:, 2], P[:, 3])
        at = np.einsum("nij,bj->bni", R, w1)
        return s1, _unit(at - (at * s1[:, None]).sum(-1)[..., None] * s1[:, None])

    if "order" in names and chain.family.name == "spherical":
        terms.append(("order", lambda P: _monotone(_steps(crank_at(P)[1], crank_at(P)[0]))))
    for name, offset in (("fixed_axis", 0), ("moving_axis", nf)):
        cone = getattr(bounds, name, None) if name in names else None
        if cone is None:
            continue
        axis = np.asarray(cone.axis, float) / np.linalg.norm(cone.axis)
        cos_h = np.cos(np.radians(cone.half_angle_deg))

        def directions(P: CArray, offset: int = offset, axis: Array = axis, cos_h: float = cos_h) -> CArray:
            d = np.stack([_direction(x[:, offset], x[:, offset + 1]) for x in _dyads(P, nd)], 1)
            along = d @ axis
            return cos_h**2 - along * along

        terms.append((name, directions))
    if "twist_deg" in names and getattr(bounds, "twist_deg", None) is not None:
        lo, hi = bounds.twist_deg

        def twists(P: CArray) -> CArray:
            ds = _dyads(P, nd)
            cos = [np.cos(d[:, 2 * nf]) for d in ds]
            if closed:
                s = [_direction(d[:, 0], d[:, 1]) for d in ds]
                w = [_direction(d[:, nf], d[:, nf + 1]) for d in ds]
                cos += [(s[0] * s[1]).sum(-1), (w[0] * w[1]).sum(-1)]
            return _range_cos(np.stack(cos, -1), lo, hi)

        terms.append(("twist_deg", twists))
    if ("min_transmission_angle_deg" in names and closed and chain.family.name == "spherical"
            and getattr(bounds, "min_transmission_angle_deg", None) is not None):
        cos_min = np.cos(np.radians(bounds.min_transmission_angle_deg + TRANSMISSION_MARGIN_DEG))

        def transmission(P: CArray) -> CArray:
            d1, d2 = _dyads(P, nd)
            s1, a1 = _direction(d1[:, 0], d1[:, 1]), d1[:, 4]
            w1, w2 = _direction(d1[:, 2], d1[:, 3]), _direction(d2[:, 2], d2[:, 3])
            s2, a2 = _direction(d2[:, 0], d2[:, 1]), d2[:, 4]
            sin1 = np.sqrt(np.sin(a1) ** 2)[:, None, None]
            crank = np.cos(a1)[:, None, None] * s1[:, None] + sin1 * _between(crank_at(P)[1])
            cos_c = (w1 * w2).sum(-1)[:, None]  # coupler
            cos_f, sin_f = np.cos(a2)[:, None], np.sqrt(np.sin(a2) ** 2)[:, None]  # follower
            cos_d = (crank * s2[:, None]).sum(-1)
            cos = (cos_d - cos_c * cos_f) / (np.sqrt(1 - cos_c * cos_c) * sin_f)
            return cos * cos - cos_min**2

        terms.append(("min_transmission_angle_deg", transmission))
    return terms


# -- the constraints of a task ------------------------------------------------------------------
@dataclass
class Constraints:
    """The bounds of one task as scaled constraint functions ``g(r) <= 0``.

    Attributes
    ----------
    terms : list of (name, function)
        ``function(P)`` maps parameters (B, n), complex, to scaled ``g`` (B, m_term).
    bounds : object
        The request's bounds model (the values a report checks against).
    """

    terms: list[tuple[str, Term]]
    bounds: Any

    def _batch(self, P: CArray) -> list[CArray]:
        out = []
        for _, fn in self.terms:
            g = fn(P)
            out.append(np.where(np.isfinite(g), g, 0.0))  # an undefined sample binds nothing
        return out

    def values(self, params: Array) -> dict[str, Array]:
        """Scaled ``g`` of each bound, by name."""
        P = np.asarray(params, dtype=complex)[None]
        return {name: g[0].real for (name, _), g in zip(self.terms, self._batch(P))}

    def stacked(self, params: Array) -> tuple[Array, Array]:
        """All ``g`` (M,) and their Jacobian (M, n), by one batched complex step."""
        x = np.asarray(params, dtype=float)
        P = x[None] + 1j * STEP * np.eye(x.size)
        G = np.concatenate(self._batch(P), 1)  # (n, M)
        return G[0].real, (G.imag / STEP).T

    def penalty(self, params: Array, weight: float, soft_weight: float | None = None
                ) -> tuple[float, Array]:
        """``P = w sum max(0, g + MARGIN)^2`` and its gradient (n,); the :data:`SOFT`
        terms take ``soft_weight`` instead (default ``weight``)."""
        x = np.asarray(params, dtype=float)
        parts = self._batch(x[None] + 1j * STEP * np.eye(x.size))
        value, grad = 0.0, np.zeros(x.size)
        for (name, _), G in zip(self.terms, parts):
            w = soft_weight if soft_weight is not None and name in SOFT else weight
            v = np.maximum(G[0].real + MARGIN, 0.0)
            value += float(w * v @ v)
            grad += 2 * w * ((G.imag / STEP) @ v)
        return value, grad

    @property
    def hard(self) -> tuple[str, ...]:
        """The bounds proper: those a descent must end within (not the :data:`SOFT` ones)."""
        return tuple(name for name, _ in self.terms if name not in SOFT)

    def outside(self, params: Array, names: tuple[str, ...] | None = None) -> list[str]:
        """The bounds (of ``names``, default all) that ``params`` lies outside."""
        return [name for name, g in self.values(params).items()
                if (names is None or name in names) and g.size and g.max() > TOLERANCE]

    def pull(self, params: Array) -> Array:
        """A start moved inside the bounds where that is cheap: damped Gauss-Newton steps on
        the violations ``max(0, g + 2 MARGIN)`` of the geometric bounds (the transmission
        angle is left to the penalty); the last iterate, whatever it reached."""
        geometric = Constraints([t for t in self.terms if t[0] != "min_transmission_angle_deg"],
                                self.bounds)
        x = np.asarray(params, dtype=float).copy()
        if not geometric.terms:
            return x
        merit = geometric.penalty(x, 1.0)[0]
        damping = None
        for _ in range(PULL_STEPS):
            g, J = geometric.stacked(x)
            if (g + MARGIN <= 0).all():
                break
            # Levenberg-Marquardt on the violations max(0, g + 2 MARGIN): bounds near their
            # edge join with a violation of 0, so that the step does not push them out, and
            # the damping tames nearly dependent bounds (a coupler between two discs).
            near = g + 2 * MARGIN > -PULL_NEAR
            Jn, r = J[near], np.maximum(g[near] + 2 * MARGIN, 0.0)
            H, grad = Jn.T @ Jn, Jn.T @ r
            if damping is None:
                damping = 1e-3 * max(float(np.diag(H).max()), 1e-300)
            for _ in range(30):
                step = np.linalg.solve(H + damping * np.eye(len(H)), -grad)
                trial = geometric.penalty(x + step, 1.0)[0]
                if trial < merit:
                    damping /= 10
                    break
                damping *= 10
            else:
                break
            x, merit = x + step, trial
        return x

    def report(self, params: Array, defects: dict[str, Any] | None) -> dict[str, Any]:
        """``within`` the bounds and the ``violated`` ones of a solution.

        The transmission angle is read off the simulated motion (``defects``), the others
        off the parameters.
        """
        names = tuple(n for n, _ in self.terms if n not in ("min_transmission_angle_deg", "order"))
        violated = self.outside(params, names)
        if any(n == "min_transmission_angle_deg" for n, _ in self.terms):
            mu_min = float(self.bounds.min_transmission_angle_deg)
            mu = (defects or {}).get("transmission_angle_deg")
            if mu is None or mu["min"] < mu_min - 1e-9 or mu["max"] > 180.0 - mu_min + 1e-9:
                violated.append("min_transmission_angle_deg")
        return {"within": not violated, "violated": violated}


def bounds_of(task: Any) -> Any:
    """The request's ``options.bounds`` (None for a task built without them)."""
    return getattr(getattr(getattr(task, "request", None), "options", None), "bounds", None)


def constraints(task: Any) -> Constraints | None:
    """The bounds of a task that apply to its chain, or None when it has none.

    A task whose chain is a part of the request's (a closed chain's dyads fitted alone, a
    4C's spherical indicatrix) takes the bounds its chain has.
    """
    bounds = bounds_of(task)
    if bounds is None:
        return None
    names = BOUND_FIELDS[task.chain.name]
    require = getattr(task.request.options, "require", None) or []
    if task.chain.name == task.request.chain and ({"order", "branch"} & set(require)):
        names = names + ("order",)  # the request's own chain, not its dyads fitted alone
    if task.chain.family.name == "planar":
        terms = _planar_terms(task, bounds, names)
    else:
        terms = _axial_terms(task, bounds, names)
    return Constraints(terms, bounds) if terms else None


def penalised(fun_grad: Callable[[Array], tuple[float, Array]], cons: Constraints, weight: float,
              soft_weight: float | None = None) -> Callable[[Array], tuple[float, Array]]:
    """The outer loop's ``(f + P, grad f + grad P)`` (an infeasible ``f`` stays infinite)."""

    def fg(x: Array) -> tuple[float, Array]:
        f, g = fun_grad(x)
        if not np.isfinite(f):
            return f, g
        p, gp = cons.penalty(x, weight, soft_weight)
        return f + p, g + gp

    return fg


def penalised_metric(cons: Constraints, params: Array, inverse: Array, weight: float,
                     soft_weight: float | None = None) -> Array:
    """The outer loop's initial metric for ``f + P``: the inverse of ``H_f + H_P``, with
    ``H_f = inverse^-1`` (the Gauss-Newton Hessian of ``f``) and the penalty's Gauss-Newton
    Hessian ``H_P = 2 w sum_j J_j^T J_j`` over its active rows (``g_j + MARGIN > 0``).

    Without ``H_P`` a stiff penalty makes the first step far too long in its directions:
    the line search then cannot find a decrease and the descent stops at once.
    """
    x = np.asarray(params, dtype=float)
    parts = cons._batch(x[None] + 1j * STEP * np.eye(x.size))
    H = np.linalg.inv(inverse)
    for (name, _), G in zip(cons.terms, parts):
        w = soft_weight if soft_weight is not None and name in SOFT else weight
        J = (G.imag / STEP).T[G[0].real + MARGIN > 0]
        H = H + 2 * w * J.T @ J
    out = np.linalg.inv(H)
    return out if np.all(np.isfinite(out)) else inverse
