"""The spherical family: RR dyads and 4R linkages in quaternions (eqs. 8-11)."""

from solver.chains.spherical.family import SPHERICAL_4R, SPHERICAL_FAMILY, SPHERICAL_RR, SphericalFamily

__all__ = ["SPHERICAL_4R", "SPHERICAL_FAMILY", "SPHERICAL_RR", "SphericalFamily"]
