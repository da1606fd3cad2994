"""The conic and pose constructions, batched over frames (one frame is the batch of one).

The one implementation of each: the focal-length estimate, the concentric pairs and the
bias run them on all frames at once; the one-frame functions of
:mod:`coinvision.camera.poses` call them with n = 1. The per-frame loops of the camera
decision (the cone normals, the predicted centre images) are compiled kernels
(:func:`coinvision.jit.kernel`).

Conventions: those of :mod:`coinvision.camera.conics` (image, camera frame, conics,
ellipses; docs/conventions.md §1). Units: px, mm, rad.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from coinvision.camera.conics import ConicLike, _plane_basis, conic_matrix, ellipse_from_conic
from coinvision.camera.pinhole import PinholeCamera, _circle_conics
from coinvision.camera.settings import FocalLengthConfig
from coinvision.geometry.ellipse import Ellipse
from coinvision.jit import kernel

log = logging.getLogger(__name__)


def _as_ellipse_and_cov(x: ConicLike, cfg: FocalLengthConfig) -> tuple[Ellipse, np.ndarray]:
    """An ellipse and a 5×5 covariance of (cx, cy, a, b, θ) (its own or the nominal one)."""
    cov = getattr(x, "cov", None)
    if hasattr(x, "ellipse"):
        ell = x.ellipse
    elif isinstance(x, Ellipse):
        ell = x
    else:
        ell = ellipse_from_conic(conic_matrix(x))
    if cov is not None:
        cov = np.array(cov, dtype=float)
        if cov.shape == (5, 5) and np.all(np.isfinite(cov[:4, :4])):
            if not math.isfinite(cov[4, 4]):
                cov[4, :4] = cov[:4, 4] = 0.0
                cov[4, 4] = (cfg.axis_sigma_px / ell.a) ** 2
            return ell, cov
    r = ell.b / ell.a
    sa, sr = cfg.axis_sigma_px, cfg.ratio_sigma
    cov = np.zeros((5, 5))
    cov[0, 0] = cov[1, 1] = cfg.centre_sigma_px ** 2
    cov[2, 2] = sa ** 2
    cov[3, 3] = (r * sa) ** 2 + (ell.a * sr) ** 2
    cov[2, 3] = cov[3, 2] = r * sa ** 2
    cov[4, 4] = (sa / ell.a) ** 2
    return ell, cov


def _batch_params_conic(p: np.ndarray) -> np.ndarray:
    """Conic matrices (m, 3, 3), unnormalised, of ellipse parameter rows (m, 5)."""
    cx, cy, a, b, th = p.T
    c, s = np.cos(th), np.sin(th)
    m = p.shape[0]
    t = np.zeros((m, 3, 3))
    t[:, 0, 0], t[:, 0, 1], t[:, 0, 2] = c, s, -(c * cx + s * cy)
    t[:, 1, 0], t[:, 1, 1], t[:, 1, 2] = -s, c, s * cx - c * cy
    t[:, 2, 2] = 1.0
    dd = np.stack((1.0 / (a * a), 1.0 / (b * b), -np.ones(m)), axis=1)
    return np.swapaxes(t, 1, 2) @ (dd[:, :, None] * t)                 # tᵀ·d·t


def _batch_normalise(c: np.ndarray) -> np.ndarray:
    c = c / np.linalg.norm(c, axis=(1, 2), keepdims=True)
    sign = np.where(c[:, 0, 0] + c[:, 1, 1] < 0, -1.0, 1.0)
    return c * sign[:, None, None]


def _batch_null_vectors(mat: np.ndarray) -> np.ndarray:
    """Unit null vectors (m, 3) of rank-2 3×3 matrices (m, 3, 3): the largest of the cross
    products of two rows (each ⊥ both rows, so ∝ the null vector; the largest is the best
    conditioned). As the last right singular vector of an SVD, up to sign, for a fraction
    of its cost."""
    r0, r1, r2 = mat[:, 0], mat[:, 1], mat[:, 2]
    cand = np.stack((np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)), axis=1)
    norms = np.linalg.norm(cand, axis=2)
    best = np.argmax(norms, axis=1)
    rows = np.arange(len(mat))
    nv = cand[rows, best]
    return nv / np.where(norms[rows, best] > 0, norms[rows, best], 1.0)[:, None]


def _batch_centres(c_out: np.ndarray, c_in: np.ndarray,
                   ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Images (m, 2) of the common centres of conic pairs (m, 3, 3) (as :func:`_pencil_core`,
    in the coordinates given), a validity mask (m,) and the measured radius ratios (m,)
    (:attr:`PairPencil.measured_ratio`)."""
    a_out, a_in = _batch_normalise(c_out), _batch_normalise(c_in)
    mu = np.linalg.eigvals(np.linalg.solve(a_in, a_out))          # (m, 3) complex
    rest = (mu.sum(axis=1, keepdims=True) - mu) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        cost = np.abs(mu / rest - 1.0 / ratio ** 2)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    idx = np.argmin(cost, axis=1)
    mu_c = mu[np.arange(len(mu)), idx]
    valid = (np.abs(mu_c.imag) <= 1e-9 * np.abs(mu_c)) & (mu_c.real != 0)
    mu_d = (rest[np.arange(len(mu)), idx]).real
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(valid, mu_d / np.where(valid, mu_c.real, 1.0), 0.0)
    measured = np.sqrt(np.where(q > 0, q, 0.0))
    pc = _batch_null_vectors(a_out - mu_c.real[:, None, None] * a_in)
    valid &= np.abs(pc[:, 2]) > 1e-12 * np.linalg.norm(pc, axis=1)
    w = np.where(valid, pc[:, 2], 1.0)
    return pc[:, :2] / w[:, None], valid, measured


