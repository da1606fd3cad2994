"""Batch: many tosses in parallel, per-toss p(psi) tables, resumable."""
