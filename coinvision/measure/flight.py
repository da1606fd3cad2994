"""The flight window of a whole clip: from the release to the catch, or out of the frame.

A camera clip starts before the release (the coin held in a hand) and ends after the catch.
Only the free flight obeys the motion the estimates fit, so :func:`find_flight` finds it from
the per-frame measurements alone:

1. the frames whose rim was measured (``usable``) are grouped into runs, two usable frames
   belonging to one run when at most ``max_gap`` frames apart (edge-on or briefly poorly
   fitted frames inside the flight);
2. a usable frame in which the coin has not moved since the previous usable frame (its rim's
   centre by less than ``static_fraction`` of its major axis and its b/a by less than
   ``static_ratio``, per frame) is a coin at rest (held, or lying) and ends a run; a coin
   spinning in flight changes its b/a or moves in nearly every frame;
3. runs parted only by rejected frames (none cut by the border or empty) are joined (the
   coin crossing a backdrop as dark as itself); the flight is the run of moving frames with
   the most usable frames (at least ``min_frames``); its first and last usable frames are
   the window, stretched to the clip's first (last) frame over the rejected frames before
   (after) it where they are at most ``max_gap``, none of them cut by the border or empty
   (a clip that starts or ends in flight), else over those through which the coin's outline
   (a frame rejected as a poor fit) moves or turns (a thick coin near edge-on, a coin
   crossing a backdrop as dark as itself; :func:`_flight_extent`);
4. how it ended: ``clip_end`` when the window reaches the clip's last frame (or only
   unreadable frames follow), ``left_frame`` when the next frame's coin is cut by the image
   border or gone while the rim's track, extrapolated one frame, comes within one semi-major
   axis (+ 2 px) of the border and what the border cuts there is not larger than the coin
   can be (a hand holding it), else ``catch``.

Frames outside the window are flagged ``not_in_flight`` (:func:`mark_outside`) and not used.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from coinvision.measure.types import FrameMeasurement

#: A dark component cut by the border right after the flight, larger than this times π·a²
#: (a: the median semi-major axis of the flight's last frames; the coin's silhouette, band
#: included, is at most ≈ 1.15·π·a² for the thickest coins, h/ρ ≤ 0.15), is a hand with the
#: coin: a catch.
_HAND_AREA = 1.25


@dataclass(frozen=True, kw_only=True)
class FlightConfig:
    """How the flight window is found (module docstring).

    Parameters
    ----------
    max_gap : int
        Most frames between two usable frames of one run.
    min_frames : int
        Fewest usable frames of a flight.
    static_fraction, static_ratio : float
        A frame whose rim's centre moved by less than ``static_fraction`` of its major axis
        and whose b/a changed by less than ``static_ratio`` per frame since the previous
        usable frame shows a coin at rest.
    """

    max_gap: int = 10
    min_frames: int = 5
    static_fraction: float = 0.03
    static_ratio: float = 0.003


@dataclass(frozen=True)
class Flight:
    """The flight window (summary.json ``flight``).

    Attributes
    ----------
    first_frame, last_frame : int
        The first and last frame of the free flight with the coin measured.
    release_t, end_t : float
        Their times, s.
    end : {"catch", "left_frame", "clip_end"}
        How the flight ended in the clip.
    """

    first_frame: int
    last_frame: int
    release_t: float
    end_t: float
    end: str

    def to_dict(self) -> dict[str, Any]:
        """summary.json's ``flight``."""
        return dataclasses.asdict(self)


def _runs(frames: list[int], max_gap: int) -> list[list[int]]:
    """Positions in ``frames`` (sorted frame indices) grouped into runs."""
    runs: list[list[int]] = []
    for i, f in enumerate(frames):
        if runs and f - frames[runs[-1][-1]] <= max_gap + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return runs


