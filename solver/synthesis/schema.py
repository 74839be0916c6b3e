"""Request models shared by the CLI, the service and the worker.

A request is a discriminated union on ``chain``: each chain gets its own model, built from its
family's location and design models, so that validation errors carry the field path
(``locations.3.theta_deg``) and the OpenAPI schema lists every chain's fields.
"""

from __future__ import annotations

import re
import types
from typing import Annotated, Any, Literal, TypeAlias, Union, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    TypeAdapter,
    create_model,
    field_validator,
    model_validator,
)

from solver.chains import CHAINS, GROUPS, Chain, ChainGroup, chain_or_group
from solver.rotations import Finite, Vec3, unit_vector
from solver.synthesis.defects import (
    CLOSED_ONLY,
    MAX_LINK_RATIO,
    MAX_SIZE,
    MIN_TRAVEL_DEG,
    REQUIREMENTS,
    OpenRequirement,
    Requirement,
)

MIN_LOCATIONS = 5
"""Fewer locations than five leave a continuum of exact dyads: nothing to approximate."""

MAX_LOCATIONS = 10_000
"""A hard cap; the service applies its own, smaller, limit from settings."""

MAX_STARTS = 100_000
"""A hard cap; the service applies its own, smaller, limit from settings."""

DEFAULT_STARTS = 32
"""Random starts when a request names none; enough for the paper's tasks (see bench/)."""

PositiveFinite = Annotated[StrictFloat, Field(gt=0, allow_inf_nan=False)]

StartSource: TypeAlias = Literal["random", "exact", "algebraic"]
"""One source of starts (``options.starts_from``): :data:`START_SOURCES`."""

START_SOURCES: tuple[str, ...] = get_args(StartSource)
"""Where starts may come from (``options.starts_from``), in the order a list may name them."""

DEFAULT_STARTS_FROM: list[StartSource] = ["exact", "random"]
"""Exact five-location seeds first, random starts after them: bench/seeds_bench.py measured
this mix reaching the best more often than random starts alone on every planar and
spherical example, and more often than the algebraic fit's seeds (docs/internals.md, "Exact and
algebraic seeds")."""

class DegenerateLimits(BaseModel):
    """When a solution is named degenerate (solver.synthesis.defects; docs/defects.md)."""

    model_config = ConfigDict(extra="forbid")
    min_travel_deg: StrictFloat = Field(
        MIN_TRAVEL_DEG, ge=0, le=360,
        description="Degenerate when the input turns through less than this over the whole task.")
    max_link_ratio: StrictFloat = Field(
        MAX_LINK_RATIO, ge=1, allow_inf_nan=False,
        description="Degenerate when the longest link exceeds the shortest this many times "
        "(closed planar and spherical chains; spherical link angles folded into [0, 90] deg).")
    max_size: StrictFloat = Field(
        MAX_SIZE, gt=0, allow_inf_nan=False,
        description="Degenerate when a pivot or link reaches farther than this many task "
        "spreads from the locations' centroid (chains with translations).")


# -- bounds (issue 11, section 2; docs/bounds.md) ---------------------------------------------
Vec2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]


def _ordered(pair: list[float]) -> list[float]:
    if pair[0] > pair[1]:
        raise ValueError(f"the minimum {pair[0]:g} is above the maximum {pair[1]:g}")
    return pair


def _some_length(pair: list[float]) -> list[float]:
    if not pair[1] > 0:
        raise ValueError("the maximum must be above 0: no link has length 0")
    return pair


LengthRange = Annotated[
    list[Annotated[StrictFloat, Field(ge=0, le=1e12, allow_inf_nan=False)]],
    Field(min_length=2, max_length=2), AfterValidator(_ordered), AfterValidator(_some_length)]
AngleRange = Annotated[
    list[Annotated[StrictFloat, Field(ge=0, le=180, allow_inf_nan=False)]],
    Field(min_length=2, max_length=2), AfterValidator(_ordered)]


def _box(corners: list[list[float]]) -> list[list[float]]:
    (x0, y0), (x1, y1) = corners
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"empty region: the box [[xmin, ymin], [xmax, ymax]] needs xmin < xmax "
                         f"and ymin < ymax, got [[{x0:g}, {y0:g}], [{x1:g}, {y1:g}]]")
    return corners


class Circle(BaseModel):
    """A disc in the plane."""

    model_config = ConfigDict(extra="forbid")
    centre: Vec2 = Field(description="Centre [x, y].")
    radius: Annotated[StrictFloat, Field(gt=0, le=1e12, allow_inf_nan=False)] = Field(
        description="Radius (> 0: a disc of radius 0 is an empty region).")


