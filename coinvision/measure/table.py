"""The measure stage's per-frame table (the measurement columns of frames.csv).

One row per frame, in frame order; ``frame`` is the frame's index in the clip. Lengths in px,
angles in rad, ellipses in the convention of docs/conventions.md §1 (u right, v down, origin at the
top-left
pixel's centre; a ≥ b; θ ∈ [0, π) from +u toward +v). NaN (written empty) where not measured.

======================  =====================================================================
column                  meaning
======================  =====================================================================
frame                   index of the frame in the clip
t                       time, s (the camera's clock where the file has one, else frame / fps)
used                    True if the rim was fitted and no rejecting flag is set
flags                   the frame's flags, ``;``-joined, sorted (empty: none)
reason                  why a flag was set or a fit dropped, in words
heads_visible           True / False / empty (undecidable, e.g. edge-on)
rim_cx, rim_cy          centre of the rim (silhouette) ellipse, px
rim_a, rim_b            its semi-major and semi-minor axes, px
rim_theta               its major axis's angle, rad, [0, π)
rim_rms                 RMS orthogonal distance of its edge points from it, px
rim_se_ratio            standard error of its b/a
rim_se_theta            standard error of its θ, rad
rim_n                   number of edge points fitted
inner_cx … inner_n      the same for the painted inner disk
mid_cx … mid_theta      the coin's mid-plane ellipse (thickness modelled, ``rim_mid``), px/rad
marker_u, marker_v      the orientation marker's centroid, px
(the cal_ columns compare the inner disk with mid_ where measured, else with rim_)
cal_offset_px           distance between the inner and rim centres, px
cal_offset_major_px     that offset along the rim's major axis (cos θ, sin θ), px
cal_offset_minor_px     along the rim's minor axis (−sin θ, cos θ), px, signed
cal_offset_expected_px  |minor offset| expected orthographically from the thickness, px
cal_offset_excess_px    |cal_offset_minor_px| − cal_offset_expected_px (perspective), px
cal_ratio_diff          rim b/a − inner b/a
cal_ratio_diff_expected its orthographic value from the thickness, (h/2ρ)·sin β
cal_theta_diff          inner θ − rim θ, wrapped to [−π/2, π/2), rad
cal_major_ratio         inner a / rim a (the painted radius ratio, orthographically)
======================  =====================================================================

The normals stage adds ``nx``, ``ny``, ``nz`` (frames.csv, docs/contract.md). See
docs/frames-csv.md.

frames.csv is written by :func:`format_csv` from the rows of :func:`measurement_rows` (plus
the normals' columns), without pandas: the same bytes as the DataFrame's
``to_csv(index=False, float_format="%.6g")``, which :func:`measurements_table` returns for
the figures and for interactive use (pandas is imported there, not on import of this module).
"""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import TYPE_CHECKING, Any

from coinvision.geometry.ellipse import EllipseFit
from coinvision.measure.calibration import frame_calibration
from coinvision.measure.types import FrameMeasurement
from coinvision.physics.coin import US_HALF_DOLLAR

if TYPE_CHECKING:
    import pandas as pd

_NAN = math.nan
_ELLIPSE_FIELDS = ("cx", "cy", "a", "b", "theta", "rms", "se_ratio", "se_theta", "n")
_CAL_FIELDS = ("offset_px", "offset_major_px", "offset_minor_px", "offset_expected_px",
               "offset_excess_px", "ratio_diff", "ratio_diff_expected", "theta_diff",
               "major_ratio")

#: The columns of :func:`measurements_table`, in order.
COLUMNS: tuple[str, ...] = (
    "frame", "t", "used", "flags", "reason", "heads_visible",
    *(f"rim_{k}" for k in _ELLIPSE_FIELDS),
    *(f"inner_{k}" for k in _ELLIPSE_FIELDS),
    "mid_cx", "mid_cy", "mid_a", "mid_b", "mid_theta",
    "marker_u", "marker_v",
    *(f"cal_{k}" for k in _CAL_FIELDS),
)


def _ellipse_cols(prefix: str, f: EllipseFit | None) -> dict[str, float]:
    if f is None:
        return {f"{prefix}_{k}": _NAN for k in _ELLIPSE_FIELDS}
    e = f.ellipse
    return {f"{prefix}_cx": e.cx, f"{prefix}_cy": e.cy, f"{prefix}_a": e.a,
            f"{prefix}_b": e.b, f"{prefix}_theta": e.theta, f"{prefix}_rms": f.rms,
            f"{prefix}_se_ratio": float(f.se_axis_ratio), f"{prefix}_se_theta": float(f.se_theta),
            f"{prefix}_n": float(f.n_points)}


