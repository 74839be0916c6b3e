"""The chain registry: every chain type by name, and the catalogue clients read."""

from __future__ import annotations

from typing import Any

from solver.chains.planar import PLANAR_4R, PLANAR_RR
from solver.chains.protocol import Chain, ClosedChain, Family, OpenChain
from solver.chains.slider import PLANAR_PR, PLANAR_RP, PLANAR_RRPR, PLANAR_RRRP
from solver.chains.spatial import SPATIAL_4C, SPATIAL_CC
from solver.chains.spherical import SPHERICAL_4R, SPHERICAL_RR

CHAINS: dict[str, Chain] = {c.name: c for c in (
    PLANAR_RR, PLANAR_4R, PLANAR_PR, PLANAR_RP, PLANAR_RRRP, PLANAR_RRPR,
    SPHERICAL_RR, SPHERICAL_4R, SPATIAL_CC, SPATIAL_4C)}
"""Chain name -> chain, in catalogue order."""


def catalog() -> dict[str, Any]:
    """What ``GET /v1/chains`` answers: per chain, its design fields and location formats."""
    out = []
    for chain in CHAINS.values():
        fam = chain.family
        design = fam.design_model(chain.closed)
        out.append({
            "name": chain.name,
            "family": fam.name,
            "kind": "closed" if chain.closed else "open",
            "design_parameters": chain.n_params,
            "joints": list(fam.joint_names if not chain.closed else fam.joint_names[: fam.m]),
            "design_fields": {
                name: (f.description or "") for name, f in design.model_fields.items()
            },
            "design_schema": design.model_json_schema(),
            "location_formats": fam.location_formats,
        })
    return {"chains": out}


__all__ = ["CHAINS", "Chain", "ClosedChain", "Family", "OpenChain", "catalog"]