@kernel
def _sym3_eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (3,), ascending, and unit eigenvectors (columns of a 3×3) of a symmetric
    3×3 matrix, by cyclic Jacobi rotations (compiled; converged to rounding: the off-diagonal
    part below 1e-34 of the squared norm, at most 30 sweeps).

    Written out rather than ``numpy.linalg.eigh`` because numba's linear algebra imports
    scipy.linalg at its first call (0.27–0.49 s measured per process,
    ``python -X importtime -c "import scipy.linalg.cython_lapack"``), which the single-toss
    run does not otherwise import. Tested against ``numpy.linalg.eigh``.
    """
    b = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            b[i, j] = 0.5 * (a[i, j] + a[j, i])
    v = np.zeros((3, 3))
    for i in range(3):
        v[i, i] = 1.0
    total = 0.0
    for i in range(3):
        for j in range(3):
            total += b[i, j] * b[i, j]
    for _ in range(30):
        off = b[0, 1] * b[0, 1] + b[0, 2] * b[0, 2] + b[1, 2] * b[1, 2]
        if not off > 1e-34 * total:
            break
        for r in range(3):                         # the pairs (0, 1), (0, 2), (1, 2)
            p = 0 if r < 2 else 1
            q = 1 if r == 0 else 2
            bpq = b[p, q]
            if bpq == 0.0:
                continue
            theta = (b[q, q] - b[p, p]) / (2.0 * bpq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):                     # b ← b·J
                bkp, bkq = b[k, p], b[k, q]
                b[k, p] = c * bkp - s * bkq
                b[k, q] = s * bkp + c * bkq
            for k in range(3):                     # b ← Jᵀ·b
                bpk, bqk = b[p, k], b[q, k]
                b[p, k] = c * bpk - s * bqk
                b[q, k] = s * bpk + c * bqk
            b[p, q] = 0.0
            b[q, p] = 0.0
            for k in range(3):                     # v ← v·J
                vkp, vkq = v[k, p], v[k, q]
                v[k, p] = c * vkp - s * vkq
                v[k, q] = s * vkp + c * vkq
    order = np.empty(3, dtype=np.int64)            # ascending eigenvalues (stable)
    for i in range(3):
        order[i] = i
    for i in range(1, 3):
        j = i
        while j > 0 and b[order[j - 1], order[j - 1]] > b[order[j], order[j]]:
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    vec = np.empty((3, 3))
    out = np.empty(3)
    for i in range(3):
        out[i] = b[order[i], order[i]]
        for k in range(3):
            vec[k, i] = v[k, order[i]]
    return out, vec


@kernel
def _batch_cone_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two circle-plane normals of cones Xᵀ·q·X = 0 (m, 3, 3) (compiled): (m, 2, 3),
    unnormalised, ∝ ±√(λ1 − λ2)·e1 + √(λ2 − λ3)·e3 with eigenvalues λ1 ≥ λ2 > 0 > λ3 of q
    or −q (eigenvectors e1, e2, e3; :mod:`coinvision.camera.poses`), and a validity mask
    (m,) (False where the cone is degenerate: the conic is not an ellipse).

    The two normals coincide when λ1 = λ2 (the circle squarely faces the camera); their
    order and signs are those of the eigenvectors (callers do not depend on either).
    """
    m = q.shape[0]
    normals = np.zeros((m, 2, 3))
    valid = np.zeros(m, dtype=np.bool_)
    for j in range(m):
        lam, vec = _sym3_eigh(q[j])            # ascending
        if lam[1] < 0.0:                       # signature (+, −, −): flip to (+, +, −)
            l3, l2, l1 = -lam[2], -lam[1], -lam[0]
            i3, i1 = 2, 0
        else:
            l3, l2, l1 = lam[0], lam[1], lam[2]
            i3, i1 = 0, 2
        valid[j] = l2 > 0.0 and l3 < 0.0
        s1 = math.sqrt(max(l1 - l2, 0.0))
        s3 = math.sqrt(max(l2 - l3, 0.0))
        for k in range(3):
            normals[j, 0, k] = s1 * vec[k, i1] + s3 * vec[k, i3]
            normals[j, 1, k] = -s1 * vec[k, i1] + s3 * vec[k, i3]
    return normals, valid