def measurement_rows(measurements: Sequence[FrameMeasurement], *,
                     coin_thickness_ratio: float = US_HALF_DOLLAR.thickness_ratio
                     ) -> list[dict[str, Any]]:
    """The rows of :func:`measurements_table`: one dict per measurement (keys :data:`COLUMNS`).

    Values are Python ``int``/``float``/``bool``/``str``/None (or numpy scalars where the
    measurement holds them); NaN where not measured.
    """
    rows = []
    for m in measurements:
        row: dict[str, Any] = {
            "frame": int(m.frame), "t": float(m.t), "used": bool(m.usable),
            "flags": ";".join(sorted(m.flags)), "reason": m.reason,
            "heads_visible": m.heads_visible,
        }
        row.update(_ellipse_cols("rim", m.rim))
        row.update(_ellipse_cols("inner", m.inner))
        mid = m.rim_mid
        for k in ("cx", "cy", "a", "b", "theta"):
            row[f"mid_{k}"] = _NAN if mid is None else getattr(mid.ellipse, k)
        u, v = m.marker_uv if m.marker_uv is not None else (_NAN, _NAN)
        row["marker_u"], row["marker_v"] = u, v
        if m.rim is not None and m.inner is not None:
            rim = m.rim_mid if m.rim_mid is not None else m.rim
            cal = frame_calibration(rim.ellipse, m.inner.ellipse,
                                    coin_thickness_ratio=coin_thickness_ratio,
                                    midplane=m.rim_mid is not None)
            row.update({f"cal_{k}": getattr(cal, k) for k in _CAL_FIELDS})
        else:
            row.update({f"cal_{k}": _NAN for k in _CAL_FIELDS})
        rows.append(row)
    return rows


def measurements_table(measurements: Sequence[FrameMeasurement], *,
                       coin_thickness_ratio: float = US_HALF_DOLLAR.thickness_ratio
                       ) -> pd.DataFrame:
    """The per-frame table of a toss's measurements (columns in :data:`COLUMNS`).

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
    coin_thickness_ratio : float
        h/ρ of the coin, for the calibration columns' thickness terms.

    Returns
    -------
    pandas.DataFrame
        One row per measurement, in the given order; NaN where not measured. ``used`` is
        bool, ``heads_visible`` an object column of True / False / None.
    """
    import pandas as pd

    rows = measurement_rows(measurements, coin_thickness_ratio=coin_thickness_ratio)
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    if not rows:
        df = df.astype({"frame": "int64", "t": "float64", "used": "bool"})
    return df


# -- the CSV writer ----------------------------------------------------------------------------


def _is_missing(x: Any) -> bool:
    """None or NaN (what pandas writes as an empty field)."""
    return x is None or (not isinstance(x, str) and x != x)


def _kind(t: type) -> str:
    """The kind of a value's type for :func:`_cells`: none, bool, int, float or other."""
    if t is type(None):
        return "none"
    np = sys.modules.get("numpy")
    if issubclass(t, bool) or (np is not None and issubclass(t, np.bool_)):
        return "bool"
    if issubclass(t, Integral):
        return "int"
    if issubclass(t, Real):
        return "float"
    return "other"


def _cells(values: list[Any], float_format: str) -> list[Any]:
    """One column's CSV cells, formatted as pandas formats the column it would infer.

    pandas infers: only integers → int64 (``str``); integers, floats and missing values (at
    least one float or missing) → float64 (``float_format``; missing empty); anything else,
    booleans included → bool or object (each value as the ``csv`` module writes it:
    ``True``/``False``, ``str``; missing empty). A boolean among numbers makes the column object.
    """
    kinds = {_kind(t) for t in set(map(type, values))}
    if kinds == {"int"}:
        return [str(int(x)) for x in values]
    if kinds <= {"float", "int", "none"} and kinds != {"none"}:
        # (x == x is False for NaN)
        return [float_format % x if x is not None and x == x else "" for x in values]
    # object (or bool): the values themselves, converted by the csv module as pandas lets it
    return ["" if _is_missing(x) else x for x in values]


def format_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str], *,
               float_format: str = "%.6g") -> str:
    """CSV text of ``rows`` (dicts) under ``columns``, as pandas writes it.

    The same text as ``pandas.DataFrame(list(rows), columns=columns).to_csv(index=False,
    float_format=float_format)`` for the value types of the frames.csv rows (Python or numpy
    ``bool``/``int``/``float``, ``str``, None; each column's type inferred as pandas does,
    see :func:`_cells`), without importing pandas: a header line, then one line per row,
    ``\n``-terminated, fields quoted only where needed (the ``csv`` module's minimal
    quoting, as pandas uses it). A key missing from a row is a missing value.
    """
    cols = [_cells([r.get(c) for r in rows], float_format) for c in columns]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows(zip(*cols, strict=True) if cols else ())
    return buf.getvalue()
