"""The chain protocol: one geometry family, two chains (an open dyad and a closed 4-bar).

Every chain's constraint manifold is the paper's ``D = g d'(theta^, phi^) h = G+(g) H-(h) d'``
(eqs. 7, 11, 18): a constant matrix ``M = G+(g) H-(h)`` for a design times the displacement
along the dyad ``d' = z(theta^) x(link) z(phi^)``.  A :class:`Family` (planar, spherical,
spatial) supplies the pieces that differ:

- the algebra and the two frames ``g(p_fixed)``, ``h(p_moving)`` with their Jacobians;
- ``d'`` with its joint derivatives to second order and its link derivatives;
- the link constraint of a second dyad: ``e = g2* D h2*`` is of the form ``z x(link) z``
  exactly when ``e^T P_i e = c_i(link)`` for ``i < m``.

From these, :class:`OpenChain` (RR, CC) and :class:`ClosedChain` (4R, 4C) are generic.  A
closed chain eliminates ``phi^`` by its loop closure ``F_i = d'^T K_i d' - c_i = 0`` with
``K_i = M1^T N2^T P_i N2 M1``; the real part is ``A cos(phi) + B sin(phi) + C = 0`` and the
dual part (spatial) is affine in the slide ``c1``.  Its derivatives follow from the implicit
function theorem, so no chain writes a derivative of its own beyond ``d'`` and the frames.

Joint vectors: ``theta^`` and ``phi^`` each have ``m`` components (``m = 1``: an angle;
``m = 2``: an angle and a slide).  An open chain's joints are ``x = (theta^, phi^)``, a closed
chain's are ``theta^``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, Literal, Protocol, TypeVar, overload

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel

from solver import jit as switch
from solver.algebra import Algebra
from solver.chains.bound_terms import Term
from solver.chains.kernels import DyadKernels, WarmUp
from solver.shared import DEAD_POINT_RATE, Array, Nearest

if TYPE_CHECKING:
    from typing import TypeAlias

    from typing_extensions import Unpack  # typing.Unpack is Python 3.11's

    Evaluated: TypeAlias = tuple[Array, NDArray[np.bool_], Unpack[tuple[Array, ...]]]
    """``(D, valid, *derivatives)`` of a chain's ``_evaluate``; :meth:`Manifold.evaluate`
    says how many derivatives each order gives."""


class Family(Protocol):
    """What a geometry (planar, spherical, spatial) provides to its chains."""

    # A family's data are read-only properties here: a family's class attributes satisfy them
    # covariantly (its own location model for ``type[BaseModel]``, a fixed-length tuple of
    # joint names, ``indicatrix = None``), where a plain protocol attribute is invariant.
    @property
    def name(self) -> str: ...
    @property
    def algebra(self) -> Algebra: ...
    @property
    def m(self) -> int:
        """Components of one joint variable: 1 (R) or 2 (C: angle and slide)."""
        ...
    @property
    def n_frame(self) -> int:
        """Parameters of one frame (fixed or moving)."""
        ...
    @property
    def n_link(self) -> int:
        """Parameters of the link between the two joints."""
        ...
    @property
    def link_P(self) -> Array:
        """Shape (m, k, k): the link constraint's quadratic forms."""
        ...
    @property
    def length_params(self) -> NDArray[np.bool_]:
        """Shape (n_dyad,): True where a dyad parameter is a length."""
        ...
    @property
    def indicatrix(self) -> ClosedChain | None:
        """A closed chain whose fit to the rotations seeds ours."""
        ...

    def from_spherical(self, params: Array, q: Array) -> Array | None:
        """Our parameters from the indicatrix's (only where ``indicatrix`` is set)."""
        ...

    def frame_fixed(self, p: Array) -> tuple[Array, Array]:
        """``g`` of shape (k,) and ``dg/dp`` of shape (n_frame, k)."""
        ...

    def frame_moving(self, p: Array) -> tuple[Array, Array]:
        """``h`` of shape (k,) and ``dh/dp`` of shape (n_frame, k)."""
        ...

    def dprime(self, x: Array, link: Array, order: int) -> tuple[Array, ...]:
        """``d'`` at joints ``x`` of shape (..., 2m).

        Returns ``d`` (..., k), and for ``order >= 1`` also ``d_x`` (..., 2m, k) and
        ``d_link`` (..., n_link, k), and for ``order >= 2`` also ``d_xx`` (..., 2m, 2m, k).
        """
        ...

    def link_value(self, link: Array) -> tuple[Array, Array]:
        """``c`` of shape (m,) and ``dc/dlink`` of shape (m, n_link)."""
        ...

    # -- the task and the designs a person reads ----------------------------------------------
    @property
    def location_model(self) -> type[BaseModel]:
        """One desired location, as requests give it."""
        ...
    @property
    def location_formats(self) -> dict[str, Any]:
        """What GET /v1/chains says of the location formats."""
        ...
    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of an open chain's 2m joints (``_deg``: degrees)."""
        ...

    def image_points(self, locations: list[Any], length: float) -> Array:
        """Image points (N, k) of validated locations, translations divided by ``length``."""
        ...

    # -- seeds (solver.synthesis.starts) ------------------------------------------------------
    @property
    def seed_sources(self) -> tuple[str, ...]:
        """The seeded sources the family has: ``"exact"``, ``"algebraic"``."""
        ...

    def seed_dyads(self, source: str, q: Array, locations: list[int]) -> list[Array]:
        """Dyad parameters (n_dyad,) of a seeded source from the task's image points ``q``
        (N, k): for ``"exact"`` the dyads through the five ``locations`` exactly
        (:mod:`solver.chains.rotary.burmester`; a spatial family places their lines by all
        N), for ``"algebraic"`` those of the quadric pencil fitted to ``locations`` (all)."""
        ...

    def auto_length(self, q: Array) -> float:
        """The ``"auto"`` characteristic length of image points (N, k) made with length 1."""
        ...

    def sample_dyad(self, rng: np.random.Generator, q: Array) -> Array:
        """A start (n_dyad,) scaled to the task ``q`` (N, k)."""
        ...

    def origins(self, q: Array) -> Array | None:
        """The moving frame's origins (N, 3 or 2) at image points (N, k); None without
        translations (spherical)."""
        ...

    def world_shift(self, c: Array) -> Array:
        """The image-space element ``T(-c)`` (k,) that moves the world origin to ``c``:
        a location ``q`` becomes ``T(-c) q`` (left product)."""
        ...

    def shift_dyad(self, p_dyad: Array, c: Array) -> Array:
        """Parameters (n_dyad,) of the same dyad with the world origin moved to ``c``."""
        ...

    def design_model(self, closed: bool) -> type[BaseModel]:
        """The pydantic model of an open (dyad) or closed chain's design."""
        ...

    def params_from_design(self, design: Any, closed: bool, length: float) -> tuple[Array, int]:
        """Parameters (scaled by ``1/length``) and branch of a validated design."""
        ...

    def design(self, params: Array, closed: bool, branch: int, length: float) -> dict[str, Any]:
        """The readable design, derived fields included, in the task's units."""
        ...

    # -- motion and pictures (solver.synthesis.motion, solver.plot) ----------------------------
    @property
    def drawing(self) -> str:
        """How solver.plot draws the family: ``"plane"``, ``"sphere"`` or ``"space"``."""
        ...

    def as_rotary(self) -> RotaryFamily | None:
        """The family as a :class:`RotaryFamily` where every joint turns, else None."""
        ...

    def frames(self, D: Array, length: float) -> tuple[Array, Array]:
        """Rotations ``R`` (N, d, d) and translations ``t`` (N, d) of image points ``D``
        (N, k), in the task's units (d = 2 planar, 3 otherwise)."""
        ...

    def locations(self, D: Array, length: float) -> list[dict[str, Any]]:
        """Image points ``D`` (N, k) as locations in the request's format."""
        ...

    def joint_labels(self, closed: bool) -> tuple[list[str], list[tuple[str, str]]]:
        """Names of a chain's joints as drawn and animated, and the links between them."""
        ...

    def joint_points(self, p_dyad: Array, D: Array, frames: tuple[Array, Array], length: float,
                     dyad: int, closed: bool) -> tuple[dict[str, Array], dict[str, Array]]:
        """World places (N, d) of dyad ``dyad``'s joints at image points ``D`` (N, k) whose
        :meth:`frames` are ``frames``, by :meth:`joint_labels`' names, and the joint lines'
        directions (N, 3) where the joints are lines."""
        ...

    def comparable_links(self, links: dict[str, Any]) -> Array | None:
        """A closed chain's design ``links`` as magnitudes (L,) comparable by ratio (a
        degenerate design's longest over shortest), or None where they are not of one kind."""
        ...

    def summary_lines(self, closed: bool, design: dict[str, Any]) -> list[str]:
        """A readable design (:meth:`design`) in a person's words, one fact a line."""
        ...

    # -- bounds (solver.synthesis.bounds) -------------------------------------------------------
    def bound_fields(self, closed: bool) -> tuple[str, ...]:
        """The bounds an open (dyad) or closed chain of the family has."""
        ...

    def bound_terms(self, task: Any, bounds: Any, names: tuple[str, ...]) -> list[tuple[str, Term]]:
        """The smooth terms ``g(P) <= 0`` of the bounds ``names`` that a task's request sets."""
        ...


