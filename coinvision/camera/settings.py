"""Settings of the focal-length estimate and the one-frame tilt decision.

"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DEFAULT_FOCAL_CONFIG", "FocalLengthConfig"]


@dataclass(frozen=True, kw_only=True)
class FocalLengthConfig:
    """Tuning of :func:`estimate_focal_length` and :func:`resolve_tilt` (keyword-only).

    Parameters
    ----------
    centre_sigma_px : float
        Nominal standard error of an ellipse's centre coordinates, px, used where no
        covariance is given (an :class:`~coinvision.geometry.ellipse.EllipseFit` brings its
        own).
    axis_sigma_px : float
        Nominal standard error of the semi-major axis a, px; θ gets axis_sigma_px / a rad.
    ratio_sigma : float
        Nominal standard error of b/a.
    f_range : (float, float)
        Search range of f in units of L (the largest distance of an ellipse centre from the
        principal point); above its upper end the camera counts as orthographic.
    grid_points : int
        Log-spaced values of f tried before the bounded refinement.
    outlier_z : float
        Frames whose standardised residual √χ² exceeds this (times a robust scale, at least 1)
        are rejected.
    max_iter : int
        Most rounds of outlier rejection.
    ratio_tolerance : float
        Frames whose measured radius ratio (:class:`PairPencil`) is off the known one by more
        than this are rejected as inconsistent pairs.
    orthographic_z : float
        1/f not significantly above 0 (ĝ < orthographic_z·se(ĝ), g = 1/f) ⇒ "orthographic":
        f is reported as ``inf`` with the lower bound 1/(max(ĝ, 0) + orthographic_z·se).
    tilt_z : float
        Only frames whose tilt the pair resolves (|z| ≥ tilt_z, :func:`resolve_tilt`) enter
        the estimate, the pose being chosen by that tilt; with fewer than ``min_frames`` such
        frames the perspective is not detectable: "orthographic".
    min_frames : int
        Fewest usable frames for an estimate.
    centre_bias_px : float
        A displacement of the measured image of the circles' centre, px, that the frames
        share and that does not average out over them, for the estimate's model error
        (``FocalLengthEstimate.se_model_f_px``): the same 0.25 px as the rim normals' outline
        floor (``PerspectiveConfig.rim_floor_px``), the size of the silhouette's shading bias
        (its edge sits up to ½ px inside the outline on a lit rim band's side); not tuned
        against renders. docs/camera.md, "The estimated focal length".
    """

    centre_sigma_px: float = 0.05
    axis_sigma_px: float = 0.05
    ratio_sigma: float = 0.001
    f_range: tuple[float, float] = (0.2, 300.0)
    grid_points: int = 24
    outlier_z: float = 3.5
    max_iter: int = 5
    ratio_tolerance: float = 0.05
    orthographic_z: float = 2.0
    tilt_z: float = 3.0
    min_frames: int = 3
    centre_bias_px: float = 0.25


DEFAULT_FOCAL_CONFIG = FocalLengthConfig()
