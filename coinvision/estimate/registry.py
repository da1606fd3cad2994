"""The ψ estimators: one result type, one registry.

Every estimator of ψ is a function ``(EstimatorInputs) -> PsiEstimate`` registered under a
name with :func:`register_estimator`. :func:`coinvision.estimate.toss.estimate_toss` runs the
registered estimators in registration order (a later one may use an earlier one's result,
as the Berry phase uses the model fit's ω_N and M̂), reports each as ``psi_<name>`` and
``psi_<name>_ci95`` in summary.json, and ``EstimateConfig.psi_method`` may name any of them.

Adding an estimator (see ``docs/architecture.md``): write a module with the function,
decorated ``@register_estimator("name")``, and add the module's name to
:data:`BUILTIN_MODULES` (the one registration line).

Conventions: camera frame (``docs/conventions.md`` §1), rad, s; ψ ∈ [0, π] about M̂ oriented
by the rotation sense (``docs/conventions.md`` §3).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from coinvision.estimate.toss import EstimateConfig
    from coinvision.ingest.metadata import TossMeta
    from coinvision.measure.types import FrameMeasurement
    from coinvision.normals.candidates import FrameNormals
    from coinvision.normals.signs import SignResolution

__all__ = [
    "BUILTIN_MODULES",
    "EstimatorInputs",
    "PsiEstimate",
    "estimator_names",
    "estimators",
    "register_estimator",
    "unregister_estimator",
]

#: Modules whose import registers the built-in estimators, in the order they run.
BUILTIN_MODULES: tuple[str, ...] = (
    "coinvision.estimate.psi_plane",
    "coinvision.estimate.psi_model",
    "coinvision.estimate.psi_berry",
)


@dataclass(frozen=True)
class PsiEstimate:
    """One estimator's ψ.

    Parameters
    ----------
    name : str
        The estimator's registered name (summary.json ``psi_<name>``).
    psi : float
        ψ ∈ [0, π], rad (NaN when not ``ok``).
    ci95 : (float, float) or None
        Its 95% interval, rad; None when the estimator gives none.
    axis : numpy.ndarray or None
        (3,) M̂ in the camera frame that this ψ is measured about.
    ok : bool
        The estimate may be reported (converged, finite interval).
    warnings : tuple of str
        Lines for summary.json ``warnings``, in order.
    se : float
        The standard error behind ``ci95`` (rad), NaN if unknown.
    detail : object
        The estimator's own result (e.g. the plane fit or the precession fit), for later
        estimators and the report.
    """

    name: str
    psi: float
    ci95: tuple[float, float] | None
    axis: np.ndarray | None
    ok: bool
    warnings: tuple[str, ...] = ()
    se: float = float("nan")
    detail: Any = field(default=None, repr=False)

    def __bool__(self) -> bool:
        return self.ok


@dataclass(frozen=True)
class EstimatorInputs:
    """What an estimator sees: the kept frames of one toss, after sign resolution.

    ``normals`` (n, 3) the resolved heads normals (camera frame), ``t`` (n,) s, ``se``,
    ``se_tilt``, ``se_azimuth`` (n,) their angular standard errors (rad), ``weights`` (n,)
    1/se²; ``frames`` the kept frames' :class:`~coinvision.normals.candidates.FrameNormals`;
    ``measurements`` every frame's measurement; ``signs`` the sign resolution; ``meta`` the
    toss's metadata; ``config`` the estimate stage's settings; ``earlier`` the estimates
    already made, by name.
    """

    normals: np.ndarray
    t: np.ndarray
    se: np.ndarray
    se_tilt: np.ndarray
    se_azimuth: np.ndarray
    weights: np.ndarray
    frames: list[FrameNormals]
    measurements: list[FrameMeasurement]
    signs: SignResolution
    meta: TossMeta
    config: EstimateConfig
    earlier: dict[str, PsiEstimate] = field(default_factory=dict)


Estimator = Callable[[EstimatorInputs], PsiEstimate]
_REGISTRY: dict[str, Estimator] = {}


def register_estimator(name: str) -> Callable[[Estimator], Estimator]:
    """Decorator: register ``fn`` as the ψ estimator ``name`` (runs after those before it)."""
    if not name.isidentifier() or name == "auto":
        raise ValueError(f"estimator name must be an identifier other than 'auto', got {name!r}")

    def deco(fn: Estimator) -> Estimator:
        if name in _REGISTRY and _REGISTRY[name] is not fn:
            raise ValueError(f"a psi estimator named {name!r} is already registered")
        _REGISTRY[name] = fn
        return fn
    return deco


def unregister_estimator(name: str) -> None:
    """Remove the estimator ``name`` registered outside :data:`BUILTIN_MODULES` (tests,
    plug-ins); the built-ins cannot be removed (``plane`` is every choice's fallback)."""
    fn = _REGISTRY.get(name)
    if fn is not None and fn.__module__ in BUILTIN_MODULES:
        raise ValueError(f"{name!r} is a built-in psi estimator and cannot be removed")
    _REGISTRY.pop(name, None)


def estimators() -> dict[str, Estimator]:
    """The registered estimators by name, in the order they run (built-ins first)."""
    for mod in BUILTIN_MODULES:
        importlib.import_module(mod)
    return dict(_REGISTRY)


def estimator_names() -> tuple[str, ...]:
    """The registered estimators' names, in the order they run."""
    return tuple(estimators())
