"""Drawing surface of a procedural town: label, material, instance and height rasters with
stamping helpers in metres, quadrilateral blocks and roads.

Geometry is in metres in image orientation: ``u`` east (= column * gsd) and ``v`` south
(= row * gsd) from the north-west corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim3d.textures import Material

__all__ = [
    "BUILDING",
    "CAR",
    "CLUTTER",
    "IMP",
    "LOW_VEG",
    "TREE",
    "M",
    "Canvas",
    "Quad",
    "Road",
    "cross_segments",
    "road_crossings",
]

IMP, BUILDING, LOW_VEG, TREE, CAR, CLUTTER = range(6)
"""Potsdam class ids (:data:`sim3d.classes.POTSDAM`)."""
M = Material


class Canvas:
    """Rasters being drawn, with stamping helpers in metres."""

    def __init__(self, n: int, gsd: float, ground: np.ndarray) -> None:
        self.n, self.gsd = n, gsd
        self.ground = ground
        self.top = ground.copy()
        self.labels = np.full((n, n), LOW_VEG, np.uint8)
        self.mat = np.full((n, n), M.GRASS, np.uint8)
        self.inst = np.zeros((n, n), np.int32)
        self.district = np.zeros((n, n), np.uint8)
        self.zone = np.zeros((n, n), np.int16)  # superblock id + 1 (0: none)
        self._next_id = 1

    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def base(self, p: np.ndarray) -> float:
        """Ground height (m) under point p (metres)."""
        c = int(np.clip(p[0] / self.gsd, 0, self.n - 1))
        r = int(np.clip(p[1] / self.gsd, 0, self.n - 1))
        return float(self.ground[r, c])

    def window(self, p: np.ndarray, radius: float):
        """Pixel window around p (metres) -> (slices, X (1, w), Y (h, 1)) or None if outside."""
        g = self.gsd
        c0, c1 = int(np.floor((p[0] - radius) / g)), int(np.ceil((p[0] + radius) / g)) + 1
        r0, r1 = int(np.floor((p[1] - radius) / g)), int(np.ceil((p[1] + radius) / g)) + 1
        c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, self.n), min(r1, self.n)
        if c1 <= c0 or r1 <= r0:
            return None
        x = ((np.arange(c0, c1, dtype=np.float32) + 0.5) * g)[None, :]
        y = ((np.arange(r0, r1, dtype=np.float32) + 0.5) * g)[:, None]
        return (slice(r0, r1), slice(c0, c1)), x, y

    def rect(self, p, length: float, width: float, angle: float):
        """Oriented rectangle (centre p, length along angle) -> (slices, inside, u, v) or None.

        u, v are local metres along and across the rectangle."""
        win = self.window(p, 0.5 * np.hypot(length, width) + self.gsd)
        if win is None:
            return None
        sl, x, y = win
        dx, dy = x - np.float32(p[0]), y - np.float32(p[1])
        ca, sa = np.float32(np.cos(angle)), np.float32(np.sin(angle))
        u, v = dx * ca + dy * sa, -dx * sa + dy * ca
        inside = (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)
        if not inside.any():
            return None
        return sl, inside, u, v

    def disc(self, p, radius: float):
        """Disc -> (slices, inside, r) or None; r is the distance (m) from p."""
        win = self.window(p, radius + self.gsd)
        if win is None:
            return None
        sl, x, y = win
        r = np.sqrt((x - np.float32(p[0])) ** 2 + (y - np.float32(p[1])) ** 2)
        inside = r <= radius
        if not inside.any():
            return None
        return sl, inside, r

    def poly_mask(self, pts: np.ndarray):
        """Filled polygon (k, 2) metres -> (slices, inside) or None."""
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        win = self.window((lo + hi) / 2, float(np.max(hi - lo)) / 2 + self.gsd)
        if win is None:
            return None
        sl = win[0]
        h, w = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        mask = np.zeros((h, w), np.uint8)
        px = (pts / self.gsd - [sl[1].start, sl[0].start] - 0.5) * 8
        cv2.fillPoly(mask, [np.round(px).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=3)
        return sl, mask.astype(bool)

    def paint(
        self, sl, mask, label: int, material: int, inst: int = 0, z=None, mode: str = "over"
    ) -> None:
        """Write label/material/instance and height into the masked window pixels.

        z: absolute height (scalar or window array); None = ground level. mode "max" only
        writes where z rises above the current surface (trees over lower things)."""
        top = self.top[sl]
        if z is None:
            z = self.ground[sl]
        z = np.broadcast_to(np.asarray(z, np.float32), mask.shape)
        if mode == "max":
            mask = mask & (z > top)
        self.labels[sl][mask] = label
        self.mat[sl][mask] = material
        self.inst[sl][mask] = inst
        top[mask] = z[mask]


@dataclass(frozen=True)
class Quad:
    """A quadrilateral block p0 (NW), p1 (NE), p2 (SE), p3 (SW) with local metric
    coordinates a (along p0->p1) and b (along p0->p3), bilinearly mapped."""

    p: np.ndarray

    @property
    def la(self) -> float:
        p = self.p
        return float(np.linalg.norm(p[1] - p[0]) + np.linalg.norm(p[2] - p[3])) / 2

    @property
    def lb(self) -> float:
        p = self.p
        return float(np.linalg.norm(p[3] - p[0]) + np.linalg.norm(p[2] - p[1])) / 2

    @property
    def angle(self) -> float:
        d = (self.p[1] - self.p[0]) + (self.p[2] - self.p[3])
        return float(np.arctan2(d[1], d[0]))

    def at(self, a, b) -> np.ndarray:
        s, t = np.asarray(a, float) / self.la, np.asarray(b, float) / self.lb
        s, t = s[..., None], t[..., None]
        p0, p1, p2, p3 = self.p
        return (1 - s) * (1 - t) * p0 + s * (1 - t) * p1 + s * t * p2 + (1 - s) * t * p3

    def sub(self, a0: float, a1: float, b0: float, b1: float) -> Quad:
        return Quad(self.at(np.array([a0, a1, a1, a0]), np.array([b0, b0, b1, b1])))


def cross_segments(p1, p2, q1, q2):
    """Intersection of segments p1p2 and q1q2 (metres) or None."""
    r, s = p2 - p1, q2 - q1
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-9:
        return None
    d = q1 - p1
    t = (d[0] * s[1] - d[1] * s[0]) / den
    u = (d[0] * r[1] - d[1] * r[0]) / den
    if -1e-6 <= t <= 1 + 1e-6 and -1e-6 <= u <= 1 + 1e-6:
        return p1 + t * r
    return None


@dataclass
class Road:
    p: np.ndarray
    q: np.ndarray
    width: float  # kerb to kerb plus both sidewalks, metres
    carriage: float  # carriageway width, metres
    main: bool


def road_crossings(roads: list[Road]):
    out = []
    for i in range(len(roads)):
        for j in range(i + 1, len(roads)):
            p = cross_segments(roads[i].p, roads[i].q, roads[j].p, roads[j].q)
            if p is not None:
                out.append((p, roads[i], roads[j]))
    return out
