"""Estimate: psi by plane fit, precession model and Berry phase; phi; p(psi) and intervals."""
