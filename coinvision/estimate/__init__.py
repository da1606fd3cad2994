"""Estimate: psi by plane fit, precession model and Berry phase; phi; p(psi) and intervals.

Entry point: :func:`estimate_toss` (measurements → :class:`TossEstimate`), configured by
:class:`EstimateConfig`.
"""

from coinvision.estimate.toss import EstimateConfig, TossEstimate, estimate_toss

__all__ = ["EstimateConfig", "TossEstimate", "estimate_toss"]