def _batch_place(q: np.ndarray, normals: np.ndarray,
                 radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Place circles of the given radius on cones q (m, 3, 3), with their planes ⊥ the
    normals (m, k, 3) (any k; e.g. the two of :func:`_batch_cone_normals`), in front of the
    camera: unit normals of the face toward the camera (m, k, 3), centres (m, k, 3), mm, and
    a validity mask (m, k) (False where the plane does not cut the cone in an ellipse, or
    the normal is zero or not finite).

    Each plane n·X = 1 cuts the cone in an ellipse (in the basis e1, e2 of the plane,
    :func:`coinvision.camera.conics._plane_basis`; the section's quadratic form
    G = Bᵀ·q·B, B = [e1 e2 n], sign with positive 2×2 trace) whose geometric-mean radius
    r1 = √(κ/√det A) (A the 2×2 block, κ = p0ᵀ·A·p0 − G₂₂ at its centre p0) is scaled to
    ``radius``; the centre is then put at Z < 0 and the normal turned toward the camera
    (n·centre < 0). Compiled (:func:`_place_kernel`).
    """
    return _place_kernel(np.ascontiguousarray(q, dtype=np.float64),
                         np.ascontiguousarray(normals, dtype=np.float64), float(radius))


@kernel
def _place_kernel(q: np.ndarray, normals: np.ndarray, radius: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_batch_place` (compiled)."""
    m, kk = normals.shape[0], normals.shape[1]
    out_n = np.zeros((m, kk, 3))
    out_c = np.zeros((m, kk, 3))
    valid = np.zeros((m, kk), dtype=np.bool_)
    n = np.empty((m * kk, 3))
    for j in range(m):
        for i in range(kk):
            x0, x1, x2 = normals[j, i, 0], normals[j, i, 1], normals[j, i, 2]
            s = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            ok = s > 0.0 and math.isfinite(s)
            valid[j, i] = ok
            r = j * kk + i
            if ok:
                n[r, 0], n[r, 1], n[r, 2] = x0 / s, x1 / s, x2 / s
            else:
                n[r, 0], n[r, 1], n[r, 2] = 0.0, 0.0, 1.0
    e1, e2 = _plane_basis(n)
    b = np.empty((3, 3))
    g = np.empty((3, 3))
    for j in range(m):
        for i in range(kk):
            r = j * kk + i
            for a in range(3):
                b[a, 0], b[a, 1], b[a, 2] = e1[r, a], e2[r, a], n[r, a]
            for a in range(3):                     # g = bᵀ·q·b
                for c in range(3):
                    acc = 0.0
                    for u in range(3):
                        t = 0.0
                        for v in range(3):
                            t += q[j, u, v] * b[v, c]
                        acc += b[u, a] * t
                    g[a, c] = acc
            sg = -1.0 if g[0, 0] + g[1, 1] < 0.0 else 1.0
            a00, a01, a11 = sg * g[0, 0], sg * 0.5 * (g[0, 1] + g[1, 0]), sg * g[1, 1]
            g1x, g1y, g0 = sg * g[0, 2], sg * g[1, 2], sg * g[2, 2]
            det = a00 * a11 - a01 * a01
            half_tr = 0.5 * (a00 + a11)
            lam_max = half_tr + math.sqrt(max(half_tr * half_tr - det, 0.0))
            lam_min = det / lam_max if lam_max > 0.0 else -math.inf
            if not lam_min > 1e-14 * lam_max:      # not an ellipse section
                valid[j, i] = False
                continue
            p0x = -(a11 * g1x - a01 * g1y) / det   # p0 = −A⁻¹·g1
            p0y = -(a00 * g1y - a01 * g1x) / det
            kap = (p0x * (a00 * p0x + a01 * p0y) + p0y * (a01 * p0x + a11 * p0y)) - g0
            if not kap > 0.0:                      # the section is empty
                valid[j, i] = False
                continue
            r1 = math.sqrt(kap / math.sqrt(det))
            sc = radius / r1
            c0 = sc * (p0x * e1[r, 0] + p0y * e2[r, 0] + n[r, 0])
            c1 = sc * (p0x * e1[r, 1] + p0y * e2[r, 1] + n[r, 1])
            c2 = sc * (p0x * e1[r, 2] + p0y * e2[r, 2] + n[r, 2])
            if c2 > 0.0:
                c0, c1, c2 = -c0, -c1, -c2
            sn = -1.0 if n[r, 0] * c0 + n[r, 1] * c1 + n[r, 2] * c2 > 0.0 else 1.0
            out_c[j, i, 0], out_c[j, i, 1], out_c[j, i, 2] = c0, c1, c2
            out_n[j, i, 0], out_n[j, i, 1], out_n[j, i, 2] = (sn * n[r, 0], sn * n[r, 1],
                                                              sn * n[r, 2])
    return out_n, out_c, valid


def _batch_conic_centres(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k, 2), px, of conic matrices (k, 3, 3) and a mask (k,) of those that
    :func:`ellipse_from_conic` accepts as real ellipses (the same tests, on the same
    normalised coefficients)."""
    c = c / np.linalg.norm(c, axis=(1, 2), keepdims=True)
    A, B, C = c[:, 0, 0], 2.0 * c[:, 0, 1], c[:, 1, 1]
    D, E, F = 2.0 * c[:, 0, 2], 2.0 * c[:, 1, 2], c[:, 2, 2]
    quad = np.sqrt(A * A + B * B + C * C)
    finite = np.all(np.isfinite(c), axis=(1, 2)) & (quad > 0)
    quad = np.where(finite, quad, 1.0)
    A, B, C, D, E, F = (x / quad for x in (A, B, C, D, E, F))
    det = A * C - 0.25 * B * B
    valid = finite & (det > 1e-12)
    det = np.where(valid, det, 1.0)
    flip = A + C < 0.0
    A, B, C, D, E, F = (np.where(flip, -x, x) for x in (A, B, C, D, E, F))
    cx = (B * E - 2.0 * C * D) / (4.0 * det)
    cy = (B * D - 2.0 * A * E) / (4.0 * det)
    f0 = F + 0.5 * (D * cx + E * cy)
    scale = np.maximum.reduce([np.abs(F), np.abs(0.5 * D * cx), np.abs(0.5 * E * cy),
                               np.full_like(F, 1e-300)])
    valid &= (np.abs(f0) > 32.0 * np.finfo(float).eps * scale) & (f0 < 0.0)
    return np.column_stack((cx, cy)), valid


def _batch_circle_image_centres(camera: PinholeCamera, centres: np.ndarray,
                                normals: np.ndarray,
                                radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The centres (k, 2), px, of the image ellipses of circles (k, 3), (k, 3) (unit
    normals) (:func:`coinvision.camera.pinhole._circle_conics`), and a mask (k,) of the
    circles that ``camera.ellipse_of_circle`` images without raising."""
    zmax = centres[:, 2] + radius * np.sqrt(np.maximum(0.0, 1.0 - normals[:, 2] ** 2))
    valid = (zmax < 0.0) & (np.abs(np.einsum("ki,ki->k", normals, centres))
                            > 1e-12 * np.linalg.norm(centres, axis=1))
    conic, regular = _circle_conics(camera.P, centres, normals, radius)
    uv, ok = _batch_conic_centres(conic)
    return uv, valid & regular & ok


def _batch_predicted_poles(c_px: np.ndarray, g: float | np.ndarray, u0: float,
                           v0: float) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_predicted_poles` for conics (m, 3, 3): poles (m, 2, 2) and a validity mask.

    ``g`` = 1/f, 1/px: one value, or one per conic (m,)."""
    return _batch_predicted_poles_centred(_batch_centre_on(c_px, u0, v0), g, u0, v0)


def _batch_centre_on(c_px: np.ndarray, u0: float, v0: float) -> np.ndarray:
    """Conics (m, 3, 3) in coordinates centred on the principal point: Tᵀ·C·T with
    T = [[1, 0, u0], [0, 1, v0], [0, 0, 1]] (the part of the normalisation of
    :func:`_predicted_poles` that does not depend on g)."""
    t = np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])
    return t.T @ c_px @ t


def _batch_predicted_poles_centred(c_t: np.ndarray, g: float | np.ndarray, u0: float,
                                   v0: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_batch_predicted_poles` of conics already centred on the principal point
    (:func:`_batch_centre_on`): poles (m, 2, 2), px, and a validity mask (m,)."""
    out, valid, _ = _batch_poles_and_normals(c_t, g, u0, v0)
    return out, valid


def _batch_poles_and_normals(c_t: np.ndarray, g: float | np.ndarray, u0: float, v0: float
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the camera f = 1/g and outer conics c_t (m, 3, 3) centred on the principal point
    (:func:`_batch_centre_on`): the images (m, 2, 2), px, of the centres of the two circles
    whose image each conic is (the poles of their vanishing lines), a validity mask (m,)
    and the two normals (m, 2, 3), camera frame, unnormalised (:func:`_batch_cone_normals`).

    ``g`` = 1/f, 1/px: one value, or one per conic (m,).
    """
    c_t = np.ascontiguousarray(c_t, dtype=np.float64)
    k = np.ascontiguousarray(1.0 / np.broadcast_to(np.asarray(g, dtype=np.float64),
                                                   (c_t.shape[0],)))
    return _poles_kernel(c_t, k, float(u0), float(v0))


@kernel
def _poles_kernel(c_t: np.ndarray, k: np.ndarray, u0: float, v0: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_batch_poles_and_normals` (compiled), k = f per conic (m,).

    In the coordinates x = (u − u0)/f, y = (v − v0)/f (well conditioned as f grows): the
    conic C_n = Sᵀ·C_t·S, S = diag(f, f, 1), unit norm, positive 2×2 trace; the cone
    F·C_n·F (F = diag(1, −1, −1), camera frame → computer-vision axes) gives the normals n;
    each vanishing line F·n has the pole C_n⁻¹·F·n (solved by Gaussian elimination with
    partial pivoting; a singular C_n is invalid).
    """
    m = c_t.shape[0]
    flip = np.array([1.0, -1.0, -1.0])
    c_n = np.empty((m, 3, 3))
    q = np.empty((m, 3, 3))
    for j in range(m):
        w0, w1 = k[j], k[j]
        nrm = 0.0
        for a in range(3):
            wa = w0 if a == 0 else (w1 if a == 1 else 1.0)
            for b in range(3):
                wb = w0 if b == 0 else (w1 if b == 1 else 1.0)
                x = c_t[j, a, b] * wa * wb
                c_n[j, a, b] = x
                nrm += x * x
        nrm = math.sqrt(nrm)
        sgn = -1.0 if c_n[j, 0, 0] / nrm + c_n[j, 1, 1] / nrm < 0.0 else 1.0
        for a in range(3):
            for b in range(3):
                c_n[j, a, b] = sgn * (c_n[j, a, b] / nrm)
                q[j, a, b] = c_n[j, a, b] * flip[a] * flip[b]
    normals, valid = _batch_cone_normals(q)
    out = np.zeros((m, 2, 2))
    rhs = np.empty(3)
    for j in range(m):
        for i in range(2):
            for a in range(3):
                rhs[a] = normals[j, i, a] * flip[a]
            pole, ok = _solve3(c_n[j], rhs)
            if not ok or not abs(pole[2]) > 1e-300:
                valid[j] = False
                continue
            out[j, i, 0] = pole[0] / pole[2] * k[j] + u0
            out[j, i, 1] = pole[1] / pole[2] * k[j] + v0
    return out, valid, normals


@kernel
def _solve3(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """x with a·x = b for a 3×3 ``a`` (Gaussian elimination, partial pivoting, as LAPACK's
    getrf/getrs) and whether ``a`` was regular (a zero pivot: False, x undefined)."""
    m = np.empty((3, 4))
    for i in range(3):
        for j in range(3):
            m[i, j] = a[i, j]
        m[i, 3] = b[i]
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(m[r, c]) > abs(m[p, c]):
                p = r
        if m[p, c] == 0.0 or not math.isfinite(m[p, c]):
            return np.zeros(3), False
        if p != c:
            for j in range(4):
                m[c, j], m[p, j] = m[p, j], m[c, j]
        for r in range(c + 1, 3):
            f = m[r, c] / m[c, c]
            for j in range(c, 4):
                m[r, j] -= f * m[c, j]
    x = np.empty(3)
    for i in range(2, -1, -1):
        acc = m[i, 3]
        for j in range(i + 1, 3):
            acc -= m[i, j] * x[j]
        x[i] = acc / m[i, i]
    return x, True


def _batch_local_conics(q: np.ndarray, ref: np.ndarray,
                        rep: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Outer and inner conics (k, 3, 3) of pair rows q (k, 10) in the local coordinates of
    :func:`_batch_measure`, and those coordinates' (u_c, v_c, L) per row."""
    cu, cv, L = (np.repeat(ref[:, i], rep) for i in range(3))
    loc_o = np.column_stack(((q[:, 0] - cu) / L, (q[:, 1] - cv) / L, q[:, 2] / L,
                             q[:, 3] / L, q[:, 4]))
    loc_i = np.column_stack(((q[:, 5] - cu) / L, (q[:, 6] - cv) / L, q[:, 7] / L,
                             q[:, 8] / L, q[:, 9]))
    return _batch_params_conic(loc_o), _batch_params_conic(loc_i), (cu, cv, L)


def _batch_pencil_ratio(p: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Measured radius ratios (m,) and pencil validity (m,) of pair rows p (m, 10), as
    :func:`pencil_of_pair` computes them one pair at a time (same local coordinates)."""
    c_out, c_in, _ = _batch_local_conics(p, p[:, :3], 1)
    _, valid, measured = _batch_centres(c_out, c_in, ratio)
    return measured, valid


def _batch_measure(q: np.ndarray, ref: np.ndarray, rep: int,
                   ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured centre images (k, 2), outer conics in px (k, 3, 3, normalised) and validity
    (k,) of pair parameter rows q (k, 10) = (outer cx, cy, a, b, θ, inner cx, cy, a, b, θ).

    Row j belongs to reference frame j // rep, whose (cx, cy, a) in `ref` (m, 3) fix the
    well-conditioned local coordinates (centred on the outer ellipse, scaled by its a).
    """
    c_out, c_in, (cu, cv, L) = _batch_local_conics(q, ref, rep)
    pc, valid, _ = _batch_centres(c_out, c_in, ratio)
    pole = np.column_stack((cu + L * pc[:, 0], cv + L * pc[:, 1]))
    tinv = np.zeros((len(q), 3, 3))
    tinv[:, 0, 0] = tinv[:, 1, 1] = 1.0 / L
    tinv[:, 0, 2], tinv[:, 1, 2], tinv[:, 2, 2] = -cu / L, -cv / L, 1.0
    c_px = np.swapaxes(tinv, 1, 2) @ c_out @ tinv
    return pole, _batch_normalise(c_px), valid


def _perturbations(p: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows p ± h_i·e_i (m·20, 10) for central differences, and the steps h (m, 10)."""
    m = p.shape[0]
    h = 1e-3 * np.sqrt(np.maximum(np.einsum("mii->mi", cov), 0.0))
    steps = np.zeros((m, 20, 10))
    for i in range(10):
        steps[:, 2 * i, i], steps[:, 2 * i + 1, i] = h[:, i], -h[:, i]
    return (p[:, None, :] + steps).reshape(-1, 10), h


def _central_jacobian(values: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Jacobian (m, 10, d) from values (m·20, d) at the rows of :func:`_perturbations`."""
    m = h.shape[0]
    v = values.reshape(m, 10, 2, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(h[:, :, None] > 0, (v[:, :, 0] - v[:, :, 1]) / (2 * h[:, :, None]),
                        0.0)


