"""Flight model of the UAV: a point mass with a speed and an acceleration limit.

Every leg between two waypoints is flown along a straight line with a trapezoidal speed
profile: accelerate at ``max_accel_mps2`` from rest, cruise at ``max_speed_mps``, brake to
rest at the next waypoint. A leg too short to reach the maximum speed has a triangular
profile. The vehicle stops at *every* vertex of a path, including the intermediate vertices
of a path planned around an obstacle: this is conservative (a real vehicle could round the
corners) and honest (a flight time is never under-estimated). Climbs and descents obey the
same limits as horizontal flight (the limits are on the 3D speed and acceleration).

Altitudes are heights above the scene's datum (the scene frame's z = 0), in metres, like
every z coordinate in sim3d. The flight-time budget of a mission is kept by :class:`Budget`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Budget", "BudgetExceededError", "FlightConfig", "FlightError", "FlightModel"]


class FlightError(ValueError):
    """Flight parameters, distances or budgets are not usable; the message says what to change."""


class BudgetExceededError(FlightError):
    """A charge would spend more flight time than the budget has left."""


@dataclass(frozen=True)
class FlightConfig:
    """Vehicle limits and the safety rules of a mission.

    Speed and acceleration default to the reference system's; the altitude limits and the
    clearance are semial's choices (they bracket the reference's 30 m flight altitude).
    """

    max_speed_mps: float = 2.0
    """Maximum 3D speed, metres per second."""
    max_accel_mps2: float = 2.0
    """Maximum acceleration and deceleration, metres per second squared."""
    min_altitude_m: float = 10.0
    """Lowest allowed flight height above the scene datum (z = 0), metres. Keeps the vehicle
    above trees and low roofs even where the surface clearance would allow lower flight."""
    max_altitude_m: float = 60.0
    """Highest allowed flight height above the scene datum, metres (a 90 degree camera sees
    a 120 m wide footprint from there over ground at z = 0)."""
    clearance_m: float = 5.0
    """Smallest allowed 3D distance between the vehicle and the surface, metres."""

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "max_accel_mps2", "clearance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise FlightError(f"{name} must be a positive finite number, got {value}")
        lo, hi = self.min_altitude_m, self.max_altitude_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FlightError(
                f"altitude limits must be finite with min_altitude_m < max_altitude_m, got "
                f"{lo} and {hi} metres"
            )

    def build(self) -> FlightModel:
        return FlightModel(self)


class FlightModel:
    """Flight times of legs and paths under a :class:`FlightConfig`."""

    def __init__(self, config: FlightConfig) -> None:
        self.config = config

    @property
    def full_speed_distance_m(self) -> float:
        """Shortest leg (metres) that reaches the maximum speed: v^2 / a."""
        v, a = self.config.max_speed_mps, self.config.max_accel_mps2
        return v * v / a

    def leg_time(self, distance_m: np.ndarray | float) -> np.ndarray | float:
        """Flight time (seconds) of straight legs from rest to rest.

        distance_m: scalar or array (...) of leg lengths in metres, finite and >= 0.
        Returns the same shape (a float for a scalar): ``d / v + v / a`` when the leg is at
        least ``v^2 / a`` long (trapezoid), else ``2 sqrt(d / a)`` (triangle).
        """
        d = np.asarray(distance_m, dtype=np.float64)
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise FlightError(
                f"leg distances must be finite and non-negative metres, got "
                f"{d[~(np.isfinite(d) & (d >= 0))].ravel()[:5].tolist()}"
            )
        v, a = self.config.max_speed_mps, self.config.max_accel_mps2
        t = np.where(d >= v * v / a, d / v + v / a, 2.0 * np.sqrt(d / a))
        return float(t) if t.ndim == 0 else t

    def reach(self, time_s: np.ndarray | float) -> np.ndarray | float:
        """Longest straight leg (metres) flown from rest to rest in ``time_s`` seconds.

        The inverse of :meth:`leg_time`: ``v (t - v / a)`` for ``t >= 2 v / a``, else
        ``a t^2 / 4``. Same shape rules as :meth:`leg_time`.
        """
        t = np.asarray(time_s, dtype=np.float64)
        if not np.all(np.isfinite(t)) or np.any(t < 0):
            raise FlightError(f"flight times must be finite and non-negative seconds, got {t}")
        v, a = self.config.max_speed_mps, self.config.max_accel_mps2
        d = np.where(t >= 2 * v / a, v * (t - v / a), a * t * t / 4.0)
        return float(d) if d.ndim == 0 else d

    def path_time(self, points: np.ndarray) -> float:
        """Flight time (seconds) of a polyline path, stopping at every vertex.

        points: (N, 3) metres, N >= 1; a single point takes 0 s.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise FlightError(f"a path must be an (N, 3) array with N >= 1, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise FlightError("a path holds non-finite coordinates; check the planner's output")
        lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
        return float(np.sum(self.leg_time(lengths)))


class Budget:
    """Flight-time budget of one mission, in seconds.

    ``charge`` is the only way to spend it; a charge beyond what is left raises
    :class:`BudgetExceededError` and spends nothing, so the budget is never exceeded.
    """

    def __init__(self, total_s: float) -> None:
        total_s = float(total_s)
        if not (math.isfinite(total_s) and total_s >= 0):
            raise FlightError(
                f"a flight-time budget must be a finite number of seconds >= 0, got {total_s}"
            )
        self.total_s = total_s
        # Kept as the remainder (not the sum spent): ``remaining - s`` for ``s <= remaining``
        # is never negative in floating point, so the budget cannot be overdrawn by rounding.
        self._remaining_s = total_s

    @property
    def spent_s(self) -> float:
        return self.total_s - self._remaining_s

    @property
    def remaining_s(self) -> float:
        return self._remaining_s

    def fits(self, seconds: float) -> bool:
        """Whether ``seconds`` of flight can still be charged."""
        return bool(seconds <= self.remaining_s)

    def charge(self, seconds: float) -> float:
        """Spend ``seconds`` (finite, >= 0) of flight time; returns the seconds left."""
        seconds = float(seconds)
        if not (math.isfinite(seconds) and seconds >= 0):
            raise FlightError(f"a charge must be a finite number of seconds >= 0, got {seconds}")
        if seconds > self.remaining_s:
            raise BudgetExceededError(
                f"charging {seconds:.3f} s exceeds the budget: {self.remaining_s:.3f} s of "
                f"{self.total_s:.3f} s left; plan a shorter leg or end the mission"
            )
        self._remaining_s -= seconds
        return self._remaining_s

    def __repr__(self) -> str:
        return f"Budget(total_s={self.total_s}, remaining_s={self._remaining_s})"
