"""The start face read from the footage: which face points up in the first flight frames.

τ = N·K (N the resolved heads normal, K the up direction, both in the camera frame) is
positive when heads is up (``docs/conventions.md`` §4). At the release the face up is the
sign of τ in the first frames of the flight: τ of the first used frame (or the median of the
first ``n_frames``) at or after the release (or after the clip's start when the release time is not
known). This is the start face only when the clip holds the release; a clip that starts in
mid-flight shows the face up at its first frame instead, so the value is reported with the
frame it was read at.

The sign of τ is only as good as the normal's sign. It is not read (None, with a note) when
the sign resolution left the face or the tilt unresolved (the normal may be the true one
turned by π about the line of sight, which flips τ), or when the coin is nearly edge-on to
the up direction (|τ| below ``min_abs_tau``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def observed_start_face(frames: np.ndarray, times: np.ndarray, normals: np.ndarray,
                        used: np.ndarray, up: Sequence[float], *,
                        unresolved: Sequence[str] = (), release_t: float | None = None,
                        n_frames: int = 1, min_abs_tau: float = 0.05) -> dict[str, Any]:
    """The face up at the first flight frames.

    Parameters
    ----------
    frames : array of int, shape (n,)
        Frame indices of the normals.
    times : array of float, shape (n,)
        Their clip times, s.
    normals : array, shape (n, 3)
        Resolved heads normals (camera frame).
    used : array of bool, shape (n,)
        Frames whose normal entered the estimates (only these are read).
    up : sequence of 3 floats
        The up direction K (camera frame).
    unresolved : sequence of str
        The sign resolution's unresolved symmetries (``face: …``, ``tilt: …``, ``mirror: …``).
    release_t : float, optional
        Clip time of the release, s (None: not known; the first used frames are read).
    n_frames : int
        Frames whose median τ decides (default 1: the first; the normal turns by
        a twelfth of a turn in three frames of a 38 rev/s toss at 600 fps, so later frames
        would read a later face).
    min_abs_tau : float
        Smallest |median τ| that decides (default 0.05, about 3° from edge-on).

    Returns
    -------
    dict
        ``start_face_observed`` (``heads`` | ``tails`` | None), ``start_face_observed_frame``
        (the first frame read, or None), ``start_face_observed_tau`` (median τ, or None),
        ``start_face_observed_note`` (how it was read, or why not).
    """
    out: dict[str, Any] = {"start_face_observed": None, "start_face_observed_frame": None,
                           "start_face_observed_tau": None, "start_face_observed_note": ""}
    blocking = [u.split(":")[0] for u in unresolved
                if u.split(":")[0].strip() in ("face", "tilt")]
    if blocking:
        out["start_face_observed_note"] = ("not read: the sign resolution left the "
                                           f"{' and '.join(blocking)} unresolved")
        return out
    frames = np.asarray(frames)
    times = np.asarray(times, dtype=float)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    ok = np.asarray(used, dtype=bool) & np.all(np.isfinite(n), axis=1)
    if release_t is not None:
        ok &= times >= release_t - 1e-9
    k = np.asarray(up, dtype=float)
    if not ok.any() or not np.all(np.isfinite(k)):
        out["start_face_observed_note"] = "not read: no resolved normal in the flight"
        return out
    order = np.argsort(times[ok], kind="stable")[:n_frames]
    tau = (n[ok] @ k)[order]
    med = float(np.median(tau))
    first = int(frames[ok][order[0]])
    out["start_face_observed_frame"] = first
    out["start_face_observed_tau"] = med
    where = "after the release" if release_t is not None else "(the clip's first flight frames)"
    if abs(med) < min_abs_tau:
        out["start_face_observed_note"] = (f"not read: the coin is edge-on to the up direction "
                                           f"at frame {first} (tau = {med:.3f})")
        return out
    out["start_face_observed"] = "heads" if med > 0 else "tails"
    out["start_face_observed_note"] = (f"median tau = N.K of the {order.size} first used "
                                       f"frames from frame {first} {where}")
    return out


def start_face_fields(summary: dict[str, Any], estimate: Any, times: Mapping[int, float],
                      recorded: str | None) -> tuple[dict[str, Any], list[str]]:
    """summary.json's ``start_face_observed*`` fields of one toss, and its warnings.

    Parameters
    ----------
    summary : dict
        The summary being built (``sign_resolution``, ``flight`` read where present).
    estimate : TossEstimate or None
        The toss's estimates (``frames``, ``normals``, ``used``, ``up``).
    times : mapping of int to float
        Clip time of each frame index, s.
    recorded : str or None
        toss.json's ``start_face``.
    """
    if estimate is None:
        return ({"start_face_observed": None, "start_face_observed_frame": None,
                 "start_face_observed_tau": None,
                 "start_face_observed_note": "not read: the toss was not analysed"}, [])
    sr = summary.get("sign_resolution") or {}
    flight = summary.get("flight") or {}
    frames = np.asarray(estimate.frames, dtype=int)
    ft = np.array([times.get(int(f), np.nan) for f in frames], dtype=float)
    fields = observed_start_face(frames, ft, estimate.normals, estimate.used, estimate.up,
                                 unresolved=sr.get("unresolved") or (),
                                 release_t=flight.get("release_t"))
    warnings = []
    obs = fields["start_face_observed"]
    if recorded and obs and recorded != obs:
        warnings.append(f"start_face: toss.json says {recorded}, the footage shows {obs} up "
                        f"from frame {fields['start_face_observed_frame']} (if the release is "
                        "in the clip, one of them is wrong)")
    return fields, warnings