class PlanarRegion(BaseModel):
    """Where a pivot may lie: a ``box`` or a ``circle`` (give exactly one)."""

    model_config = ConfigDict(extra="forbid")
    box: Annotated[list[Vec2], Field(min_length=2, max_length=2), AfterValidator(_box)] | None = Field(
        None, description="[[xmin, ymin], [xmax, ymax]], xmin < xmax and ymin < ymax.")
    circle: Circle | None = Field(None, description="{centre: [x, y], radius: r}.")

    @model_validator(mode="after")
    def _one_shape(self) -> PlanarRegion:
        if (self.box is None) == (self.circle is None):
            raise ValueError("a region is either a box or a circle: give exactly one")
        return self


class Cone(BaseModel):
    """Axis directions within ``half_angle_deg`` of ``axis``, the joint axis taken as a line
    (either sense)."""

    model_config = ConfigDict(extra="forbid")
    axis: Vec3 = Field(description="The cone's axis (any length but zero).")
    half_angle_deg: Annotated[StrictFloat, Field(gt=0, le=90, allow_inf_nan=False)] = Field(
        description="Half angle, degrees in (0, 90]: a joint axis is a line, so 90 allows all.")

    @model_validator(mode="after")
    def _nonzero(self) -> Cone:
        unit_vector(self.axis, "axis")
        return self


class PlanarCone(BaseModel):
    """Line directions within ``half_angle_deg`` of ``direction`` in the plane, a line taken
    in either sense (a slider's)."""

    model_config = ConfigDict(extra="forbid")
    direction: Vec2 = Field(description="The cone's axis [x, y] (any length but zero).")
    half_angle_deg: Annotated[StrictFloat, Field(gt=0, le=90, allow_inf_nan=False)] = Field(
        description="Half angle, degrees in (0, 90]: a line has no sense, so 90 allows all.")

    @model_validator(mode="after")
    def _nonzero(self) -> PlanarCone:
        if self.direction[0] == 0 and self.direction[1] == 0:
            raise ValueError("direction must not be the zero vector")
        return self


_BOUND_SPECS: dict[str, tuple[Any, str]] = {
    "fixed_pivot": (PlanarRegion, "Region of the fixed pivots (world frame, request units)."),
    "moving_pivot": (PlanarRegion, "Region of the moving pivots (moving frame, request units)."),
    "link_length": (LengthRange, "[min, max] of every link's length (crank; 4R: ground, crank, "
                    "coupler and follower; slider four-bars: crank, coupler (RRRP) or ground "
                    "(RRPR), and offset), request units."),
    "min_transmission_angle_deg": (
        Annotated[StrictFloat, Field(gt=0, lt=90, allow_inf_nan=False)],
        "Transmission angle kept within [min, 180 - min] degrees over the motion used."),
    "fixed_axis": (Cone, "Cone of the fixed joint axes' directions (world frame)."),
    "moving_axis": (Cone, "Cone of the moving joint axes' directions (moving frame)."),
    "line_direction": (PlanarCone, "Cone of the slider lines' directions (PR, RRRP: world; RP, RRPR: moving frame)."),
    "line_point": (PlanarRegion, "Region the slider's line passes through: its point nearest the region's centre "
                   "lies in it (PR, RRRP: world; RP, RRPR: moving frame)."),
    "twist_deg": (AngleRange, "[min, max] of every link's twist (link angle), degrees in "
                  "[0, 180] (4R, 4C: ground, crank, coupler and follower)."),
}


def _bounds_model(chain: Chain | ChainGroup) -> type[BaseModel]:
    """The bounds a chain has (:attr:`Chain.bound_fields
    <solver.chains.protocol.Chain.bound_fields>`); any other is refused by name (extra
    fields forbidden)."""
    fields: dict[str, Any] = {
        name: (kind | None, Field(None, description=text))
        for name, (kind, text) in _BOUND_SPECS.items() if name in chain.bound_fields}
    return create_model(
        f"{_camel(chain.name)}Bounds", __config__=ConfigDict(extra="forbid"),
        __doc__=f"Bounds on a {chain.name} design, enforced in the optimisation (docs/bounds.md).",
        **fields)