def _flight_extent(seq: list[FrameMeasurement], edge: FrameMeasurement,
                  cfg: FlightConfig, a_ref: float) -> int:
    """How many of the frames ``seq``, in order away from the usable frame ``edge`` that
    ends the flight's run (toward the clip's first or last frame), still belong to the
    flight.

    All of them where they are at most ``max_gap``, none usable, cut by the border or empty
    (a clip that starts or ends in flight). Else those up to the last frame through which
    the coin's outline (``FrameMeasurement.outline`` of a frame rejected as a poor fit, or a
    usable frame's rim) is seen moving or turning (its centroid or area, with the thresholds
    of a coin at rest, :func:`find_flight`, for a coin of semi-major axis ``a_ref``, px),
    with at most ``max_gap`` frames in a row without
    one (the coin lost against a backdrop as dark as itself, or joined for a frame or two to
    the hand that is about to catch it, cut by the border): a thick coin seen near edge-on
    over many frames fails the residual test, as does a coin
    crossing a dark object; a coin held or lying still neither moves nor turns, and a hand
    reaching in from the image's edge cuts the outline by the border."""
    if len(seq) <= cfg.max_gap and not any(
            m.usable or m.flags & {"touches_border", "no_coin"} for m in seq):
        return len(seq)
    e = edge.rim.ellipse  # type: ignore[union-attr]
    disk = np.pi * a_ref * a_ref

    def seen(m: FrameMeasurement) -> tuple[float, float, float, int] | None:
        if "touches_border" in m.flags:
            return None
        if m.usable:      # the coin measured again (a run too short, or parted by a gap)
            r = m.rim.ellipse  # type: ignore[union-attr]
            return (r.cx, r.cy, np.pi * r.a * r.b, m.frame)
        return None if m.outline is None else (*m.outline, m.frame)

    def moved(p: tuple[float, float, float, int], q: tuple[float, float, float, int]) -> bool:
        dk = max(abs(q[3] - p[3]), 1)
        return bool(np.hypot(q[0] - p[0], q[1] - p[1]) / dk >= cfg.static_fraction * a_ref
                    or abs(q[2] - p[2]) / disk / dk >= cfg.static_ratio)

    obs = [seen(m) for m in seq]
    prev = (e.cx, e.cy, np.pi * e.a * e.b, edge.frame)
    n, lost = 0, 0
    for i, o in enumerate(obs):
        if o is None:       # lost, or cut by the border (the coin grazing the hand)
            lost += 1
            if lost > cfg.max_gap:
                break
            continue
        lost = 0
        # at rest from here on: still over the next two steps outward (the held pose just
        # before the release moved only once, into the flight; a flying coin's outline can
        # stall for one step); the clip's last frame: moved since the frame toward the run
        if i + 1 == len(obs):
            if not moved(prev, o):
                break
        else:
            nxt = obs[i + 1]
            nxt2 = obs[i + 2] if i + 2 < len(obs) else None
            if nxt is not None and not moved(o, nxt) and (
                    nxt2 is None or not moved(nxt, nxt2)):
                break
        prev = o
        n = i + 1
    return n


def measurements_between(measurements: list[FrameMeasurement], k0: int, k1: int
                         ) -> list[FrameMeasurement]:
    """The measurements of frames strictly between frames ``k0`` and ``k1``."""
    return [m for m in measurements if k0 < m.frame < k1]


