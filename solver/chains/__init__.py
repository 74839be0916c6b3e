"""The chain registry: every chain type by name, and the catalogue clients read."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from solver.chains.planar import PLANAR_4R, PLANAR_RR
from solver.chains.projected.family import PROJECTED_4R, PROJECTED_RR
from solver.chains.protocol import Chain, ClosedChain, Family, OpenChain
from solver.chains.slider import PLANAR_PR, PLANAR_PRRP, PLANAR_RP, PLANAR_RRPR, PLANAR_RRRP
from solver.chains.spatial import SPATIAL_4C, SPATIAL_CC
from solver.chains.spherical import SPHERICAL_4R, SPHERICAL_RR

CHAINS: dict[str, Chain] = {c.name: c for c in (
    PLANAR_RR, PLANAR_4R, PLANAR_PR, PLANAR_RP, PLANAR_RRRP, PLANAR_RRPR, PLANAR_PRRP,
    SPHERICAL_RR, SPHERICAL_4R, SPATIAL_CC, SPATIAL_4C)}
"""Chain name -> chain, in catalogue order."""

# Approximately bi-invariant metrics (docs/metric.md): planar chains projected onto the sphere;
# a spherical chain's own metric is bi-invariant on SO(3) already.  Spatial chains have none.
PLANAR_RR.metrics["bi_invariant"] = PROJECTED_RR
PLANAR_4R.metrics["bi_invariant"] = PROJECTED_4R
SPHERICAL_RR.metrics["bi_invariant"] = SPHERICAL_RR
SPHERICAL_4R.metrics["bi_invariant"] = SPHERICAL_4R


@dataclass(frozen=True)
class ChainGroup:
    """A request's ``chain`` that tries several chains of one family on the same task and
    ranks their solutions together, each naming its own chain
    (:class:`solver.synthesis.task.TaskGroup`)."""

    name: str
    members: tuple[Chain, ...]
    description: str

    @property
    def family(self) -> Family:
        return self.members[0].family

    @property
    def closed(self) -> bool:
        return all(c.closed for c in self.members)

    @property
    def bound_fields(self) -> tuple[str, ...]:
        """The bounds every member has (a request's bounds apply to each)."""
        return tuple(b for b in self.members[0].bound_fields if all(b in c.bound_fields for c in self.members))

    @property
    def start_seconds(self) -> float:
        return max(c.start_seconds for c in self.members)

    @property
    def metrics(self) -> dict[str, Chain]:
        """The metrics every member has (``options.metric``), by the first member's chains."""
        first = self.members[0].metrics
        return {m: first[m] for m in first if all(m in c.metrics for c in self.members)}


GROUPS: dict[str, ChainGroup] = {g.name: g for g in (
    ChainGroup("planar_four_bar", (PLANAR_4R, PLANAR_RRRP, PLANAR_RRPR, PLANAR_PRRP),
               "every planar four-bar: the 4R and the slider four-bars, from one pool of fitted dyads"),
)}
"""Group name -> the chains a request of that name runs."""


def chain_or_group(name: str) -> Chain | ChainGroup:
    """The chain or the group of chains a request's ``chain`` names (KeyError if neither)."""
    return CHAINS[name] if name in CHAINS else GROUPS[name]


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
    groups = [{"name": g.name, "chains": [c.name for c in g.members], "description": g.description,
               "bounds": list(g.bound_fields)} for g in GROUPS.values()]
    return {"chains": out, "groups": groups}


__all__ = ["CHAINS", "GROUPS", "Chain", "ChainGroup", "ClosedChain", "Family", "OpenChain", "catalog",
           "chain_or_group"]
