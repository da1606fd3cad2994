"""Physics of the tossed coin: inertia, the precession model, the probability p(psi)."""
