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
  (:func:`solver.synthesis.defects.closed_defects`, ``transmission_angle_deg``).

``options.require`` ``"order"`` (or ``"branch"``) acts inside the optimisation too, for
planar and spherical chains: the crank's turns between consecutive locations (its angles at
the locations' poses, as above) must all go one way and add up to less than a turn,
``-d step_i / pi <= 0`` and ``(d sum_i step_i - 2 pi) / pi <= 0`` with ``d`` the sense of
their sum.  A crank that turns one way through the locations in order meets them in order,
and a rocker that does so passes no dead point between them (a dead point turns the crank
back); the filter on the simulated motion still decides (:func:`solver.synthesis.defects.unmet`).

The penalty is ``P(r) = w sum_j max(0, g_j(r) + MARGIN)^2``: a squared hinge, smooth to
first order, zero well inside, that keeps the design :data:`MARGIN` inside so that a finite
weight lands within the bounds.  Its gradient ``2 w sum_j max(0, g_j + MARGIN) grad g_j``
takes ``grad g`` by complex-step differentiation: every ``g_j`` is written with analytic
operations only (no ``abs``, no branches), so ``Im g(r + i h e_k) / h`` with ``h = 1e-30`` is
``dg/dr_k`` to rounding, with no step-size error; all ``n`` components come from one batched
evaluation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.chains.bound_terms import CArray, Term
from solver.shared import Array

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



# -- complex-safe pieces ------------------------------------------------------------------------


# -- the terms of each family -------------------------------------------------------------------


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
    names = task.chain.bound_fields
    require = getattr(task.request.options, "require", None) or []
    if task.chain.name == task.request.chain and ({"order", "branch"} & set(require)):
        names = names + ("order",)  # the request's own chain, not its dyads fitted alone
    terms = task.chain.family.bound_terms(task, bounds, names)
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
