"""Synthetic footage: an exact rigid-body simulator and a renderer with known truth."""
