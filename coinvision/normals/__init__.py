"""Normals: Lemma-1 candidates per frame and sign resolution over time."""
