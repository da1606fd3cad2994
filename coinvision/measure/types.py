"""The result of measuring one frame (the measure stage's output, the normals stage's input)."""

from __future__ import annotations

from dataclasses import dataclass, field

from coinvision.geometry.ellipse import EllipseFit

# Flags a frame can carry (docs/conventions.md §2, issue 4). A frame with any of REJECTING_FLAGS is
# not used
# (and has no rim fit, except a not_in_flight frame).
FLAGS = (
    "no_coin",             # no plausible coin component in the frame
    "touches_border",      # the coin's component is cut by the image border
    "occluded_or_poor_fit",  # the outline is not an ellipse (residual test): occluder, blur
    "edge_on",             # b/a below the edge-on threshold: face unknown, thickness matters
    "face_on",             # b/a above the face-on threshold: tilt direction undefined
    "inner_missing",       # the painted inner disk was not found (tails, edge-on, or lost)
    "unreadable",          # the frame could not be decoded
    "not_in_flight",       # outside the clip's flight window (held, caught): fits kept, unused
)
REJECTING_FLAGS = frozenset({"no_coin", "touches_border", "occluded_or_poor_fit", "unreadable",
                             "not_in_flight"})


@dataclass(frozen=True)
class FrameMeasurement:
    """What one frame shows of the coin.

    Parameters
    ----------
    frame : int
        Index of the frame in the clip.
    t : float
        Time of the frame, s (the camera's clock where the file has one, else frame / fps).
    rim, inner : EllipseFit or None
        Fits of the coin's silhouette (black rim) and of the painted white inner disk, in
        the convention of docs/conventions.md §1; None where not measured.
    marker_uv : tuple of float or None
        Image position (u, v), px, of the orientation marker (mid-grey dot), if seen.
    heads_visible : bool or None
        True if the painted (heads) face is seen (inner disk or marker found), False if the
        coin is seen face-on enough that a painted face would show but none does, None if
        undecidable (e.g. edge-on).
    flags : frozenset of str
        Subset of ``FLAGS``.
    rim_mid : EllipseFit or None
        The coin's mid-plane circle's ellipse: the silhouette refitted with the coin's
        thickness modelled (its outline is that ellipse ⊕ a segment of half-length
        (h/2ρ)·a·sin β along the minor axis). The silhouette fit ``rim`` overstates b by
        ≈ (h/2)·s·sin β and a by 1–8 % as the tilt grows; ``rim_mid`` does not. None if the
        thickness is taken as 0, or the frame is edge-on or unusable.
    reason : str
        Why a flag was set or a fit dropped, in words (e.g. ``"rim rms 0.9 px > 0.5"``);
        empty when there is nothing to say.
    outline : tuple of float or None
        Of a frame rejected as ``occluded_or_poor_fit``: the dark outline taken for the coin,
        as ``touches_border``: the largest dark component cut by the border; its centroid
        (u, v), px, and area, px² (the flight window follows a coin that moves or turns
        through poorly fitted frames, and tells a catching hand from the coin leaving the
        image by the size of what the border cuts, :mod:`coinvision.measure.flight`); None
        otherwise.
    """

    frame: int
    t: float
    rim: EllipseFit | None = None
    inner: EllipseFit | None = None
    marker_uv: tuple[float, float] | None = None
    heads_visible: bool | None = None
    flags: frozenset[str] = field(default_factory=frozenset)
    reason: str = ""
    rim_mid: EllipseFit | None = None
    outline: tuple[float, float, float] | None = None

    @property
    def usable(self) -> bool:
        """True if the rim was fitted and no rejecting flag is set."""
        return self.rim is not None and not (self.flags & REJECTING_FLAGS)