class Options(BaseModel):
    """Solver options; every field has a default that gives a good answer."""

    model_config = ConfigDict(extra="forbid")
    inner: Literal["refined", "grid"] = Field(
        "refined",
        description="'refined': coarse grid, then Newton steps to full precision (default); "
        "'grid': the paper's fine direct search, with a finite-difference outer gradient.",
    )
    grid: StrictInt | None = Field(
        None, ge=8, le=4096,
        description="Grid points per joint angle; default 24 (refined) or 360 (grid) for open "
        "chains, 180 or 3600 for closed chains; capped so that a grid has at most 524288 "
        "points (724 per angle for open chains).",
    )
    characteristic_length: PositiveFinite | Literal["auto"] | None = Field(
        None,
        description="Translations are divided by this length before image points are formed "
        "(the image-space metric depends on units). 'auto' takes the RMS distance of the "
        "locations' origins from their centroid. Default: 1 (the paper's choice) in the "
        "'as_given' frame, 'auto' in the 'centred' frame. The result reports the value used.",
    )
    frame: Literal["as_given", "centred"] = Field(
        "as_given",
        description="World frame of the metric: 'as_given' (the paper's) uses the locations' "
        "own origin; 'centred' puts the origin at the centroid of the locations' origins (and "
        "defaults the length to 'auto'). Designs are always given in the user's frame.",
    )
    max_iterations: StrictInt = Field(200, ge=1, le=10_000, description="Outer iterations per start.")
    require: list[Requirement] = Field(
        default_factory=list, max_length=len(REQUIREMENTS),
        description="Only solutions that meet all of these are returned, ranked by objective; "
        "the result's starts.outside_requirements counts the starts that ended outside them. "
        "'circuit', 'branch', 'order': the solution's defects report holds them; 'crank': the "
        "input turns fully; 'grashof': a Grashof linkage; 'not_degenerate'. 'circuit', "
        "'branch', 'crank' and 'grashof' apply to closed chains only. A four-bar meets them "
        "when one of its drivings (the crank at either ground pivot; a slider four-bar's slide or "
        "guide too) does, and is reported in "
        "that driving (the solution's driving, drivings).",
    )
    degenerate: DegenerateLimits = Field(default_factory=DegenerateLimits)

    @model_validator(mode="after")
    def _metric_takes_no_bounds(self) -> Options:
        """Bounds are enforced in the image metric's parameters: another metric refuses them
        (the per-chain models add ``metric`` and ``bounds``)."""
        metric, bounds = getattr(self, "metric", "image"), getattr(self, "bounds", None)
        if metric != "image" and bounds is not None and bounds.model_dump(exclude_none=True):
            raise ValueError(f"options.bounds: the metric {metric!r} takes no bounds")
        return self
    starts_from: list[StartSource] = Field(
        default_factory=lambda: list(DEFAULT_STARTS_FROM), min_length=1, max_length=len(START_SOURCES),
        description="Where the starts after the initial guesses come from, in this order: "
        "'exact': the RR dyads through five of the locations exactly (Burmester theory; "
        "planar and spherical chains, paired into 4R starts; spatial chains: the spherical RR "
        "dyads through five rotations, their lines placed by least squares over all the "
        "locations, paired into 4C starts), on a few subsets of five spread over the task; "
        "'algebraic' (planar): the dyads of the pencil of constraint quadrics "
        "fitted to all the locations at once by one SVD (Ge et al. 2017), paired into 4R starts; "
        "'random': the chain's random starts. Seeded starts come first, in the list's order, and take "
        "slots of 'starts'; without 'random', slots past the seeds are not run. Default: "
        "['exact', 'random'].",
    )

    @field_validator("starts_from")
    @classmethod
    def _distinct_sources(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError(f"starts_from names a source twice: {value}")
        return value


OpenChainOptions = create_model(
    "OpenChainOptions",
    __base__=Options,
    __doc__="Solver options of a dyad (planar_rr, spherical_rr, spatial_cc).",
    require=(list[OpenRequirement], Field(
        default_factory=list, max_length=len(REQUIREMENTS) - len(CLOSED_ONLY),
        description="Only solutions that meet all of these are returned, ranked by objective "
        "(a dyad has no circuit, branch, crank rotation or Grashof class to require).")),
)


METRIC_TEXT = ("Distance of two locations: 'image' (default), the paper's image-space "
               "metric; 'bi_invariant', an approximately bi-invariant one (planar chains: "
               "the locations projected onto the rotations of a sphere whose radius is the "
               "characteristic length, default 'auto' = 24 L / pi for the largest distance L "
               "of an origin from the centroid, the frame always centred; spherical chains: "
               "their own metric, bi-invariant on SO(3) already). Spatial chains have 'image' "
               "only. docs/metric.md.")


def _metric_field(chain: Chain | ChainGroup) -> tuple[Any, Any]:
    """``options.metric``: the metrics the chain has (:attr:`Chain.metrics
    <solver.chains.protocol.Chain.metrics>`)."""
    return Literal[tuple(chain.metrics)], Field("image", description=METRIC_TEXT)


def _options_model(chain: Chain | ChainGroup) -> type[Options]:
    """A closed chain takes every requirement, a dyad only those it has; each chain takes
    the bounds (``options.bounds``) and the metrics (``options.metric``) it has."""
    base = Options if chain.closed else OpenChainOptions
    bounds = _bounds_model(chain)
    return create_model(
        f"{_camel(chain.name)}Options", __base__=base,
        __doc__=f"Solver options of a {chain.name} synthesis.",
        metric=_metric_field(chain),
        bounds=(bounds, Field(default_factory=bounds,
                              description="Bounds on the design, enforced inside the "
                              "optimisation; solutions outside them are dropped and counted "
                              "(starts.outside_bounds). docs/bounds.md.")))



def _format_names(chain: Chain | ChainGroup) -> str:
    """The location formats of a chain in a person's words: ``{x, y, theta_deg}``, ..."""
    shapes = ["{" + ", ".join(fields) + "}" for fields in chain.family.location_formats.values()]
    return shapes[0] if len(shapes) == 1 else ", ".join(shapes[:-1]) + " or " + shapes[-1]


def _location_type(chain: Chain | ChainGroup) -> Any:
    """The chain's location model, which first rejects a location of another format whole:
    one line naming the formats instead of one "extra input" per field."""
    keys = {key for fields in chain.family.location_formats.values() for key in fields}
    expected = f"a {chain.name} location is {_format_names(chain)}"

    def check(value: Any) -> Any:
        if not isinstance(value, dict) or (value and not keys & set(value)):
            raise ValueError(f"not a {chain.family.name} location: {expected}")
        return value

    return Annotated[chain.family.location_model, BeforeValidator(check)]


def chain_error(kind: str, ctx: dict[str, Any] | None) -> str | None:
    """A person's message for a missing or unknown ``chain`` (pydantic speaks of tags)."""
    names = ", ".join(CHAINS | GROUPS)
    if kind == "union_tag_not_found":
        return f"chain is required; one of: {names}"
    if kind == "union_tag_invalid":
        return f"chain {(ctx or {}).get('tag')!r} is not one of: {names}"
    return None


def bound_error(chain: Any, loc: list[Any], kind: str) -> str | None:
    """A person's message for a bound the chain does not have (``loc`` from ``options``)."""
    if chain in CHAINS | GROUPS and kind == "extra_forbidden" and len(loc) == 3 \
            and list(loc[:2]) == ["options", "bounds"]:
        return f"{chain} has no bound {loc[2]!r}; its bounds are: {', '.join(chain_or_group(chain).bound_fields)}"
    return None


def metric_error(chain: Any, loc: list[Any], kind: str) -> str | None:
    """A person's message for a metric the chain does not have (``loc`` from ``options``)."""
    if chain in CHAINS and kind == "literal_error" and list(loc) == ["options", "metric"]:
        return (f"{chain} has only the metric(s) {', '.join(CHAINS[chain].metrics)}: 'bi_invariant' "
                "covers the planar and spherical chains (docs/metric.md)")
    return None


def _list_of(item: Any) -> Any:
    """``list[item]`` of a type made at run time (what ``list[...]`` makes, ``types.GenericAlias``;
    a static checker takes ``list[...]`` for a static type and refuses a call inside)."""
    return types.GenericAlias(list, (item,))


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _synthesis_model(chain: Chain | ChainGroup) -> type[BaseModel]:
    fam = chain.family
    # A group's starts run on several chains: a guess would name one (so it takes none).
    guesses: tuple[Any, Any] = (
        (list[dict[str, Any]], Field(default_factory=list, max_length=0,
                                     description="None: a group's starts run on several chains."))
        if isinstance(chain, ChainGroup) else
        (_list_of(fam.design_model(chain.closed)),
         Field(default_factory=list, max_length=1000, description="Designs to start from, before the random starts.")))
    doc = (f"A synthesis request for a {chain.name} chain." if isinstance(chain, Chain) else
           f"A synthesis request for {chain.name}: {chain.description} "
           f"({', '.join(c.name for c in chain.members)}); its starts are shared among them.")
    return create_model(
        f"{_camel(chain.name)}SynthesisRequest",
        __config__=ConfigDict(extra="forbid"),
        __doc__=doc,
        chain=(Literal[chain.name], ...),
        locations=(
            _list_of(_location_type(chain)),
            Field(min_length=MIN_LOCATIONS, max_length=MAX_LOCATIONS,
                  description="Desired locations of the workpiece."),
        ),
        starts=(StrictInt, Field(DEFAULT_STARTS, ge=1, le=MAX_STARTS,
                           description="Random starts, run after the initial guesses.")),
        seed=(StrictInt, Field(0, ge=0, le=2**63 - 1, description="Seed of the random starts.")),
        initial_guesses=guesses,
        options=(OPTIONS_MODELS[chain.name], Field(default_factory=OPTIONS_MODELS[chain.name])),
    )


def _evaluate_model(chain: Chain) -> type[BaseModel]:
    fam = chain.family
    return create_model(
        f"{_camel(chain.name)}EvaluateRequest",
        __config__=ConfigDict(extra="forbid"),
        __doc__=f"Distances of one {chain.name} design to the desired locations.",
        chain=(Literal[chain.name], ...),
        locations=(
            _list_of(_location_type(chain)),
            Field(min_length=1, max_length=MAX_LOCATIONS),
        ),
        design=(fam.design_model(chain.closed), ...),
        options=(EVALUATE_OPTIONS[chain.name], Field(default_factory=EVALUATE_OPTIONS[chain.name])),
    )


OPTIONS_MODELS = {name: _options_model(c) for name, c in (CHAINS | GROUPS).items()}
EVALUATE_OPTIONS = {name: create_model(f"{_camel(name)}EvaluateOptions", __base__=Options,
                                       __doc__=f"Options of a {name} evaluation.", metric=_metric_field(c))
                    for name, c in CHAINS.items()}
SYNTHESIS_MODELS = {name: _synthesis_model(c) for name, c in (CHAINS | GROUPS).items()}
EVALUATE_MODELS = {name: _evaluate_model(c) for name, c in CHAINS.items()}

# The request unions are built at run time from the chains, so they are values for pydantic
# (TypeAdapter) and FastAPI, not static type aliases: a static checker sees ``Any``.  A union
# of a run-time tuple has no ``X | Y`` spelling, hence ``Union[...]`` (ruff's UP007 fix drops it).
SynthesisRequest: Any = Annotated[Union[tuple(SYNTHESIS_MODELS.values())], Field(discriminator="chain")]  # noqa: UP007
"""Any chain's synthesis request, told apart by ``chain``."""

EvaluateRequest: Any = Annotated[Union[tuple(EVALUATE_MODELS.values())], Field(discriminator="chain")]  # noqa: UP007
"""Any chain's evaluate request, told apart by ``chain``."""

_synthesis = TypeAdapter(SynthesisRequest)
_evaluate = TypeAdapter(EvaluateRequest)


def parse_synthesis(body: Any) -> Any:
    """Validate a synthesis request body; raises :class:`pydantic.ValidationError`."""
    return _synthesis.validate_python(body)


def parse_evaluate(body: Any) -> Any:
    """Validate an evaluate request body; raises :class:`pydantic.ValidationError`."""
    return _evaluate.validate_python(body)


def error_list(exc: Any) -> list[dict[str, str]]:
    """A validation error as ``[{"field": "locations.3.x", "message": ...}, ...]``.

    The discriminator's tag (the chain name pydantic puts first in each path) is dropped,
    a bad or missing chain is reported on the field ``chain``, and a bound the chain does not
    have is named with those it has.
    """
    out: list[dict[str, str]] = []
    for err in exc.errors(include_input=False, include_url=False):
        loc = list(err["loc"])
        chain = None
        if loc and loc[0] in CHAINS | GROUPS:
            chain, loc = loc[0], loc[1:]
        message = chain_error(err["type"], err.get("ctx"))
        if message is not None:
            loc = loc + ["chain"]
        message = message or bound_error(chain, loc, err["type"]) or metric_error(chain, loc, err["type"])
        # A union names its members in the path ("constrained-float", "literal['auto']"):
        # the user's field is the path without them, its message each member's, joined.
        member = field_path(loc)
        field = ".".join(str(p) for p in member) or "(body)"
        message = message or err["msg"]
        if len(member) < len(loc) and out and out[-1]["field"] == field and message not in out[-1]["message"]:
            out[-1]["message"] += f", or {message[0].lower()}{message[1:]}"
            continue
        if not out or out[-1] != {"field": field, "message": message}:
            out.append({"field": field, "message": message})
    return out


_UNION_MEMBER = re.compile(r"[-\[(]")
"""What marks a path element as a union member's tag, not a field name or an index."""


def field_path(loc: list[Any]) -> list[Any]:
    """An error's path without the tags of union members that pydantic puts in it
    (``options.characteristic_length.constrained-float``): the field the user wrote."""
    return [p for p in loc if not (isinstance(p, str) and _UNION_MEMBER.search(p))]
