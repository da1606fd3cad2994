"""The conic and pose constructions, batched over frames (one frame is the batch of one).

The one implementation of each: the focal-length estimate, the concentric pairs and the
bias run them on all frames at once; the one-frame functions of
:mod:`coinvision.camera.poses` call them with n = 1. They are numpy over the batch: compiled
kernels of them compiled in about 10 s on a fresh install for a few ms per toss, so they
were not kept (docs/measurements.md, "Speed").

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


def _batch_cone_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two circle-plane normals of cones Xᵀ·q·X = 0 (m, 3, 3): (m, 2, 3), unnormalised,
    ∝ ±√(λ1 − λ2)·e1 + √(λ2 − λ3)·e3 with eigenvalues λ1 ≥ λ2 > 0 > λ3 of q or −q
    (eigenvectors e1, e2, e3; :mod:`coinvision.camera.poses`), and a validity mask (m,)
    (False where the cone is degenerate: the conic is not an ellipse).

    The two normals coincide when λ1 = λ2 (the circle squarely faces the camera); their
    order and signs are those of the eigenvectors (callers do not depend on either).
    """
    lam, vec = np.linalg.eigh(q)
    flip = lam[:, 1] < 0
    lam = np.where(flip[:, None], -lam[:, ::-1], lam)
    vec = np.where(flip[:, None, None], vec[:, :, ::-1], vec)
    l3, l2, l1 = lam[:, 0], lam[:, 1], lam[:, 2]
    valid = (l2 > 0) & (l3 < 0)
    s1 = np.sqrt(np.maximum(l1 - l2, 0.0))
    s3 = np.sqrt(np.maximum(l2 - l3, 0.0))
    e1, e3 = vec[:, :, 2], vec[:, :, 0]
    normals = np.stack((s1[:, None] * e1 + s3[:, None] * e3,
                        -s1[:, None] * e1 + s3[:, None] * e3), axis=1)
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
    (n·centre < 0).
    """
    m, kk = normals.shape[0], normals.shape[1]
    norm = np.linalg.norm(normals, axis=2, keepdims=True)
    valid = (norm[..., 0] > 0) & np.all(np.isfinite(normals), axis=2)
    n = (normals / np.where(norm > 0, norm, 1.0)).reshape(-1, 3)
    n = np.where(valid.reshape(-1, 1), n, np.array([0.0, 0.0, 1.0]))
    e1, e2 = _plane_basis(n)
    b = np.stack((e1, e2, n), axis=2)                                    # columns
    g = np.einsum("kji,kjl,kln->kin", b, np.repeat(q, kk, axis=0), b)     # bᵀ·q·b
    sign = np.where(g[:, 0, 0] + g[:, 1, 1] < 0, -1.0, 1.0)
    a2, g1, g0 = (sign[:, None, None] * g[:, :2, :2], sign[:, None] * g[:, :2, 2],
                  sign * g[:, 2, 2])
    lam = np.linalg.eigvalsh(a2)
    ok = lam[:, 0] > 1e-14 * lam[:, 1]                                   # an ellipse section
    a2s = np.where(ok[:, None, None], a2, np.eye(2))
    p0 = -np.linalg.solve(a2s, g1[..., None])[..., 0]                    # its centre
    k = np.einsum("ki,kij,kj->k", p0, a2s, p0) - g0
    ok &= k > 0                                                          # not empty
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.sqrt(np.where(ok, k, 1.0) / np.sqrt(np.where(ok, lam[:, 0] * lam[:, 1], 1.0)))
    c1 = p0[:, :1] * e1 + p0[:, 1:] * e2 + n
    centre = (radius / r1)[:, None] * c1
    centre = np.where(centre[:, 2:] > 0, -centre, centre)
    n = np.where(np.einsum("ki,ki->k", n, centre)[:, None] > 0, -n, n)
    valid &= ok.reshape(m, kk)
    return n.reshape(m, kk, 3), centre.reshape(m, kk, 3), valid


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
    m = c_t.shape[0]
    k = 1.0 / np.broadcast_to(np.asarray(g, dtype=float), (m,))
    w = np.stack((k, k, np.ones(m)), axis=1)
    c_n = _batch_normalise(c_t * w[:, :, None] * w[:, None, :])          # Sᵀ·C_t·S
    normals, valid = _batch_cone_normals(c_n * _FLIP_SIGNS)               # F·C_n·F
    lines = normals * _FLIP_DIAG                                          # F·n
    det = np.linalg.det(c_n)
    regular = np.isfinite(det) & (det != 0.0)
    c_s = np.where(regular[:, None, None], c_n, np.eye(3))
    poles = np.linalg.solve(c_s[:, None, :, :], lines[..., None])[..., 0]  # (m, 2, 3)
    z = poles[..., 2]
    valid &= regular & np.all(np.abs(z) > 1e-300, axis=1)
    poles = poles / np.where(np.abs(z) > 1e-300, z, 1.0)[..., None]
    out = np.where(valid[:, None, None],
                   poles[..., :2] * k[:, None, None] + np.array([u0, v0]), 0.0)
    return out, valid, normals


_FLIP_DIAG = np.array([1.0, -1.0, -1.0])                 # F = diag(1, −1, −1)
_FLIP_SIGNS = np.outer(_FLIP_DIAG, _FLIP_DIAG)           # F·X·F = X ∘ this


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


