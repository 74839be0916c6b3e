"""Planar chains projected onto the sphere: the approximately bi-invariant metric."""
