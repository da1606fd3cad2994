"""The exact motion of a tossed coin: torque-free symmetric top plus a parabolic flight.

Closed form, no numerical integration (docs/conventions.md §3). The coin is a homogeneous cylinder
(:class:`coinvision.physics.coin.Coin`) with body axes (e₁, e₂, e₃), e₃ the heads normal.
With angular momentum M = I₁·ω_N·M̂ fixed in space,

    Γ(t) = Rot(M̂, ω_N t) · Γ₀ · Rot(e₃, −ω_pr t),   ω_pr = (1 − I₁/I₃)·ω_N·cos ψ,

so the heads normal N(t) = Γ(t)·e₃ turns counter-clockwise about M̂ at ω_N, keeping the angle
ψ with M̂, and the body turns about N by ΔA = −2π(1 − I₁/I₃)·cos ψ per revolution of N
(Theorem 4). The centre follows X(t) = X_apex + V·t′ − ½·g·t′²·K with t′ the time from the
apex, g = 9.81 m/s² and K the lab's up direction.

Frames. Everything here is expressed in one right-handed frame, the *lab* frame of
:class:`TossParams`: x horizontal (to the right in an unrolled camera), y = K up, z toward the
camera. :meth:`RigidMotion.rotated` expresses the same motion in another frame; the renderer
uses it with the camera roll, so that in the camera frame (docs/conventions.md §1: X = +u, Y = −v, Z
toward
the viewer) the lab's up is K = (−sin roll, cos roll, 0): a positive roll turns the lab
counter-clockwise on screen.

Times. ``t`` arguments are seconds since the release (the start of the flight, when N = N₀).
A clip of ``n_frames`` frames at ``fps`` has clip times t_k = k/fps (docs/conventions.md §1) and
flight
times t_release_k = t_k + :attr:`RigidMotion.clip_start`; by default the clip is centred on
the apex of the flight (a 1/6 s clip then moves the coin only ~35 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coinvision.physics.coin import US_HALF_DOLLAR, Coin

G_MM_S2 = 9810.0
"""Gravitational acceleration g = 9.81 m/s², in mm/s²."""

_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])


def rotation_matrix(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
    """Rotation by ``angle`` (rad, right-hand rule) about the unit vector ``axis`` (Rodrigues).

    Parameters
    ----------
    axis : array_like, shape (3,)
        Rotation axis (normalised here).
    angle : float or array_like, shape (n,)
        Angle(s), rad; counter-clockwise seen from the tip of ``axis``.

    Returns
    -------
    numpy.ndarray, shape (3, 3) or (n, 3, 3)
    """
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    ang = np.asarray(angle, dtype=float)
    c, s = np.cos(ang)[..., None, None], np.sin(ang)[..., None, None]
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    kk = np.outer(k, k)
    return c * np.eye(3) + s * kx + (1.0 - c) * kk


def _perpendicular(n: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Unit vector along ``ref`` minus its component along unit ``n`` (fallbacks if parallel)."""
    for r in (ref, _EZ, _EX):
        p = r - np.dot(r, n) * n
        norm = np.linalg.norm(p)
        if norm > 1e-9:
            return p / norm
    raise ValueError("cannot find a perpendicular vector")  # pragma: no cover


def _direction(base: np.ndarray, polar: float, azimuth: float) -> np.ndarray:
    """Unit vector at angle ``polar`` from unit ``base``, at ``azimuth`` about it.

    The azimuth is measured from the lab's +x projected on the plane ⊥ ``base`` (lab +z if
    ``base`` ∥ x), by the right-hand rule about ``base``.
    """
    e1 = _perpendicular(base, _EX)
    e2 = np.cross(base, e1)
    return (math.cos(polar) * base
            + math.sin(polar) * (math.cos(azimuth) * e1 + math.sin(azimuth) * e2))


