"""Request models shared by the CLI, the service and the worker.

A request is a discriminated union on ``chain``: each chain gets its own model, built from its
family's location and design models, so that validation errors carry the field path
(``locations.3.theta_deg``) and the OpenAPI schema lists every chain's fields.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, StrictInt, TypeAdapter, create_model

from solver.chains import CHAINS, Chain

MIN_LOCATIONS = 5
"""Fewer locations than five leave a continuum of exact dyads: nothing to approximate."""

MAX_LOCATIONS = 10_000
"""A hard cap; the service applies its own, smaller, limit from settings."""

MAX_STARTS = 100_000
"""A hard cap; the service applies its own, smaller, limit from settings."""

DEFAULT_STARTS = 32
"""Random starts when a request names none; enough for the paper's tasks (see bench/)."""

PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]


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


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in name.split("_"))


def _synthesis_model(chain: Chain) -> type[BaseModel]:
    fam = chain.family
    return create_model(
        f"{_camel(chain.name)}SynthesisRequest",
        __config__=ConfigDict(extra="forbid"),
        __doc__=f"A synthesis request for a {chain.name} chain.",
        chain=(Literal[chain.name], ...),  # type: ignore[valid-type]
        locations=(
            list[fam.location_model],  # type: ignore[name-defined]
            Field(min_length=MIN_LOCATIONS, max_length=MAX_LOCATIONS,
                  description="Desired locations of the workpiece."),
        ),
        starts=(StrictInt, Field(DEFAULT_STARTS, ge=1, le=MAX_STARTS,
                           description="Random starts, run after the initial guesses.")),
        seed=(StrictInt, Field(0, ge=0, le=2**63 - 1, description="Seed of the random starts.")),
        initial_guesses=(
            list[fam.design_model(chain.closed)],  # type: ignore[name-defined]
            Field(default_factory=list, max_length=1000,
                  description="Designs to start from, before the random starts."),
        ),
        options=(Options, Field(default_factory=Options)),
    )


def _evaluate_model(chain: Chain) -> type[BaseModel]:
    fam = chain.family
    return create_model(
        f"{_camel(chain.name)}EvaluateRequest",
        __config__=ConfigDict(extra="forbid"),
        __doc__=f"Distances of one {chain.name} design to the desired locations.",
        chain=(Literal[chain.name], ...),  # type: ignore[valid-type]
        locations=(
            list[fam.location_model],  # type: ignore[name-defined]
            Field(min_length=1, max_length=MAX_LOCATIONS),
        ),
        design=(fam.design_model(chain.closed), ...),
        options=(Options, Field(default_factory=Options)),
    )


SYNTHESIS_MODELS = {name: _synthesis_model(c) for name, c in CHAINS.items()}
EVALUATE_MODELS = {name: _evaluate_model(c) for name, c in CHAINS.items()}

SynthesisRequest = Annotated[
    Union[tuple(SYNTHESIS_MODELS.values())], Field(discriminator="chain")  # type: ignore[valid-type]
]
EvaluateRequest = Annotated[
    Union[tuple(EVALUATE_MODELS.values())], Field(discriminator="chain")  # type: ignore[valid-type]
]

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
    and a bad or missing chain is reported on the field ``chain``.
    """
    out = []
    for err in exc.errors(include_input=False, include_url=False):
        loc = list(err["loc"])
        if loc and loc[0] in CHAINS:
            loc = loc[1:]
        if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
            loc = loc + ["chain"]
        out.append({"field": ".".join(str(p) for p in loc) or "(body)", "message": err["msg"]})
    return out
