"""The planar slider chains: PR and RP dyads, and the four-bars with a slider, in planar quaternions."""

from solver.chains.slider.family import PLANAR_PR, PLANAR_RP, PR_FAMILY, RP_FAMILY, SliderFamily
from solver.chains.slider.loop import PLANAR_RRPR, PLANAR_RRRP, SliderLoop
from solver.chains.slider.prrp import PLANAR_PRRP, PRRPLoop

__all__ = ["PLANAR_PR", "PLANAR_PRRP", "PLANAR_RP", "PLANAR_RRPR", "PLANAR_RRRP", "PR_FAMILY", "RP_FAMILY", "PRRPLoop",
           "SliderFamily", "SliderLoop"]