@dataclass(frozen=True)
class TossParams:
    """One toss: the spin, the start orientation, the flight and the clip.

    Angles in rad, lengths in mm, times in s, all vectors in the lab frame (x right, y up,
    z toward the camera).

    Parameters
    ----------
    psi : float
        Precession angle ψ ∈ [0, π] between the heads normal and the angular momentum M̂.
    rev_s : float
        Rate of the normal's turn about M̂, ω_N/(2π), revolutions per second.
    m_azimuth : float
        Azimuth of M̂ about the start normal N₀, from the lab +x projected on the plane ⊥ N₀,
        right-hand rule about N₀ (0: M̂ in the image plane; the default tilts it out of it
        so that the ellipses turn in the image).
    m_hat : tuple of float or None
        M̂ itself; overrides ``m_azimuth``. N₀ is then the unit vector at angle ψ from M̂
        nearest the start normal given by ``heads_up`` and the tilt.
    heads_up : bool
        Heads face up at the release (N₀ = K before the tilt); False: tails up.
    start_tilt, start_tilt_azimuth : float
        Tilt of the start normal away from ±K, and its azimuth about K (from lab +x,
        right-hand rule about K).
    spin0 : float
        Turn of the body about N₀ at the release: the body's e₁ (the marker's direction) is
        the lab +x projected on the plane ⊥ N₀, turned by ``spin0`` about N₀.
    flight_time : float
        Time from the release to the catch, s (natural tosses: 0.44–0.56 s); the apex is at
        half of it.
    apex_mm : tuple of float or None
        Position of the centre at the apex, mm, relative to the camera's target point. None:
        (0, d, 0) with d chosen so that the clip's vertical track is centred on the target.
    velocity_mm_s : tuple of float
        Velocity of the centre at the apex, mm/s (keep its y component 0 for the apex to be
        the apex); nonzero x makes the coin travel across the frame.
    fps : float
        Frames per second of the clip.
    n_frames : int
        Number of frames of the clip.
    clip_centre_s : float
        Time of the clip's middle relative to the apex, s (0: the clip is centred on the apex).
    coin : Coin
        The coin (default: US half dollar). A thickness of 0 makes a flat disk.
    """

    psi: float = 1.48
    rev_s: float = 38.0
    m_azimuth: float = 0.5
    m_hat: tuple[float, float, float] | None = None
    heads_up: bool = True
    start_tilt: float = 0.0
    start_tilt_azimuth: float = 0.0
    spin0: float = 0.0
    flight_time: float = 0.5
    apex_mm: tuple[float, float, float] | None = None
    velocity_mm_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fps: float = 600.0
    n_frames: int = 100
    clip_centre_s: float = 0.0
    coin: Coin = field(default=US_HALF_DOLLAR)

    def __post_init__(self) -> None:
        if not (0.0 <= self.psi <= math.pi):
            raise ValueError(f"psi must be in [0, pi], got {self.psi!r}")
        if not (self.rev_s > 0 and math.isfinite(self.rev_s)):
            raise ValueError(f"rev_s must be positive, got {self.rev_s!r}")
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise ValueError(f"fps must be positive, got {self.fps!r}")
        if int(self.n_frames) != self.n_frames or self.n_frames < 1:
            raise ValueError(f"n_frames must be a positive integer, got {self.n_frames!r}")
        if not self.flight_time > 0:
            raise ValueError(f"flight_time must be positive, got {self.flight_time!r}")

    @property
    def omega_n(self) -> float:
        """ω_N, rad/s."""
        return 2.0 * math.pi * self.rev_s

    @property
    def clip_times(self) -> np.ndarray:
        """Clip times t_k = k/fps, s (docs/conventions.md §1)."""
        return np.arange(self.n_frames) / self.fps