def find_flight(measurements: list[FrameMeasurement], *, image_size: tuple[int, int],
                config: FlightConfig | None = None) -> Flight | None:
    """The flight window of a clip, or None if it has none (module docstring).

    Parameters
    ----------
    measurements : list of FrameMeasurement
        One per frame of the clip, in order.
    image_size : (int, int)
        (width, height) of the frames, px.
    config : FlightConfig
    """
    cfg = config or FlightConfig()
    use = [m for m in measurements if m.usable]
    if len(use) < cfg.min_frames:
        return None
    ell = [m.rim.ellipse for m in use]  # type: ignore[union-attr]
    frames = np.array([m.frame for m in use])
    cen = np.array([[e.cx, e.cy] for e in ell])
    ratio = np.array([e.axis_ratio for e in ell])
    major = np.array([e.a for e in ell])
    dk = np.maximum(np.diff(frames), 1)
    moved = (np.hypot(*np.diff(cen, axis=0).T) / dk >= cfg.static_fraction * major[1:]) | (
        np.abs(np.diff(ratio)) / dk >= cfg.static_ratio)
    # a frame moves if it moved since the previous usable frame (the first: toward the next)
    moving = np.concatenate((moved[:1], moved)) if len(moved) else np.zeros(1, bool)
    keep = [i for i in range(len(use)) if moving[i]]
    runs = [[keep[i] for i in run] for run in _runs([int(frames[i]) for i in keep], cfg.max_gap)]
    # runs parted only by rejected frames inside the image (the coin crossing a backdrop as
    # dark as itself) are one flight; a coin at rest, cut by the border or gone parts them
    merged: list[list[int]] = []
    for run in runs:
        if merged:
            k0, k1 = use[merged[-1][-1]].frame, use[run[0]].frame
            between = measurements_between(measurements, k0, k1)
            if not any(m.usable or m.flags & {"touches_border", "no_coin"} for m in between):
                merged[-1] = merged[-1] + run
                continue
        merged.append(run)
    best: list[int] | None = None
    for run in merged:
        if len(run) >= cfg.min_frames and (best is None or len(run) > len(best)):
            best = run
    if best is None:
        return None
    first, last = use[best[0]], use[best[-1]]
    # a clip that starts (ends) in flight: the rejected frames before (after) the run, none
    # of them cut by the border (a hand reaching in, the coin leaving), belong to it if they
    # are a few, or if the coin's outline is seen moving or turning through them
    # the coin's size for the thresholds: the run's median semi-major axis (an edge-on
    # frame's fit at either end can be far off)
    clear_a = [major[i] for i in best if "edge_on" not in use[i].flags]
    a_ref = float(np.median(clear_a if clear_a else [major[i] for i in best]))
    before = [m for m in measurements if m.frame < first.frame][::-1]
    k = _flight_extent(before, first, cfg, a_ref)
    if k:
        first = before[k - 1]
    tail_after = [m for m in measurements if m.frame > last.frame]
    k = _flight_extent(tail_after, last, cfg, a_ref)
    if k:
        last = tail_after[k - 1]
    after = [m for m in measurements if m.frame > last.frame]
    if not after or all("unreadable" in m.flags for m in after):
        end = "clip_end"
    else:
        nxt = after[0]
        width, height = image_size
        # the track's last frames (edge-on centres are poor: left out where others remain),
        # a straight line through them extrapolated to the next frame
        tail = [use[i] for i in best[-6:]]
        clear = [m for m in tail if "edge_on" not in m.flags]
        tail = clear if len(clear) >= 2 else tail
        e = tail[-1].rim.ellipse  # type: ignore[union-attr]
        cu, cv = e.cx, e.cy
        if len(tail) >= 2:
            kk = np.array([m.frame for m in tail], float)
            uv = np.array([[m.rim.ellipse.cx, m.rim.ellipse.cy] for m in tail])  # type: ignore[union-attr]
            cu = float(np.polyval(np.polyfit(kk, uv[:, 0], 1), nxt.frame))
            cv = float(np.polyval(np.polyfit(kk, uv[:, 1], 1), nxt.frame))
        r = e.a + 2.0      # the coin's reach, px (its silhouette is within a of the centre)
        near_border = cu - r < 0 or cv - r < 0 or cu + r > width - 1 or cv + r > height - 1
        gone = bool(nxt.flags & {"touches_border", "no_coin"})
        # what the border cuts next is larger than the whole coin could be: the hand with it
        a_ref = float(np.median([m.rim.ellipse.a for m in tail]))  # type: ignore[union-attr]
        hand = ("touches_border" in nxt.flags and nxt.outline is not None
                and nxt.outline[2] > _HAND_AREA * np.pi * a_ref * a_ref)
        end = "left_frame" if gone and near_border and not hand else "catch"
    return Flight(first.frame, last.frame, float(first.t), float(last.t), end)


def mark_outside(measurements: list[FrameMeasurement], flight: Flight
                 ) -> list[FrameMeasurement]:
    """The measurements with the frames outside the flight flagged ``not_in_flight`` (their
    fits are kept for frames.csv, but they are no longer usable)."""
    out = []
    for m in measurements:
        if flight.first_frame <= m.frame <= flight.last_frame:
            out.append(m)
        else:
            why = "outside the flight window"
            out.append(dataclasses.replace(m, flags=m.flags | {"not_in_flight"},
                                           reason="; ".join(filter(None, (m.reason, why)))))
    return out
