"""The solver's exceptions, in one place."""

from __future__ import annotations


class SolverError(Exception):
    """Base class of the solver's errors."""


class Cancelled(SolverError):
    """A running start was asked to stop (``should_stop`` returned True)."""


class InfeasibleDesign(SolverError):
    """A design that cannot be assembled at any joint value (a closed chain that does not close)."""


class NotPlanar(SolverError):
    """A drawing that only a planar chain has (a DXF) was asked of a spherical or spatial one."""