class RotaryFamily(Family, Protocol):
    """A family whose joints are turns alone (planar, spherical): ``d'`` is eq. (16)'s
    ``(L1 cos(delta), L1 sin(delta), L2 sin(sigma), L2 cos(sigma))`` and a joint is a point
    (a pivot, or an axis's point on the unit sphere)."""

    def link_factors(self, link: Array) -> tuple[float, float, float, float]:
        """``(L1, L2, dL1, dL2)`` of the one link parameter ``link`` (1,)."""
        ...

    def joint_places(self, p_dyad: Array, D: Array) -> tuple[Array, Array]:
        """World places (N, 2 or 3) of a dyad's fixed and moving joint at image points ``D`` (N, k)."""
        ...

    def side(self, a: Array, b: Array) -> Array:
        """Lengths (N,) of the sides from joint places ``a`` to ``b`` (N, 2 or 3): distances
        in the plane, arcs on the sphere."""
        ...

    def corner_cos(self, b: Array, c: Array, d: Array) -> Array:
        """Cosines (N,) of the corner between sides ``b`` and ``c`` opposite side ``d``: the
        law of cosines of the plane, or of the sphere."""
        ...


def vector_text(v: list[float]) -> str:
    """A vector as a person reads it, four digits a component (the families' summary lines)."""
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def frame_matrices(family: Family, p_dyad: Array) -> tuple[Array, Array]:
    """``M = G+(g) H-(h)`` of one dyad and its derivative.

    Parameters
    ----------
    p_dyad : ndarray, shape (2 n_frame + n_link,)
        ``(fixed frame, moving frame, link)``.

    Returns
    -------
    M : ndarray, shape (k, k)
    dM : ndarray, shape (2 n_frame + n_link, k, k)
        Zero for the link parameters, which enter through ``d'`` only.
    """
    alg, nf = family.algebra, family.n_frame
    g, dg = family.frame_fixed(p_dyad[:nf])
    h, dh = family.frame_moving(p_dyad[nf : 2 * nf])
    Gp, Hm = alg.gplus(g), alg.hminus(h)
    dM = np.zeros((p_dyad.size, alg.dim, alg.dim))
    dM[:nf] = alg.gplus(dg) @ Hm
    dM[nf : 2 * nf] = Gp @ alg.hminus(dh)
    return Gp @ Hm, dM


ChainT = TypeVar("ChainT", bound="Chain")

ExactNearest = Callable[["Manifold[OpenChain]", Array], Nearest]
"""``(manifold, q (N, k)) -> Nearest``: an open chain's exact nearest points, with no grid."""


@dataclass
class Manifold(Generic[ChainT]):
    """A chain's constraint manifold for one design: ``D(joints)`` and its derivatives.

    Built by :meth:`Chain.manifold`; the inner problem only calls :meth:`evaluate` and
    :meth:`param_jacobian`.  ``Manifold[ClosedChain]`` is one whose chain is closed.
    """

    chain: ChainT
    params: Array
    branch: int
    cache: dict[str, Any] = field(default_factory=dict)

    @overload
    def evaluate(self, joints: Array, order: Literal[0] = 0,
                 branch: Array | None = None) -> tuple[Array, NDArray[np.bool_]]: ...
    @overload
    def evaluate(self, joints: Array, order: Literal[1],
                 branch: Array | None = None) -> tuple[Array, NDArray[np.bool_], Array]: ...
    @overload
    def evaluate(self, joints: Array, order: Literal[2],
                 branch: Array | None = None) -> tuple[Array, NDArray[np.bool_], Array, Array]: ...
    @overload
    def evaluate(self, joints: Array, order: int, branch: Array | None = None) -> Evaluated: ...

    def evaluate(self, joints: Array, order: int = 0, branch: Array | None = None) -> Evaluated:
        """``D`` at ``joints`` of shape (N, n_joints).

        Returns ``(D, valid)`` for ``order = 0``, ``(D, valid, D_j)`` for 1 and
        ``(D, valid, D_j, D_jj)`` for 2, with shapes (N, k), (N,), (N, nj, k), (N, nj, nj, k).
        ``valid`` is False where a closed chain cannot be assembled (or sits at a dead
        point, where its derivatives do not exist).  ``branch`` (N,) overrides the design's
        branch per row; open chains ignore it.
        """
        return self.chain._evaluate(self, joints, order, branch)

    def param_jacobian(self, joints: Array, branch: Array | None = None) -> Array:
        """``dD/dparams`` at fixed joints, shape (N, n_params, k) (the envelope theorem's)."""
        return self.chain._param_jacobian(self, joints, branch)

    def sqdist_gradient(self, joints: Array, branch: Array | None, r: Array) -> Array:
        """``d|D - s q|^2 / dparams`` (N, n_params) at nearest points ``joints`` with residuals
        ``r = D - s q`` (N, k), by the envelope theorem."""
        return self.chain._sqdist_gradient(self, joints, branch, r)


