"""The spatial family: CC dyads and 4C linkages in dual quaternions (eqs. 2-7)."""

from solver.chains.spatial.family import SPATIAL_4C, SPATIAL_CC, SPATIAL_FAMILY, SpatialFamily

__all__ = ["SPATIAL_4C", "SPATIAL_CC", "SPATIAL_FAMILY", "SpatialFamily"]
