"""The coin as a homogeneous cylinder: dimensions and moments of inertia (docs/conventions.md
§3)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Coin:
    """A homogeneous cylindrical coin.

    Parameters
    ----------
    radius_mm, thickness_mm : float
        Radius ρ and thickness h, in mm.
    mass_g : float
        Mass m, in grams.
    """

    radius_mm: float = 15.3
    thickness_mm: float = 2.15
    mass_g: float = 11.34

    def __post_init__(self) -> None:
        if not (self.radius_mm > 0 and self.thickness_mm >= 0 and self.mass_g > 0):
            raise ValueError(f"invalid coin dimensions: {self}")

    @property
    def i1(self) -> float:
        """Moment of inertia about a diameter, I₁ = m(ρ² + h²/3)/4, in kg·m²."""
        m, r, h = self.mass_g * 1e-3, self.radius_mm * 1e-3, self.thickness_mm * 1e-3
        return m * (r * r + h * h / 3.0) / 4.0

    @property
    def i3(self) -> float:
        """Moment of inertia about the symmetry axis, I₃ = mρ²/2, in kg·m²."""
        m, r = self.mass_g * 1e-3, self.radius_mm * 1e-3
        return m * r * r / 2.0

    @property
    def inertia_factor(self) -> float:
        """1 − I₁/I₃ (0.49671 for the US half dollar): ω_pr/ω_N = (1 − I₁/I₃)·cos ψ."""
        return 1.0 - self.i1 / self.i3

    @property
    def thickness_ratio(self) -> float:
        """h/ρ, the thickness over the radius (dimensionless)."""
        return self.thickness_mm / self.radius_mm


US_HALF_DOLLAR = Coin()
"""The paper's coin: ρ = 15.3 mm, h = 2.15 mm, m = 11.34 g."""
