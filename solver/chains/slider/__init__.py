"""The planar slider chains: PR and RP dyads in planar quaternions."""

from solver.chains.slider.family import PLANAR_PR, PLANAR_RP, PR_FAMILY, RP_FAMILY, SliderFamily

__all__ = ["PLANAR_PR", "PLANAR_RP", "PR_FAMILY", "RP_FAMILY", "SliderFamily"]