class Chain:
    """Common shape of the two chain kinds; see :class:`OpenChain` and :class:`ClosedChain`."""

    name: str
    family: Family
    closed: bool
    n_joints: int
    n_params: int

    start_seconds: float
    """A start's compute time, roughly, on one core (the paper's-size task; the mean per
    start of ``python bench/chains_bench.py --starts 32 --quick``): the hint from which the
    worker sizes its chunks (:func:`worker.constants.chunk_size_for`)."""

    metrics: dict[str, Chain]
    """The metrics a request may name (``options.metric``), each with the chain that computes
    the objective in it: ``{"image": self}`` (the paper's) unless the registry
    (:mod:`solver.chains`) adds others, so that a chain has only the metrics it opts into."""

    def __init__(self, name: str, family: Family, start_seconds: float) -> None:
        self.name = name
        self.family = family
        self.start_seconds = start_seconds
        self.n_dyad = 2 * family.n_frame + family.n_link
        self.metrics = {"image": self}

    @property
    def parts(self) -> tuple[tuple[Family, slice], ...]:
        """Each dyad's family and its slice of the parameters: one for an open chain; a
        closed chain's driving and driven dyads, which a slider four-bar takes from two
        families (:mod:`solver.chains.slider`)."""
        return ((self.family, slice(0, self.n_dyad)),)

    @property
    def length_mask(self) -> NDArray[np.bool_]:
        """Shape (n_params,): True where a parameter is a length (each dyad's ``length_params``)."""
        return np.concatenate([fam.length_params for fam, _ in self.parts])

    def shift(self, params: Array, c: Array) -> Array:
        """Parameters (n_params,) of the same design with the world origin moved to ``c``
        (each dyad's :meth:`Family.shift_dyad`)."""
        p = np.asarray(params, dtype=float)
        return np.concatenate([fam.shift_dyad(p[part], c) for fam, part in self.parts])

    @property
    def slides(self) -> NDArray[np.bool_]:
        """Boolean mask over the joints: True for translations (``D`` is affine in them)."""
        per = np.array([False, True][: self.family.m])
        return np.tile(per, self.n_joints // self.family.m)

    @property
    def angles(self) -> NDArray[np.bool_]:
        return ~self.slides

    @property
    def warm_up(self) -> tuple[WarmUp, ...]:
        """The chain's compiled kernels with tiny arguments (:mod:`solver.warmup`)."""
        raise NotImplementedError

    @property
    def bound_fields(self) -> tuple[str, ...]:
        """The bounds a request may set on this chain (:mod:`solver.synthesis.bounds`)."""
        return self.family.bound_fields(self.closed)

    def manifold(self: ChainT, params: Array, branch: int = 1) -> Manifold[ChainT]:
        return Manifold(self, np.asarray(params, dtype=float), branch)

    def _evaluate(self, man: Manifold[Any], joints: Array, order: int,
                  branch: Array | None) -> Evaluated:
        raise NotImplementedError

    def _param_jacobian(self, man: Manifold[Any], joints: Array, branch: Array | None) -> Array:
        raise NotImplementedError

    def _sqdist_gradient(self, man: Manifold[Any], joints: Array, branch: Array | None, r: Array) -> Array:
        return 2 * np.einsum("nk,npk->np", r, self._param_jacobian(man, joints, branch))


class OpenChain(Chain):
    """An RR or CC dyad: ``D = M d'(theta^, phi^)``, ``2m`` joints, one dyad of parameters."""

    closed = False

    def __init__(self, name: str, family: Family, start_seconds: float, exact: ExactNearest | None = None,
                 kernels: DyadKernels | None = None) -> None:
        super().__init__(name, family, start_seconds)
        self.n_joints = 2 * family.m
        self.n_params = self.n_dyad
        self.exact = exact  # the exact nearest points, in numpy, where a closed form exists
        self.kernels = kernels if kernels is not None else DyadKernels()

    @property
    def warm_up(self) -> tuple[WarmUp, ...]:
        return self.kernels.warm_up

    def matrices(self, man: Manifold[OpenChain]) -> tuple[Array, Array]:
        """``M = G+(g) H-(h)`` (k, k) and ``dM`` (n_params, k, k) of the design, cached."""
        if "M" not in man.cache:
            man.cache["M"], man.cache["dM"] = frame_matrices(self.family, man.params)
        return man.cache["M"], man.cache["dM"]

    def _evaluate(self, man: Manifold[OpenChain], joints: Array, order: int,
                  branch: Array | None) -> Evaluated:
        M, _ = self.matrices(man)
        link = man.params[self.n_dyad - self.family.n_link :]  # empty where n_link = 0 (sliders)
        parts = self.family.dprime(joints, link, order)
        D = parts[0] @ M.T
        valid = np.ones(D.shape[0], dtype=bool)
        if order == 0:
            return D, valid
        if order == 1:
            return D, valid, parts[1] @ M.T
        return D, valid, parts[1] @ M.T, parts[3] @ M.T

    def _param_jacobian(self, man: Manifold[OpenChain], joints: Array, branch: Array | None) -> Array:
        M, dM = self.matrices(man)
        fam = self.family
        first = self.n_dyad - fam.n_link
        d, _, d_link = fam.dprime(joints, man.params[first:], 1)[:3]
        J = np.einsum("pij,nj->npi", dM, d)
        J[:, first:] = d_link @ M.T
        return J


class ClosedChain(Chain):
    """A 4R or 4C closed chain: two dyads on one moving body, ``phi^`` from the loop closure.

    Parameters are ``(dyad 1, dyad 2)``; dyad 1 is the driving dyad whose ``theta^`` is the
    joint variable.  ``branch`` (+1 or -1) is the sign in ``phi = atan2(B, A) +/- acos(-C/rho)``.
    """

    closed = True
    drivings: tuple[str, ...] = ("O", "C")
    """The inputs the chain can be driven from (:meth:`driven`): ``"O"`` the crank at dyad 1's
    fixed joint (the parameterisation's), ``"C"`` at dyad 2's.  A chain whose two dyads are
    of different kinds (a slider four-bar) overrides both, naming its own inputs."""

    input_slide: bool = False
    """Whether the crank joint (dyad 1's ``theta``) is a slide, not a turn (a PRRP's): its
    circuits are then intervals of a line, not arcs of a circle (:meth:`circuit_arcs`,
    :meth:`loops`, :meth:`input_samples`), with no modulo."""

    def __init__(self, name: str, family: Family, dyad: OpenChain, start_seconds: float,
                 kernels: LoopKernels | None = None, dyad2: OpenChain | None = None) -> None:
        super().__init__(name, family, start_seconds)
        self.dyad = dyad  # the open chain of the driving dyad (and of the driven one, by default)
        self.dyad2 = dyad if dyad2 is None else dyad2  # the open chain of dyad 2: a slider four-bar's is another
        self.n_joints = family.m
        self.n_params = self.n_dyad + self.dyad2.n_dyad
        self.kernels = kernels
        # Drivings read off the crank's circuits as another joint's value (input_values), by
        # name, with their kind: none here ("C" swaps the dyads); a slider four-bar's.
        self.inputs: dict[str, Literal["slide", "angle"]] = {}

    @property
    def parts(self) -> tuple[tuple[Family, slice], ...]:
        return ((self.dyad.family, slice(0, self.n_dyad)),
                (self.dyad2.family, slice(self.n_dyad, self.n_params)))

    def input_values(self, man: Manifold[ClosedChain], joints: Array, branch: Array,
                     driving: str) -> Array:
        """The input ``driving`` (one of :attr:`inputs`) at crank joints (S, m) on ``branch``
        (S,): a slide (image units) or an angle (radians); NaN where the loop does not close."""
        raise ValueError(f"{self.name} has no input {driving!r} beside its crank")

    def motion_report(self, man: Manifold[ClosedChain], joints: Array, length: float,
                      driving: str = "O", branch: Array | None = None) -> dict[str, Any]:
        """What a chain adds to its defects report over the motion used, crank joints (S, m)
        on ``branch`` (S,) driven from ``driving``
        (:func:`solver.synthesis.defects.closed_defects`): nothing here; a slider four-bar's
        transmission angle and stroke."""
        return {}

    def driven(self, man: Manifold[ClosedChain], driving: str) -> Manifold[ClosedChain]:
        """The same linkage driven from ``driving`` (one of :attr:`drivings`).

        The loop closure puts both dyads on one body, so the manifold of ``(dyad 2, dyad 1)``
        is the same set of poses as that of ``(dyad 1, dyad 2)``: the swapped parameters
        are the linkage with the crank at dyad 2's fixed joint.
        """
        if driving == "O":
            return man
        if driving == "C":
            nd = self.n_dyad
            return self.manifold(np.concatenate([man.params[nd:], man.params[:nd]]), man.branch)
        raise ValueError(f"{self.name} has no driving {driving!r} (it has {', '.join(self.drivings)})")

    def compiled(self) -> LoopKernels | None:
        """The chain's compiled kernels, or None where it has none or they are off
        (:func:`solver.jit.on`)."""
        return self.kernels if switch.on() else None

    @property
    def warm_up(self) -> tuple[WarmUp, ...]:
        return self.kernels.warm_up if self.kernels is not None else ()

    def matrices(self, man: Manifold[ClosedChain]) -> dict[str, Any]:
        c = man.cache
        if "M1" in c:
            return c
        alg, nd = self.family.algebra, self.n_dyad
        fam2, nd2 = self.dyad2.family, self.dyad2.n_dyad
        p1, p2 = man.params[:nd], man.params[nd:]
        c["M1"], c["dM1"] = frame_matrices(self.dyad.family, p1)
        nf = fam2.n_frame
        g2, dg2 = fam2.frame_fixed(p2[:nf])
        h2, dh2 = fam2.frame_moving(p2[nf : 2 * nf])
        # N2 maps D to e = g2* D h2*, which must be of the form of dyad 2's d'.
        G2, H2 = alg.gplus(alg.conj(g2)), alg.hminus(alg.conj(h2))
        c["N2"] = G2 @ H2
        dN2 = np.zeros((nd2, alg.dim, alg.dim))
        dN2[:nf] = alg.gplus(alg.conj(dg2)) @ H2
        dN2[nf : 2 * nf] = G2 @ alg.hminus(alg.conj(dh2))
        c["dN2"] = dN2
        c["Q"] = np.einsum("ji,ejk,kl->eil", c["N2"], fam2.link_P, c["N2"])  # N2^T P N2
        c["K"] = np.einsum("ji,ejk,kl->eil", c["M1"], c["Q"], c["M1"])  # M1^T Q M1
        c["c"], c["dc"] = fam2.link_value(p2[nd2 - fam2.n_link :])
        return c

    def _closure_residual(self, man: Manifold[ClosedChain], x: Array) -> Array:
        """``F_i(x) = d'^T K_i d' - c_i`` at open-chain joints x of shape (..., 2m)."""
        c = self.matrices(man)
        d = self.family.dprime(x, man.params[self.n_dyad - self.family.n_link : self.n_dyad], 0)[0]
        return np.einsum("...i,eij,...j->...e", d, c["K"], d) - c["c"]

    def _closure_abc(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array, Array]:
        """``A, B, C`` (N,) of the real closure ``A cos(phi) + B sin(phi) + C`` at the crank
        joints of ``x`` (N, 2m); three values of phi fix them."""
        m, N = self.family.m, x.shape[0]
        kernels = self.compiled()
        done = kernels.closure_abc(man, x) if kernels is not None else None
        if done is not None:  # the same numbers, compiled
            return done
        xs = np.tile(x, (3, 1))
        xs[:, m] = np.repeat([0.0, np.pi / 2, np.pi], N)
        f0, f90, f180 = self._closure_residual(man, xs)[:, 0].reshape(3, N)
        C = (f0 + f180) / 2
        return (f0 - f180) / 2, f90 - C, C

    def circuit_arcs(self, man: Manifold[ClosedChain]) -> tuple[Array, NDArray[np.bool_]]:
        """Where the crank can turn: the ends of its arcs and which arcs assemble.

        The loop closes where ``disc = A^2 + B^2 - C^2 >= 0``.  ``A, B, C`` are trigonometric
        polynomials of degree 1 in the crank angle (``d'`` is bilinear in the half-angle
        pairs of both joints), so ``disc`` has degree 2: its five Fourier coefficients come
        exactly from eight samples, and its roots are those of
        ``z^2 disc = sum_k c_k z^(k+2)`` on the unit circle.  Exact, where a grid would
        miss an arc's gap narrower than its cells.

        Returns
        -------
        ends : ndarray, shape (r,)
            Sorted crank angles in ``[0, 2 pi)`` where ``disc`` changes sign (r = 0: the
            crank turns fully, or never assembles).
        assembles : ndarray of bool, shape (max(r, 1),)
            Whether arc ``i`` (from ``ends[i - 1]`` to ``ends[i]``, arc 0 wrapping round)
            assembles.  A slide input (:attr:`input_slide`) has intervals instead
            (:meth:`_slide_intervals`): ``ends`` are sorted slides (no modulo), and
            ``assembles`` has ``r + 1`` entries, interval 0 from ``-inf`` and ``r`` to ``inf``.
        """
        if "arcs" in man.cache:
            return man.cache["arcs"]
        if self.input_slide:
            man.cache["arcs"] = self._slide_intervals(man)
            return man.cache["arcs"]
        m = self.family.m
        kernels = self.compiled()
        done = kernels.circuit_arcs(man) if kernels is not None else None
        if done is not None:  # the same numbers, compiled
            man.cache["arcs"] = done
            return done

        def disc(theta: Array) -> Array:
            x = np.zeros((theta.size, 2 * m))
            x[:, 0] = theta
            A, B, C = self._closure_abc(man, x)
            return A**2 + B**2 - C**2

        c = np.fft.fft(disc(2 * np.pi * np.arange(8) / 8)) / 8
        coeffs = np.array([c[2], c[1], c[0], c[7], c[6]])  # z^4 .. z^0
        scale = np.abs(coeffs).max()
        roots = np.roots(coeffs) if scale > 0 else np.zeros(0)
        on_circle = roots[np.abs(np.abs(roots) - 1) < 1e-6]
        ends = np.unique(np.round(np.sort(np.angle(on_circle) % (2 * np.pi)), 12))
        mids = (np.r_[ends[-1] - 2 * np.pi, ends[:-1]] + ends) / 2 if ends.size else np.zeros(1)
        assembles = disc(mids) > 0
        man.cache["arcs"] = (ends, assembles)
        return ends, assembles

    def _slide_intervals(self, man: Manifold[ClosedChain]) -> tuple[Array, NDArray[np.bool_]]:
        """:meth:`circuit_arcs` of a slide input: the intervals of the slide ``s`` where the
        loop closes.

        ``d'`` is affine in the slide and the driven dyad's quadric has no product of two
        translation components (``link_P`` pairs a translation with a rotation, and ``G+``,
        ``H-`` of planar quaternions keep the rotation part free of translations), so
        ``A, B, C`` are affine in ``s`` and ``disc = A^2 + B^2 - C^2`` is a quadratic in
        ``s``, exact from the values at ``s = 0`` and ``s = 1``.  For a PRRP ``A`` and ``B``
        are constant and ``C`` affine: ``disc < 0`` far along the slide unless the two
        slides are parallel, so its circuit is one bounded interval (or none, or the whole
        line when parallel).

        Returns
        -------
        ends : ndarray, shape (r,)
            Sorted slides where ``disc`` changes sign, r <= 2.
        assembles : ndarray of bool, shape (r + 1,)
            Whether interval ``i`` (from ``ends[i - 1]``, or ``-inf``, to ``ends[i]``, or
            ``inf``) assembles.
        """
        x = np.zeros((2, 2 * self.family.m))
        x[1, 0] = 1.0
        A, B, C = self._closure_abc(man, x)
        a1, b1, c1 = A[1] - A[0], B[1] - B[0], C[1] - C[0]
        q2 = a1**2 + b1**2 - c1**2
        q1 = 2 * (A[0] * a1 + B[0] * b1 - C[0] * c1)
        q0 = A[0] ** 2 + B[0] ** 2 - C[0] ** 2
        scale = max(float(A[0] ** 2 + B[0] ** 2 + C[0] ** 2 + a1**2 + b1**2 + c1**2), 1e-300)
        if abs(q2) > 1e-13 * scale:
            disc = q1 * q1 - 4 * q2 * q0
            if disc > 0:
                # The root of larger magnitude first, the other from the product (no cancellation).
                big = -(q1 + np.copysign(np.sqrt(disc), q1)) / 2
                ends = np.sort(np.array([big / q2, q0 / big if big != 0 else 0.0]))
            else:
                ends = np.zeros(0)
        elif abs(q1) > 1e-13 * scale:
            ends = np.array([-q0 / q1])
        else:
            ends = np.zeros(0)
        mids = np.r_[ends[:1] - 1.0, (ends[1:] + ends[:-1]) / 2, ends[-1:] + 1.0] if ends.size else np.zeros(1)
        values = q0 + mids * (q1 + mids * q2)
        return ends, values > 0

    def input_window(self, man: Manifold[ClosedChain]) -> float:
        """Half the window (image units) in which an unbounded slide input is sampled: four
        times the design's largest length, at least 4 (the solver's frame puts the task
        within about 1 of the origin)."""
        mask = self.length_mask
        return 4.0 * max(1.0, float(np.abs(man.params[mask]).max()) if mask.any() else 1.0)

    def input_samples(self, man: Manifold[ClosedChain], n: int) -> tuple[Array, float]:
        """``n`` inputs (n,) spread over the design's circuits, and the span they cover.

        An angle input: the crank circle, span ``2 pi`` (the same for every design).  A
        slide input: the assembled intervals (an unbounded one in :meth:`input_window`),
        each sampled at Chebyshev points ``lo + w (1 - cos(pi (j + 1/2) / n_i)) / 2``, which
        crowd where the closure's rate is infinite (the dead points at its ends), ``n_i``
        in proportion to its width; span the intervals' total width.  No interval: zeros,
        where the loop never closes.
        """
        if not self.input_slide:
            return np.linspace(0.0, 2 * np.pi, n, endpoint=False), 2 * np.pi
        intervals = [(loop.lo, loop.width) for loop in self.loops(man) if loop.branch is None or loop.branch > 0]
        if not intervals:
            return np.zeros(n), 1.0
        widths = np.array([w for _, w in intervals])
        counts = np.maximum(1, np.floor(n * widths / widths.sum()).astype(int))
        counts[np.argmax(widths)] += n - counts.sum()
        out = [lo + w * (1 - np.cos(np.pi * (np.arange(c) + 0.5) / c)) / 2
               for (lo, w), c in zip(intervals, counts) if c > 0]
        return np.concatenate(out)[:n], float(widths.sum())

    def arc_of(self, man: Manifold[ClosedChain], theta: Array) -> Array:
        """The arc (:meth:`circuit_arcs`) of each crank angle ``theta`` (N,), -1 where the
        chain does not assemble there."""
        ends, assembles = self.circuit_arcs(man)
        if self.input_slide:  # intervals of a line: no modulo
            arc = np.searchsorted(ends, theta)
        else:
            arc = np.searchsorted(ends, theta % (2 * np.pi)) % max(ends.size, 1)
        return np.where(assembles[arc], arc, -1)

    def loops(self, man: Manifold[ClosedChain]) -> list[Loop]:
        """The design's assembly circuits as closed loops of one coordinate ``s``.

        Where the crank turns fully round, each branch is a circuit of its own (two loops,
        no dead points).  Otherwise each assembled arc of :meth:`circuit_arcs` is one
        circuit, traced out on branch +1 and back on branch -1; the two meet at the arc's
        ends, the crank's dead points.  Empty when the chain never assembles.
        """
        if "loops" in man.cache:
            return man.cache["loops"]
        ends, assembles = self.circuit_arcs(man)
        out: list[Loop] = []
        if self.input_slide:
            out = self._slide_loops(man, ends, assembles)
        elif ends.size == 0:
            if assembles[0]:
                out = [Loop(0, 0.0, 2 * np.pi, 1.0), Loop(1, 0.0, 2 * np.pi, -1.0)]
        else:
            for i in np.flatnonzero(assembles):
                lo = ends[i - 1] - (2 * np.pi if i == 0 else 0.0)
                width = ends[i] - lo if ends.size > 1 else 2 * np.pi
                out.append(Loop(len(out), float(lo), float(width), None))
        man.cache["loops"] = out
        return out

    def _slide_loops(self, man: Manifold[ClosedChain], ends: Array, assembles: NDArray[np.bool_]) -> list[Loop]:
        """:meth:`loops` of a slide input: a bounded interval is one rocking loop between
        its dead points; an unbounded one is a line on each branch (the branches never
        meet), sampled over :meth:`input_window` about the interval's finite end (or 0)."""
        out: list[Loop] = []
        bounds = np.r_[-np.inf, ends, np.inf]
        window = self.input_window(man)
        for i in np.flatnonzero(assembles):
            lo, hi = float(bounds[i]), float(bounds[i + 1])
            if np.isfinite(lo) and np.isfinite(hi):
                out.append(Loop(len(out), lo, hi - lo, None))
                continue
            # A half-bounded interval's end is a dead point that joins its two branches;
            # its lines are kept apart here, a simplification no PRRP meets (module docstring).
            start, span = ((lo, window) if np.isfinite(lo) else (hi - window, window) if np.isfinite(hi)
                           else (-window, 2 * window))
            for b in (1.0, -1.0):
                out.append(Loop(len(out), float(start), float(span), b, bounded=False))
        return out

    def loop_of(self, man: Manifold[ClosedChain], theta: Array, branch: Array,
                tol: float = 1e-7) -> tuple[NDArray[np.int_], Array]:
        """The loop (:meth:`loops`) and loop coordinate of crank angles ``theta`` (N,) on
        ``branch`` (N,); label -1 where no loop holds the point (not even within ``tol``
        radians of an arc's end, where rounding may leave a nearest point at a dead point)."""
        label = np.full(len(theta), -1)
        s = np.zeros(len(theta))
        for loop in self.loops(man):
            if loop.branch is not None:
                on = branch == loop.branch
                rel = theta - loop.lo if self.input_slide else (theta - loop.lo) % (2 * np.pi)
            else:
                rel = theta - loop.lo if self.input_slide else (theta - loop.lo) % (2 * np.pi)
                past = rel - loop.width  # how far beyond the upper end, where positive
                # how far below the lower end
                before = -rel if self.input_slide else 2 * np.pi - rel
                inside = (rel >= 0) & (rel <= loop.width)
                on = inside | (np.minimum(past, before) <= tol)
                rel = np.where(inside, rel, np.where(past <= before, loop.width, 0.0))
            take = on & (label < 0)
            label[take] = loop.label
            s[take] = loop.coordinate(rel[take], branch[take])
        return label, s

    def open_joints(
        self, man: Manifold[ClosedChain], theta: Array, branch: Array | None = None
    ) -> tuple[Array, NDArray[np.bool_]]:
        """Solve the loop closure: ``x = (theta^, phi^)`` of shape (N, 2m) and ``valid`` (N,).

        ``branch`` (N,) gives each row's sign of the arccos; default the design's.
        """
        sign = man.branch if branch is None else branch
        m = self.family.m
        N = theta.shape[0]
        x = np.zeros((N, 2 * m))
        x[:, :m] = theta
        A, B, C = self._closure_abc(man, x)
        rho = np.hypot(A, B)
        ratio = -C / np.where(rho > 1e-300, rho, 1e-300)
        valid = (np.abs(ratio) <= 1.0) & (rho > 1e-14)
        x[:, m] = np.arctan2(B, A) + sign * np.arccos(np.clip(ratio, -1.0, 1.0))
        if m == 2:
            # The dual closure is affine in the slide c1: one exact linear solve.
            fam = self.family
            link1 = man.params[self.n_dyad - fam.n_link : self.n_dyad]
            d, d_x = fam.dprime(x, link1, 1)[:2]
            K = self.matrices(man)["K"][1]
            F1 = np.einsum("ni,ij,nj->n", d, K, d) - self.matrices(man)["c"][1]
            slope = 2 * np.einsum("ni,ij,nj->n", d, K, d_x[:, 3])
            # By transference the slope in c1 is the real closure's slope in phi, which
            # vanishes at dead points and where the loop does not close: no slide there.
            solvable = np.abs(slope) > 1e-10 * np.maximum(rho, 1e-300)
            valid &= solvable
            x[:, 3] = np.where(solvable, -F1 / np.where(solvable, slope, 1.0), 0.0)
        return x, valid

    def _closure_partials(self, man: Manifold[ClosedChain], x: Array, order: int) -> dict[str, Array]:
        """Open-chain ``d'`` and the closure's partials at the solved joints ``x``."""
        fam = self.family
        nd = self.n_dyad
        link1 = man.params[nd - fam.n_link : nd]
        parts = fam.dprime(x, link1, max(order, 1))
        d, d_x, d_link = parts[:3]
        K = self.matrices(man)["K"]
        Kd = np.einsum("eij,nj->nei", K, d)  # (N, m, k)
        out = {"d": d, "d_x": d_x, "d_link": d_link, "Kd": Kd}
        out["F"] = np.einsum("nei,ni->ne", Kd, d) - self.matrices(man)["c"]  # (N, m)
        out["F_x"] = 2 * np.einsum("nei,nai->nea", Kd, d_x)  # (N, m, 2m)
        if order >= 2:
            d_xx = parts[3]
            out["d_xx"] = d_xx
            out["F_xx"] = 2 * (
                np.einsum("nai,eij,nbj->neab", d_x, K, d_x)
                + np.einsum("nei,nabi->neab", Kd, d_xx)
            )
        return out

    # -- the circuit as a curve in the open chain's joints ------------------------------------
    def on_circuit(self, man: Manifold[ClosedChain], x: Array) -> dict[str, Array]:
        """The motion and the closure at open-chain joints ``x`` (N, 2m), to second order.

        A circuit is the curve (surface for 4C) ``F(x) = 0`` in the open joints; unlike the
        crank parameterisation it is smooth through the crank's dead points, where
        ``dphi/dtheta`` is infinite.

        Returns
        -------
        dict
            ``D`` (N, k), ``D_x`` (N, 2m, k), ``D_xx`` (N, 2m, 2m, k) of the driving dyad,
            and ``F`` (N, m), ``F_x`` (N, m, 2m), ``F_xx`` (N, m, 2m, 2m) of the closure.
        """
        M1 = self.matrices(man)["M1"]
        P = self._closure_partials(man, x, 2)
        return {"D": P["d"] @ M1.T, "D_x": P["d_x"] @ M1.T, "D_xx": P["d_xx"] @ M1.T,
                "F": P["F"], "F_x": P["F_x"], "F_xx": P["F_xx"]}

    def closure_scale(self, man: Manifold[ClosedChain], d: Array) -> Array:
        """The magnitude (N, m) of the terms that cancel in ``F = d'^T K d' - c`` at ``d'``
        (N, k), ``|d'|^T |K| |d'| + |c|``: the scale of ``F``'s rounding, which grows with
        the square of the design's size."""
        c = self.matrices(man)
        return np.einsum("ni,eij,nj->ne", np.abs(d), np.abs(c["K"]), np.abs(d)) + np.abs(c["c"])

    def project(self, man: Manifold[ClosedChain], x: Array, steps: int = 4) -> tuple[Array, NDArray[np.bool_]]:
        """Open joints (N, 2m) moved onto the circuit by minimum-norm Newton steps
        ``x <- x - F_x^T (F_x F_x^T)^-1 F``; and whether each row closed, ``|F|`` below
        ``1e-13`` of :meth:`closure_scale`."""
        m = self.family.m
        x = x.copy()
        rows = np.arange(len(x))
        for _ in range(steps):
            P = self._closure_partials(man, x[rows], 1)
            F, F_x = P["F"], P["F_x"]
            open_ = ~np.all(np.abs(F) < 1e-14 * self.closure_scale(man, P["d"]), axis=1)
            rows, F, F_x = rows[open_], F[open_], F_x[open_]
            if rows.size == 0:
                break
            G = F_x @ F_x.transpose(0, 2, 1) + 1e-300 * np.eye(m)
            x[rows] -= np.einsum("nea,ne->na", F_x, np.linalg.solve(G, F[..., None])[..., 0])
        P = self._closure_partials(man, x, 1)
        closes = np.all(np.abs(P["F"]) < 1e-13 * self.closure_scale(man, P["d"]), axis=1)
        return x, closes & np.all(np.isfinite(x), axis=1)

    def closed_joints(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array]:
        """The crank joints (N, m) and the branch (N,) of open joints ``x`` on the circuit."""
        m = self.family.m
        theta = x[:, :m].copy()
        plus, _ = self.open_joints(man, theta, np.ones(len(x)))
        minus, _ = self.open_joints(man, theta, -np.ones(len(x)))

        def gap(y: Array) -> Array:
            return np.abs(np.angle(np.exp(1j * (y[:, m] - x[:, m]))))

        return theta, np.where(gap(plus) <= gap(minus), 1.0, -1.0)

    def _evaluate(self, man: Manifold[ClosedChain], joints: Array, order: int,
                  branch: Array | None) -> Evaluated:
        m = self.family.m
        M1 = self.matrices(man)["M1"]
        x, valid = self.open_joints(man, joints, branch)
        if order == 0:
            d = self.family.dprime(x, man.params[self.n_dyad - self.family.n_link : self.n_dyad], 0)[0]
            return d @ M1.T, valid
        P = self._closure_partials(man, x, order)
        F_theta, F_phi = P["F_x"][..., :m], P["F_x"][..., m:]
        with np.errstate(all="ignore"):  # dead points: dphi/dtheta is infinite there
            F_phi = _regularised(np.where(valid[:, None, None], F_phi, np.eye(m)))
            phi_theta = -np.linalg.solve(F_phi, F_theta)  # (N, m, m)
            X = np.concatenate([np.broadcast_to(np.eye(m), phi_theta.shape), phi_theta], axis=1)
            D = P["d"] @ M1.T
            D_j = np.einsum("nja,nji->nai", X, P["d_x"]) @ M1.T
            out = [D_j]
            if order >= 2:
                T = np.einsum("nejk,nja,nkb->neab", P["F_xx"], X, X)
                phi_tt = -np.linalg.solve(F_phi, T.reshape(T.shape[0], m, m * m)).reshape(T.shape)
                d_tt = np.einsum("njki,nja,nkb->nabi", P["d_xx"], X, X) + np.einsum(
                    "nci,ncab->nabi", P["d_x"][:, m:], phi_tt
                )
                out.append(d_tt @ M1.T)
        finite = np.all([np.isfinite(a).reshape(len(D), -1).all(1) for a in out], axis=0)
        valid = valid & finite & (np.abs(phi_theta).reshape(len(D), -1).max(1) < DEAD_POINT_RATE)
        return (D, valid, *(np.where(valid.reshape((-1,) + (1,) * (a.ndim - 1)), a, 0.0) for a in out))

    def _param_partials(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array, dict[str, Array]]:
        """``dD/dp`` (N, n_params, k) and ``dF/dp`` (N, m, n_params) at fixed open joints
        ``x`` (N, 2m), and ``d'``'s joint derivatives ``D_x`` (N, 2m, k)."""
        fam, m, nd = self.family, self.family.m, self.n_dyad
        c = self.matrices(man)
        P = self._closure_partials(man, x, 1)
        M1, N2 = c["M1"], c["N2"]
        d = P["d"]
        D = d @ M1.T
        N = d.shape[0]
        # dD/dp at fixed open-chain joints: dyad 1 only.
        D_p = np.zeros((N, self.n_params, fam.algebra.dim))
        D_p[:, :nd] = np.einsum("pij,nj->npi", c["dM1"], d)
        D_p[:, nd - fam.n_link : nd] = P["d_link"] @ M1.T
        # dF/dp at fixed open-chain joints; Q is symmetric, so d(D^T Q D) = 2 D^T Q dD.
        QD = np.einsum("eij,nj->nei", c["Q"], D)
        F_p = np.zeros((N, m, self.n_params))
        F_p[..., :nd] = 2 * np.einsum("nei,npi->nep", QD, D_p[:, :nd])
        e = D @ N2.T
        fam2 = self.dyad2.family
        Pe = np.einsum("eij,nj->nei", fam2.link_P, e)
        de = np.einsum("pij,nj->npi", c["dN2"], D)
        F_p[..., nd:] = 2 * np.einsum("nei,npi->nep", Pe, de)
        F_p[..., self.n_params - fam2.n_link :] = -c["dc"]
        return D_p, F_p, P

    def _param_jacobian(self, man: Manifold[ClosedChain], joints: Array, branch: Array | None) -> Array:
        m = self.family.m
        x, closes = self.open_joints(man, joints, branch)
        D_p, F_p, P = self._param_partials(man, x)
        F_phi = _regularised(np.where(closes[:, None, None], P["F_x"][..., m:], np.eye(m)))
        with np.errstate(all="ignore"):
            phi_p = -np.linalg.solve(F_phi, F_p)  # (N, m, n_params)
        D_phi = P["d_x"][:, m:] @ self.matrices(man)["M1"].T  # (N, m, k)
        return D_p + np.einsum("ncp,nci->npi", phi_p, D_phi)

    def _sqdist_gradient(self, man: Manifold[ClosedChain], joints: Array, branch: Array | None, r: Array) -> Array:
        """Lagrange's form of the envelope theorem, smooth through dead points: at a nearest
        point on the circuit ``2 D_x r = F_x^T lam``, and
        ``d|D - q|^2/dp = 2 r^T dD/dp - lam^T dF/dp`` at fixed open joints."""
        kernels = self.compiled()
        rows = man.branch * np.ones(len(joints)) if branch is None else branch
        done = kernels.sqdist_gradient(man, joints, rows, r) if kernels is not None else None
        if done is not None:  # the same terms, compiled
            return done
        m = self.family.m
        x, _ = self.open_joints(man, joints, branch)
        D_p, F_p, P = self._param_partials(man, x)
        g = 2 * np.einsum("nak,nk->na", P["d_x"] @ self.matrices(man)["M1"].T, r)
        F_x = P["F_x"]
        G = F_x @ F_x.transpose(0, 2, 1) + 1e-300 * np.eye(m)
        lam = np.linalg.solve(G, np.einsum("nea,na->ne", F_x, g)[..., None])[..., 0]
        return 2 * np.einsum("nk,npk->np", r, D_p) - np.einsum("ne,nep->np", lam, F_p)


@dataclass
class Loop:
    """One assembly circuit of a closed chain as a closed loop of coordinate ``s``.

    ``s`` is measured in the input (crank angle, or a slide's length where the chain's
    :attr:`ClosedChain.input_slide`): a full-rotation loop (``branch`` set) has
    ``s = theta - lo`` on its branch, period ``2 pi``, no dead point; a rocking loop
    (``branch`` None) runs out from ``lo`` to ``lo + width`` on branch +1
    (``s = theta - lo``) and back on branch -1 (``s = 2 width - (theta - lo)``), period
    ``2 width``, with the input's dead points at ``s = 0`` and ``s = width``.  Moving along
    increasing ``s`` turns a crank one way; it turns a rocker (or slides a slide) out and
    back.  An unbounded slide (``bounded`` False, ``branch`` set) is a line, not a loop:
    ``s = theta - lo`` with no period, and ``[0, width]`` only the stretch that a
    simulation samples.
    """

    label: int
    lo: float
    width: float
    branch: float | None
    bounded: bool = True

    @property
    def period(self) -> float:
        """The loop's period in ``s``: inf for an unbounded slide."""
        if not self.bounded:
            return float("inf")
        return 2 * np.pi if self.branch is not None else 2 * self.width

    @property
    def extent(self) -> float:
        """The stretch of ``s`` that samples the circuit: its period, or an unbounded
        slide's window ``width``."""
        return self.period if self.bounded else self.width

    @property
    def dead_points(self) -> Array:
        """Loop coordinates of the input's dead points (singular positions)."""
        return np.zeros(0) if self.branch is not None else np.array([0.0, self.width])

    def wrap(self, s: Array) -> Array:
        """``s`` modulo the period (unchanged on an unbounded slide)."""
        return np.asarray(s, dtype=float) % self.period if self.bounded else np.asarray(s, dtype=float)

    def coordinate(self, rel: Array, branch: Array) -> Array:
        """``s`` of points at input ``lo + rel`` (``rel`` in ``[0, width]``) on ``branch``."""
        if self.branch is not None:
            return rel
        return np.where(branch > 0, rel, (2 * self.width - rel) % self.period)

    def place(self, s: Array) -> tuple[Array, Array]:
        """Inputs (crank angles or slides) (N,) and branches (N,) at loop coordinates ``s`` (N,)."""
        s = self.wrap(s)
        if self.branch is not None:
            return self.lo + s, np.full(s.shape, self.branch)
        out = s <= self.width
        return self.lo + np.where(out, s, 2 * self.width - s), np.where(out, 1.0, -1.0)


def _regularised(F_phi: Array) -> Array:
    """Keep the closure Jacobian invertible at dead points, where ``dF/dphi`` vanishes."""
    m = F_phi.shape[-1]
    det = np.linalg.det(F_phi)
    tiny = np.abs(det) < 1e-300
    if np.any(tiny):
        F_phi = F_phi.copy()
        F_phi[tiny] += 1e-150 * np.eye(m)
    return F_phi


class LoopKernels:
    """The compiled kernels of a closed chain (a 4R or a 4C), for its manifolds.

    Each method computes what the chain's numpy reference does (named in its docstring)
    and answers None where the chain lacks that kernel; :meth:`ClosedChain.compiled
    <solver.chains.protocol.ClosedChain.compiled>` gives no record at all where the kernels
    are off.  Subclasses sit beside their kernels: :mod:`solver.chains.rotary.loop_kernels`,
    :mod:`solver.chains.spatial.loop_kernels`.
    """

    warm_up: tuple[WarmUp, ...] = ()

    objective: Callable[..., Any] | None = None
    """The outer loop's objective compiled whole, where the chain has one: a loop objective
    (:data:`solver.descent.compiled.LoopObjective`) of the refined mode at the default grid,
    whose points and task are :meth:`loop_points` and :meth:`loop_task`; None leaves the
    chain's objective to the numpy path (:meth:`solver.synthesis.task.Problem.fun_grad`)."""

    descent: Callable[..., Any] | None = None
    """:attr:`objective`'s whole outer loop compiled (:func:`solver.descent.compiled.descent_kernel`)."""

    def compiled_descent(self) -> Callable[..., Any] | None:
        """The compiled outer loop, or None where it is off (:data:`solver.jit.LOOP_ENABLED`)."""
        return self.descent if switch.LOOP_ENABLED else None

    @staticmethod
    def loop_task(q: Array, branch: int) -> Array:
        """The task (N, k + 1) that :attr:`objective` takes: image points ``q`` (N, k) and the
        design's ``branch`` as a last column (the loop's interface has no slot for it)."""
        return np.ascontiguousarray(np.column_stack([q, np.full(len(q), float(branch))]), dtype=np.float64)

    @staticmethod
    def loop_points(near: Nearest) -> tuple[Array, Array, Array, Array]:
        """Nearest points as :attr:`objective` takes them: ``(joints (N, m + 1), sign, D,
        sqdist)``, each point's branch a last joint column."""
        assert near.branch is not None  # a closed chain's points carry their branches
        C = np.ascontiguousarray
        return (C(np.column_stack([near.joints, near.branch]), dtype=np.float64), C(near.sign, dtype=np.float64),
                C(near.D, dtype=np.float64), C(near.sqdist, dtype=np.float64))

    @staticmethod
    def loop_nearest(joints: Array, sign: Array, D: Array, sqdist: Array) -> Nearest:
        """:meth:`loop_points` undone."""
        return Nearest(joints[:, :-1].copy(), sign, D, sqdist, joints[:, -1].copy())

    def refine(self, man: Manifold[ClosedChain], q: Array, joints: Array, sign: Array, branch: Array,
               max_angle_step: float, max_steps: int) -> Nearest:
        """:func:`solver.nearest.refine` of a closed chain's rows."""
        raise NotImplementedError

    def grid_distances(self, man: Manifold[ClosedChain], grid: Array, branch: Array,
                       q: Array) -> tuple[Array, Array, Array | None]:
        """``(sq, sign, slides)`` of the grid search (:func:`solver.nearest.points.grid_distances`)."""
        raise NotImplementedError

    def closure_abc(self, man: Manifold[ClosedChain], x: Array) -> tuple[Array, Array, Array] | None:
        """:meth:`ClosedChain._closure_abc <solver.chains.protocol.ClosedChain._closure_abc>`."""
        return None

    def circuit_arcs(self, man: Manifold[ClosedChain]) -> tuple[Array, NDArray[np.bool_]] | None:
        """:meth:`ClosedChain.circuit_arcs <solver.chains.protocol.ClosedChain.circuit_arcs>`."""
        return None

    def sqdist_gradient(self, man: Manifold[ClosedChain], joints: Array, branch: Array, r: Array) -> Array | None:
        """:meth:`ClosedChain._sqdist_gradient <solver.chains.protocol.ClosedChain._sqdist_gradient>`."""
        return None
