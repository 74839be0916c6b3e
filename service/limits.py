"""Per-request limits from settings, reported like any other validation error (422).

Every knob that scales a request's work or memory has a cap here, and a request over one is
refused before anything is stored or computed, with the cap named in the message.
"""

from __future__ import annotations

import threading
from typing import Any

from fastapi.exceptions import RequestValidationError

from solver.synthesis.schema import MIN_LOCATIONS, DegenerateLimits
from solver.synthesis.task import search_cells
from worker.settings import Settings

SOLVER_SLOTS = 2
"""Design evaluations, pictures and motions computed at once in one API process; more wait
their turn. The grid search of one can take a few hundred MB (bench/memory_bench.py), and
the API's thread pool has 40 threads."""

solver_slot = threading.BoundedSemaphore(SOLVER_SLOTS)
"""Held (``with solver_slot:``) by every route that runs the solver in the API process."""


def admit(request: Any, settings: Settings) -> None:
    """Check a request against this service's caps (:func:`check_limits`), then fill what it
    leaves unset with this service's defaults (:func:`apply_defaults`): every route that
    takes a request calls this before it stores or computes anything."""
    check_limits(request, settings)
    apply_defaults(request, settings)


def apply_defaults(request: Any, settings: Settings) -> None:
    """Set ``options.degenerate`` from the settings where the request did not give it.

    In place: the request is dumped and stored after this, so the workers (and the result's
    options, and so ``evaluate`` of a solution) see the limits the service applied.
    """
    options = request.options
    if "degenerate" not in options.model_fields_set:
        options.degenerate = DegenerateLimits(
            min_travel_deg=settings.degenerate_min_travel_deg,
            max_link_ratio=settings.degenerate_max_link_ratio,
            max_size=settings.degenerate_max_size,
        )


def check_limits(request: Any, settings: Settings) -> None:
    """Raise a 422 naming the field when a request asks for more than this service allows.

    Parameters
    ----------
    request : SynthesisRequest or EvaluateRequest
        A validated request; ``starts`` is checked when it has one.
    settings : Settings
        The ``max_*`` caps and the characteristic length's range.
    """
    errors: list[dict[str, Any]] = []

    def refuse(loc: tuple[str, ...], msg: str, kind: str) -> None:
        errors.append({"loc": ("body", *loc), "msg": msg, "type": kind})

    n_locations = len(request.locations)
    if n_locations > settings.max_locations:
        refuse(
            ("locations",),
            f"at most {settings.max_locations} locations per request on this service, "
            f"got {n_locations}",
            "too_long",
        )
    starts = getattr(request, "starts", None)
    if starts is not None:
        distinct = len({location.model_dump_json() for location in request.locations})
        if distinct < MIN_LOCATIONS:
            refuse(
                ("locations",),
                f"at least {MIN_LOCATIONS} distinct locations are needed (fewer leave a "
                f"continuum of exact mechanisms, nothing to approximate), got {distinct}",
                "too_short",
            )
        if starts > settings.max_starts:
            refuse(
                ("starts",),
                f"at most {settings.max_starts} starts per request on this service, got {starts}",
                "less_than_equal",
            )
        guesses = len(request.initial_guesses)
        if guesses > settings.max_starts:
            refuse(
                ("initial_guesses",),
                f"at most {settings.max_starts} initial guesses per request on this service, "
                f"got {guesses}",
                "too_long",
            )
        total = starts + guesses
        if total * n_locations > settings.max_start_locations:
            refuse(
                ("starts",),
                f"starts (with initial guesses) times locations is {total * n_locations}, over "
                f"this service's cap of {settings.max_start_locations}",
                "less_than_equal",
            )
    options = request.options
    if options.max_iterations > settings.max_iterations:
        refuse(
            ("options", "max_iterations"),
            f"at most {settings.max_iterations} outer iterations on this service, "
            f"got {options.max_iterations}",
            "less_than_equal",
        )
    cells = search_cells(request)
    if cells > settings.max_grid_cells:
        refuse(
            ("options", "grid"),
            f"joint-grid points times locations is {cells}, over this service's cap of "
            f"{settings.max_grid_cells}: use a smaller grid, fewer locations or inner 'refined'",
            "less_than_equal",
        )
    length = options.characteristic_length
    if isinstance(length, float) and not (
        settings.min_characteristic_length <= length <= settings.max_characteristic_length
    ):
        refuse(
            ("options", "characteristic_length"),
            f"must be 'auto' or between {settings.min_characteristic_length:g} and "
            f"{settings.max_characteristic_length:g} on this service, got {length:g}",
            "value_error",
        )
    if errors:
        raise RequestValidationError(errors)
