"""The planar family: RR dyads and 4R linkages in planar quaternions (eqs. 12-18)."""

from solver.chains.planar.family import PLANAR_4R, PLANAR_FAMILY, PLANAR_RR, PlanarFamily

__all__ = ["PLANAR_4R", "PLANAR_FAMILY", "PLANAR_RR", "PlanarFamily"]