@dataclass(frozen=True, eq=False)
class RigidMotion:
    """The closed-form motion of one toss (see the module docstring).

    Attributes
    ----------
    coin : Coin
    m_hat : numpy.ndarray, shape (3,)
        Unit angular-momentum direction M̂.
    omega_n : float
        ω_N = ‖M‖/I₁, rad/s.
    gamma0 : numpy.ndarray, shape (3, 3)
        Body-to-frame rotation at the release (columns: e₁, e₂, e₃ = N₀).
    up : numpy.ndarray, shape (3,)
        The lab's up direction K.
    apex_mm, velocity_mm_s : numpy.ndarray, shape (3,)
        Centre and velocity at the apex.
    t_apex : float
        Time of the apex after the release, s.
    clip_start : float
        Flight time of the clip's frame 0, s.
    """

    coin: Coin
    m_hat: np.ndarray
    omega_n: float
    gamma0: np.ndarray
    up: np.ndarray
    apex_mm: np.ndarray
    velocity_mm_s: np.ndarray
    t_apex: float
    clip_start: float

    # ------------------------------------------------------------------ derived constants
    @property
    def n0(self) -> np.ndarray:
        """Heads normal at the release, N₀ = Γ₀·e₃."""
        return self.gamma0[:, 2].copy()

    @property
    def psi(self) -> float:
        """ψ = ∠(N, M̂), rad."""
        return float(np.arccos(np.clip(np.dot(self.n0, self.m_hat), -1.0, 1.0)))

    @property
    def phi(self) -> float:
        """φ = ∠(K, M̂), rad (docs/conventions.md §3)."""
        return float(np.arccos(np.clip(np.dot(self.up, self.m_hat), -1.0, 1.0)))

    @property
    def omega_pr(self) -> float:
        """ω_pr = (1 − I₁/I₃)·ω_N·cos ψ, rad/s (body spin relative to the normal's turn)."""
        return self.coin.inertia_factor * self.omega_n * float(np.dot(self.n0, self.m_hat))

    @property
    def angular_momentum(self) -> np.ndarray:
        """M = I₁·ω_N·M̂, kg·m²/s."""
        return self.coin.i1 * self.omega_n * self.m_hat

    # ------------------------------------------------------------------ state at times t
    def rotation(self, t: np.ndarray | float) -> np.ndarray:
        """Γ(t), body to frame, shape (3, 3) or (n, 3, 3); ``t`` in s since the release."""
        t = np.asarray(t, dtype=float)
        outer = rotation_matrix(self.m_hat, self.omega_n * t)
        inner = rotation_matrix(_EZ, -self.omega_pr * t)
        return outer @ self.gamma0 @ inner

    def normal(self, t: np.ndarray | float) -> np.ndarray:
        """Heads normal N(t) = Γ(t)·e₃ (unit), shape (3,) or (n, 3)."""
        return self.rotation(t)[..., :, 2]

    def angular_velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Ω(t) = ω_N·M̂ − ω_pr·N(t), rad/s, in the frame (so that Γ̇ = [Ω]×·Γ)."""
        n = self.normal(t)
        return self.omega_n * self.m_hat - self.omega_pr * n

    def centre(self, t: np.ndarray | float) -> np.ndarray:
        """Centre of the coin, mm, shape (3,) or (n, 3): X_apex + V·t′ − ½·g·t′²·K."""
        tp = np.asarray(t, dtype=float)[..., None] - self.t_apex
        return self.apex_mm + self.velocity_mm_s * tp - 0.5 * G_MM_S2 * tp * tp * self.up

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """Velocity of the centre, mm/s."""
        tp = np.asarray(t, dtype=float)[..., None] - self.t_apex
        return self.velocity_mm_s - G_MM_S2 * tp * self.up

    def points(self, body_points_mm: np.ndarray, t: np.ndarray | float) -> np.ndarray:
        """Positions, mm, of points painted on the body (body coordinates, shape (p, 3)).

        Returns shape (p, 3) for scalar ``t``, (n, p, 3) for ``t`` of shape (n,).
        """
        pts = np.asarray(body_points_mm, dtype=float)
        g = self.rotation(t)
        c = self.centre(t)
        return np.einsum("...ij,pj->...pi", g, pts) + c[..., None, :]

    def alpha(self, t: np.ndarray | float) -> np.ndarray:
        """Angle α(t), rad in (−π, π], in the coin's plane from M̂'s projection to e₁.

        Measured about N (right-hand rule); dα/dt = −ω_pr (docs/conventions.md §3, Theorem 4).
        Undefined
        (returned as 0 from the fallback direction) where N ∥ M̂.
        """
        g = self.rotation(t)
        n, e1 = g[..., :, 2], g[..., :, 0]
        mp = self.m_hat - np.sum(n * self.m_hat, axis=-1)[..., None] * n
        return np.arctan2(np.sum(np.cross(mp, e1) * n, axis=-1), np.sum(mp * e1, axis=-1))

    def clip_flight_times(self, clip_t: np.ndarray | float) -> np.ndarray:
        """Flight times (s since the release) of clip times ``clip_t``."""
        return np.asarray(clip_t, dtype=float) + self.clip_start

    def rotated(self, r: np.ndarray) -> RigidMotion:
        """The same motion expressed in another frame: vectors v ↦ r·v (r a rotation)."""
        r = np.asarray(r, dtype=float)
        return RigidMotion(coin=self.coin, m_hat=r @ self.m_hat, omega_n=self.omega_n,
                           gamma0=r @ self.gamma0, up=r @ self.up, apex_mm=r @ self.apex_mm,
                           velocity_mm_s=r @ self.velocity_mm_s, t_apex=self.t_apex,
                           clip_start=self.clip_start)


def simulate(params: TossParams) -> RigidMotion:
    """The exact motion of the toss ``params``, in its lab frame (x right, y up, z to camera).

    Parameters
    ----------
    params : TossParams

    Returns
    -------
    RigidMotion
    """
    up = _EY.copy()
    n_start = up if params.heads_up else -up
    if params.start_tilt:
        tilt_dir = _direction(up, math.pi / 2, params.start_tilt_azimuth)
        n_start = math.cos(params.start_tilt) * n_start + math.sin(params.start_tilt) * tilt_dir
    if params.m_hat is None:
        n0 = n_start
        m_hat = _direction(n0, params.psi, params.m_azimuth)
    else:
        m_hat = np.asarray(params.m_hat, dtype=float)
        if m_hat.shape != (3,) or not np.linalg.norm(m_hat) > 0:
            raise ValueError(f"m_hat must be a nonzero 3-vector, got {params.m_hat!r}")
        m_hat = m_hat / np.linalg.norm(m_hat)
        g = _perpendicular(m_hat, n_start)
        n0 = math.cos(params.psi) * m_hat + math.sin(params.psi) * g
    n0 = n0 / np.linalg.norm(n0)
    m_hat = m_hat / np.linalg.norm(m_hat)
    e1 = _perpendicular(n0, _EX)
    e1 = rotation_matrix(n0, params.spin0) @ e1
    gamma0 = np.column_stack([e1, np.cross(n0, e1), n0])
    t_apex = 0.5 * params.flight_time
    duration = (params.n_frames - 1) / params.fps
    clip_start = t_apex + params.clip_centre_s - 0.5 * duration
    if params.apex_mm is None:
        tp_ends = np.array([clip_start, clip_start + duration]) - t_apex
        drops = 0.5 * G_MM_S2 * tp_ends**2
        lo = 0.0 if tp_ends[0] <= 0.0 <= tp_ends[1] else float(drops.min())
        apex = up * 0.5 * (lo + float(drops.max()))
    else:
        apex = np.asarray(params.apex_mm, dtype=float)
    return RigidMotion(coin=params.coin, m_hat=m_hat, omega_n=params.omega_n, gamma0=gamma0,
                       up=up, apex_mm=apex,
                       velocity_mm_s=np.asarray(params.velocity_mm_s, dtype=float),
                       t_apex=t_apex, clip_start=clip_start)
