"""The measure stage's tuning parameters (one frozen, keyword-only dataclass)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True, kw_only=True)
class MeasureConfig:
    """How a frame is measured. Grey levels are on the 8-bit scale (0–255) whatever the input.

    Parameters
    ----------
    threshold : {"otsu", "adaptive"}
        Segmentation of the dark coin: one global Otsu threshold (default; the paper's), or a
        local mean threshold for uneven light (``adaptive_block_px``, ``adaptive_offset``).
    adaptive_block_px : int
        Side of the adaptive threshold's averaging window, px (odd); 0: half the image's
        smaller side. It must exceed the coin's diameter.
    adaptive_offset : float
        A pixel is dark if it is this many grey levels below its local mean.
    subpixel : bool
        Move edge points to the half-level crossing of the grey profile (default), instead of
        fitting the pixel-level contour (the paper's; ≈ 0.47 px inside the edge, docs/conventions.md
        §6).
    fit_method : {"refined", "direct"}
        Ellipse fit of the geometry core: the direct (Fitzgibbon) fit, or the direct fit
        refined to the orthogonal-distance optimum (default). With "refined", only the fit
        that carries the frame's normal is refined (unless ``refine_all``): the inner disk's;
        where no inner disk is found, the mid-plane ellipse (or, without a thickness model or
        edge-on, the silhouette's); and the silhouette's when its direct b/a is below
        ``refine_rim_below_ratio`` (near edge-on, where the direct fit is biased). The others
        (full closed outlines, where the two fits agree to ~1e-4 in b/a) stay direct.
    refine_all : bool
        Refine every fit (rim, mid-plane and inner disk), at about twice the cost.
    refine_rim_below_ratio : float
        See ``fit_method``.
    edge_on_ratio, face_on_ratio : float
        b/a of the rim below which a frame is flagged ``edge_on``, above which ``face_on``.
    max_rms_px, max_residual_px : float
        Residual test of an outline: its RMS and its largest orthogonal distance from the
        fitted ellipse, px. Above either the outline is not an ellipse (occluder, blur): the
        rim is flagged ``occluded_or_poor_fit`` and not fitted; an inner disk is dropped.
    min_solidity : float
        Area over convex-hull area of the coin's outline below which the coin is taken as
        occluded (a bite out of an ellipse lowers it).
    min_area_px : float
        Smallest dark component (area inside its outline, px²) taken for a coin.
    max_area_fraction : float
        Largest dark component, as a fraction of the image, taken for a coin (not background).
    hint_margin, hint_pad_px, hint_min_extent : float
        With a hint of where the coin is (``measure_frame(..., hint=)``), the coin is looked
        for first in a crop of half-size a·(1 + h/ρ + hint_margin) + hint_pad_px about the
        hint's centre (a: its major axis), and taken from there if its outline is clear of
        the crop's edges and spans at least hint_min_extent·2a.
    min_contrast : float
        Least difference between the coin's black and its surround (and between black and the
        painted white) for an edge or a disk to count.
    profile_half_width_px, profile_step_px : float
        Sub-pixel edge profiles span ±half width along the normal, sampled every step.
    rim_local_inside : bool
        Refine the rim's edge a second time with the grey level just inside each point (the
        shaded rim band's, where it forms the edge) instead of the face's black.
    rim_inside_offset_px : float
        How far inside the first-pass edge that level is sampled, px.
    rim_band_min_step : float
        The sampled level replaces black only where it exceeds black by this fraction of the
        edge's contrast (the band), not where it is the blur's tail or noise.
    inner_level : float
        The inner disk is segmented at black + inner_level·(white − black) inside the coin.
    edge_model_passes : int
        Passes of the painted disk's edge-model correction (with ``subpixel``): the edge
        measurement is run on an ideal sensor's image of the fitted ellipse and its error
        at each point taken out (:func:`coinvision.measure.inner._edge_model_correction`;
        thin ellipses near edge-on: b/a up to 0.004 high without); 0: off.
    edge_model_rim : bool
        Apply the edge model to the rim's silhouette too (the thick coin's silhouette,
        :func:`coinvision.measure.rim._rim_edge_model`), not only to the painted disk.
    edge_model_rim_band : bool
        The rim's edge model gives the silhouette's lit rim band (the coin's cylindrical
        edge beside the face seen) the level read from the image there
        (:func:`coinvision.measure.rim.rim_band`), not the face's dark one.
    edge_model_rim_max_px : float
        The rim's edge model only on silhouettes whose semi-major axis (the pixel outline's
        ellipse) is below this, px. Its effect on the silhouette's b/a falls about as 1/a:
        on an ideal sensor's images of thick coins, 0.0009–0.0013 at a = 28 px (0.05–0.08°
        of tilt), 0.0003–0.0008 at 40 px, 0.0001–0.0005 at 55 px (docs/camera.md, "The
        edge model"), against ≈ 1 ms of CPU a frame; ``inf``: at every size.
    min_inner_area_fraction : float
        Smallest white component, as a fraction of the rim ellipse's area, taken for the
        painted disk (0.25 for a ratio-0.5 disk; the marker dot is 0.01).
    min_white_fraction : float
        The painted white must be at least this fraction of the way from the coin's black to
        the frame's light level (Otsu's light class); the shaded rim band is not.
    inner_ratio_tolerance, inner_angle_tolerance : float
        The inner disk's b/a and major-axis angle (rad; not near face-on) must agree with the
        rim's within these: it lies in the same plane.
    marker_level : float
        The marker is segmented at black + marker_level·(white − black) in the black annulus.
    min_marker_area_px : float
        Smallest marker blob, px².
    marker_radius_ratio, marker_offset_ratio : float
        The painted marker's radius and its centre's distance from the face centre, over the
        coin's radius (the renderer's and the paper's coin: 0.1 and 0.75).
    marker_offset_tolerance : float
        A blob's mean normalised radius must be within this of ``marker_offset_ratio``.
    marker_area_range : (float, float)
        A blob's area must be within these multiples of the marker's expected image area
        π·marker_radius_ratio²·a·b.
    marker_min_spread, marker_max_spread : float
        Bounds on the standard deviation of a blob's pixels along and across its radius, in
        the face's normalised coordinates, as multiples of ``marker_radius_ratio`` (a disk has
        0.5 both ways).
    marker_max_elongation : float
        Largest ratio of those two spreads.
    marker_min_minor_px : float
        No marker is reported where its image's semi-minor axis (marker_radius_ratio·b) would
        be below this, px (near edge-on).
    mask_erosion_px : int
        Edge bands of this width are kept out of the inner-disk and marker searches.
    coin_thickness_ratio : float
        h/ρ of the coin (``Coin.thickness_ratio``; default the US half dollar's 2.15/15.3),
        used to fit the mid-plane ellipse ``rim_mid`` under the thick silhouette; 0: none.
        Set it from toss.json.
    midplane_iterations : int
        Most refits of the mid-plane ellipse (each un-thickens the outline with the last one;
        the iteration contracts by ≈ h/ρ a step).
    midplane_tol_px : float
        The mid-plane iteration stops when no parameter moves by more than this, px (θ as
        a·Δθ).
    background : {"auto", "model", "off"}
        Segmentation against a background model of the static camera's clip
        (:mod:`coinvision.measure.background`): ``auto`` uses it where it finds the coin in
        more of a subsample of frames than the threshold does, ``model`` always (unless the
        camera moves), ``off`` never.
    background_frames : int
        Frames (spread over the clip) the background's per-pixel median is taken over.
    background_max_changed : float
        Above this median fraction of the image differing from the background, the camera is
        taken as moving and the threshold is used (with a warning).
    unseen_level : float
        Against a background model, backdrop darker than this fraction of the model's
        median level (a dark object on a desk: nearly the coin's black) is where the coin's
        edge cannot be seen. A frame rejected otherwise is measured once more with the
        coin's outline taken through such backdrop and only the edge points clear of it
        fitted (:func:`coinvision.measure.coin._find_coin_unseen`); 0: never. The default
        0.4 keeps the coin's black (≈ 0.16 of a 185 backdrop) in front of such backdrop
        under ~0.4 of the flattened level, below Otsu's threshold.
    clutter_level : float
        A frame still rejected after the pass through backdrop darker than
        ``unseen_level`` is measured once more the same way with the backdrop darker than
        this fraction of the model's median level taken as unseen: mid-grey clutter (a pen
        of grey 90 or 140 on a 185 desk), in front of which the coin's grey rim band (35–110)
        has little contrast and the outline cuts into the coin or follows the clutter. The
        same arc, size and residual tests keep it. 0 (or at most ``unseen_level``): no such
        pass. The default 0.8 takes in the scenes study's desk clutter (up to 0.76 of its
        level) and not the desk itself (its texture reaches ≈ 0.87).
    unseen_touch : float
        Against a background model, a frame measured whole whose rim's edge points lie
        within ``profile_half_width_px`` + 1 px of backdrop darker than ``unseen_level``
        for at least this fraction of them is measured again through that backdrop (the
        pass above) and taken from there where that is kept: along such backdrop the
        outline's points are the object's edge or a blend of it with the coin's, and the
        whole fit, though it passes the residual test, is pulled off (on the scenes study's
        desk renders such frames' normals erred by 4–10 times their stated errors, with
        6–28 % of their points along such backdrop). The default 0.1 leaves alone the
        frames of a slow coin whose own dark lingers in the model (the accuracy study's
        toss 17 on a plain wall: 4–6 % of the points, where a refit of the rest moved ψ
        by 1e-6 rad and nothing was gained). 0: never.
    unseen_min_arc : float
        Such a frame is kept only where its edge points are seen over at least this
        fraction of the fitted silhouette's perimeter (in 36 equal bins of its eccentric
        anomaly), and where its face-plane ellipse's semi-major axis (the coin's radius in
        the image) is within ``unseen_max_size_change`` (relative) of the tracked coin's
        (the median of the last whole frames', :func:`coinvision.measure.frame.measure_frames`);
        else it stays rejected (a short arc fits a wrong, smaller ellipse as well as the
        right one; without a track the pass is not kept).
    unseen_max_size_change : float
        See ``unseen_min_arc``.
    size_track_tolerance : float
        Against a background model, a frame whose whole outline was fitted (not through dark
        backdrop, not edge-on) with a face-plane ellipse whose semi-major axis is off the
        coin's size about it by more than this (relative) is rejected
        (``occluded_or_poor_fit``): only a part of the coin was found (its outline cut where
        the coin crosses dark clutter, near edge-on), and the ellipse fitted to that part is
        not the coin's (a frame seen through dark backdrop is held to
        ``unseen_max_size_change`` the same way). The size about a frame is the median of the
        largest group agreeing within 3 % among the whole frames' axes within 30 frames
        either side (:func:`coinvision.measure.frame._reject_off_size`, once the clip is
        measured); the tracked size the rims seen through dark backdrop are judged against
        while measuring is that of the last 25 whole frames. On the scenes study's desk
        renders such parts were 0.25–0.7 of the coin's size and the majority of some
        stretches of frames; the median of the last 9 whole frames that was the tracked size
        before fell to 0.55 of the coin's. A perspective camera changes the size by well
        under 1 % a frame. 0: no such test.
    unseen_widen_below, unseen_se_factor : float
        The fits of a frame whose rim is seen over less than ``unseen_widen_below`` of its
        outline (and at least ``unseen_min_arc``) have their covariances multiplied by
        ``unseen_se_factor``² (the frame's normal's errors by the factor): on the scenes
        study's desk renders, where the edge points covered 40–60 % of the outline the
        normals erred by 3–4 times the fits' errors (root mean square, tilt), where they
        covered 60–100 % by 1.1–1.5 times, as the whole frames of the same tosses do; with
        the factor 3.5 the tilt errors of arcs of 30–40, 40–50 and 50–60 % are 1.04, 1.12
        and 1.13 times their stated errors (9, 18 and 21 frames of desk seeds 2, 12, 18, 19;
        the azimuth's 0.35–0.6).
    either_sign : bool
        Against a background model, with the coin's size tracked, a frame still rejected
        after every pass above is measured once more with the coin read in either sign
        (:func:`coinvision.measure.coin._find_coin_either_sign`): in front of clutter about
        as dark as its face (darker than ``clutter_level``) the coin's lit rim band is
        brighter than the backdrop and its face only a little darker, so no dark outline
        finds it; the flattened frame folded about the backdrop's level makes whatever
        differs from the backdrop dark. Kept where its outline runs along such clutter
        (at least ``unseen_touch`` of its points), it passes the residual tests, its
        face-plane semi-major axis is within ``unseen_max_size_change`` of the tracked size
        and it is not edge-on; its reason then starts "rim read in either sign"
        (docs/frames-csv.md). False: no such pass.
    either_sign_se_factor : float
        The fits of a frame read in either sign have their covariances multiplied by this
        factor squared (the normal's errors by the factor): on the scenes study's desk seed
        19 (16 such frames, the coin in front of a grey-35 disk, its face 30, its band's
        unlit side 35) their mid-plane ellipses' b and axis angle erred by 7.2 and 4.8
        times the fits' errors (median), the same toss's other frames by 1.1 and 0.5 times;
        with the factor 8 by 0.9 and 0.6 times. They are less accurate than whole frames
        (the folded edge's noise, the band's side that matches the backdrop): b/a off by
        0.0035, the angle by 0.0033 rad (median; the other frames 0.0010 and 0.0009).
    """

    threshold: Literal["otsu", "adaptive"] = "otsu"
    adaptive_block_px: int = 0
    adaptive_offset: float = 10.0
    subpixel: bool = True
    fit_method: Literal["refined", "direct"] = "refined"
    refine_all: bool = False
    refine_rim_below_ratio: float = 0.25
    edge_on_ratio: float = 0.15
    face_on_ratio: float = 0.97
    max_rms_px: float = 0.5
    max_residual_px: float = 2.0
    min_solidity: float = 0.8
    min_area_px: float = 80.0
    max_area_fraction: float = 0.5
    hint_margin: float = 0.25
    hint_pad_px: float = 6.0
    hint_min_extent: float = 0.55
    min_contrast: float = 40.0
    profile_half_width_px: float = 2.5
    profile_step_px: float = 0.5
    rim_local_inside: bool = True
    rim_inside_offset_px: float = 1.5
    rim_band_min_step: float = 0.1
    inner_level: float = 0.65
    edge_model_passes: int = 1
    edge_model_rim: bool = True
    edge_model_rim_band: bool = True
    edge_model_rim_max_px: float = 36.0
    min_inner_area_fraction: float = 0.06
    min_white_fraction: float = 0.6
    inner_ratio_tolerance: float = 0.1
    inner_angle_tolerance: float = 0.15
    marker_level: float = 0.25
    min_marker_area_px: float = 3.0
    marker_radius_ratio: float = 0.1
    marker_offset_ratio: float = 0.75
    marker_offset_tolerance: float = 0.2
    marker_area_range: tuple[float, float] = (0.5, 2.5)
    marker_min_spread: float = 0.25
    marker_max_spread: float = 0.9
    marker_max_elongation: float = 2.5
    marker_min_minor_px: float = 0.8
    mask_erosion_px: int = 2
    coin_thickness_ratio: float = 2.15 / 15.3
    midplane_iterations: int = 10
    midplane_tol_px: float = 1e-3
    background: Literal["auto", "model", "off"] = "auto"
    background_frames: int = 12
    background_max_changed: float = 0.15
    unseen_level: float = 0.4
    clutter_level: float = 0.8
    unseen_touch: float = 0.1
    unseen_min_arc: float = 0.3
    unseen_max_size_change: float = 0.03
    size_track_tolerance: float = 0.1
    unseen_widen_below: float = 0.6
    unseen_se_factor: float = 3.5
    either_sign: bool = True
    either_sign_se_factor: float = 8.0

    def __post_init__(self) -> None:
        if self.threshold not in ("otsu", "adaptive"):
            raise ValueError(f"threshold must be 'otsu' or 'adaptive', got {self.threshold!r}")
        if self.fit_method not in ("refined", "direct"):
            raise ValueError(f"fit_method must be 'refined' or 'direct', got {self.fit_method!r}")
        if not 0 <= self.edge_on_ratio < self.face_on_ratio <= 1:
            raise ValueError("need 0 <= edge_on_ratio < face_on_ratio <= 1")
        if self.adaptive_block_px and (self.adaptive_block_px < 3
                                       or self.adaptive_block_px % 2 == 0):
            raise ValueError("adaptive_block_px must be 0 or an odd number >= 3")
        for name in ("max_rms_px", "max_residual_px", "min_area_px", "min_contrast",
                     "profile_half_width_px", "profile_step_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        for name in ("min_solidity", "max_area_fraction", "inner_level", "marker_level",
                     "min_inner_area_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1]")
        if not 0 <= self.coin_thickness_ratio < 2:
            raise ValueError("coin_thickness_ratio must be in [0, 2)")
        if self.background not in ("auto", "model", "off"):
            raise ValueError(f"background must be 'auto', 'model' or 'off', "
                             f"got {self.background!r}")
        if self.background_frames < 5:
            raise ValueError("background_frames must be >= 5")
        if not 0 <= self.unseen_level < 1:
            raise ValueError("unseen_level must be in [0, 1)")
        if not 0 <= self.unseen_touch <= 1:
            raise ValueError("unseen_touch must be in [0, 1]")
        if not 0 <= self.clutter_level < 1:
            raise ValueError("clutter_level must be in [0, 1)")
        if not 0 < self.unseen_min_arc <= 1:
            raise ValueError("unseen_min_arc must be in (0, 1]")
        if not 0 <= self.size_track_tolerance < 1:
            raise ValueError("size_track_tolerance must be in [0, 1)")
        if not self.either_sign_se_factor >= 1:
            raise ValueError("either_sign_se_factor must be >= 1")
        if not (self.unseen_se_factor >= 1 and 0 <= self.unseen_widen_below <= 1):
            raise ValueError("need unseen_se_factor >= 1 and unseen_widen_below in [0, 1]")
        if self.mask_erosion_px < 0:
            raise ValueError("mask_erosion_px must be >= 0")
        if int(self.edge_model_passes) != self.edge_model_passes or self.edge_model_passes < 0:
            raise ValueError("edge_model_passes must be an integer >= 0")
        if not self.edge_model_rim_max_px > 0:
            raise ValueError("edge_model_rim_max_px must be > 0")


DEFAULT_CONFIG = MeasureConfig()
