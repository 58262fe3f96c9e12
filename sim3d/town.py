"""Procedural towns: a seeded, Potsdam-like scene with districts, roads, buildings and trees.

``TownConfig(size_m=300, seed=0, style="source").build()`` returns a :class:`Scene`
(rgb, dsm, labels on one north-up grid). The layout (labels, DSM) depends only on the
geometry fields and the seed; ``style`` changes the appearance only, so that the same town
can be rendered in a source and a target domain.

Layout: a perturbed grid of main roads splits the town into superblocks, each given a
district type: ``centre`` (perimeter blocks of 3-6 storeys, courtyards), ``residential``
(detached houses with gardens), ``industrial`` (halls with flat roofs, yards, parking
lots, containers), ``park`` (meadows, paths, tree clusters, ponds); one or more
``construction`` sites (bare soil, a pit, heaps, cabins) replace single blocks and are the rare,
hard regions. Side roads subdivide centre and residential superblocks. Ground height is a
gentle undulation of about ``terrain_amplitude_m``; buildings stand 3-29 m above it.

Internally geometry is in metres in image orientation: ``u`` east (= column * gsd) and
``v`` south (= row * gsd) from the north-west corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim3d.classes import POTSDAM
from sim3d.scene import Scene
from sim3d.textures import STYLES, Material, fractal_noise, synthesize_rgb

__all__ = ["DISTRICTS", "TownConfig", "TownLayout", "generate_layout", "generate_town"]

IMP, BUILDING, LOW_VEG, TREE, CAR, CLUTTER = range(6)
M = Material

DISTRICTS = ("centre", "residential", "industrial", "park", "construction")
"""District types; index ``k`` is the value ``k`` in :attr:`TownLayout.districts`."""


@dataclass(frozen=True)
class TownConfig:
    """Recipe of a procedural town; ``build()`` generates it."""

    size_m: float = 300.0
    """Side length of the square town in metres (100..1000)."""
    gsd: float = 0.15
    """Ground sample distance in metres per pixel (0.05..1)."""
    seed: int = 0
    """Seed of the layout and the texture noise; same config, bit-identical scene."""
    style: str = "source"
    """Appearance, a key of :data:`sim3d.textures.STYLES` (source, target, winter)."""
    district_mix: tuple[float, float, float, float] = (0.35, 0.4, 0.1, 0.15)
    """Relative shares of superblocks that are (centre, residential, industrial, park).
    Centre districts sit nearest the town centre, industrial ones at the edge."""
    construction_sites: int = 1
    """Number of blocks turned into construction sites (rare, hard regions)."""
    terrain_amplitude_m: float = 1.5
    """Gentle ground undulation: twice its standard deviation in metres, mean 0
    (0 = flat ground at 0 m)."""
    name: str = "town"
    """Scene name."""

    def __post_init__(self) -> None:
        if not 100 <= self.size_m <= 1000:
            raise ValueError(f"size_m must lie in 100..1000 m, got {self.size_m}")
        if not 0.05 <= self.gsd <= 1.0:
            raise ValueError(f"gsd must lie in 0.05..1 m/px, got {self.gsd}")
        if self.style not in STYLES:
            raise ValueError(
                f"unknown style {self.style!r}; known styles: {', '.join(sorted(STYLES))}"
            )
        mix = tuple(self.district_mix)
        if len(mix) != 4 or min(mix) < 0 or sum(mix) <= 0:
            raise ValueError(
                "district_mix needs 4 non-negative shares (centre, residential, industrial, "
                f"park) with a positive sum, got {self.district_mix}"
            )
        if self.construction_sites < 0:
            raise ValueError(f"construction_sites must be >= 0, got {self.construction_sites}")
        if not 0 <= self.terrain_amplitude_m <= 10:
            raise ValueError(
                f"terrain_amplitude_m must lie in 0..10 m, got {self.terrain_amplitude_m}"
            )

    def build(self) -> Scene:
        """Generate the town scene (a few seconds for 300 m at 0.15 m/px)."""
        return generate_town(self)


@dataclass(frozen=True, eq=False)
class TownLayout:
    """The geometry of a town before painting; all rasters (H, W), north-up."""

    labels: np.ndarray
    """uint8 Potsdam class ids."""
    dsm: np.ndarray
    """float32 surface height in metres above datum."""
    ground: np.ndarray
    """float32 bare-ground height in metres (dsm - ground is the object height)."""
    materials: np.ndarray
    """uint8 :class:`sim3d.textures.Material` codes."""
    instances: np.ndarray
    """int32 object ids (0 = none)."""
    districts: np.ndarray
    """uint8 index into :data:`DISTRICTS`."""
    gsd: float


def generate_town(config: TownConfig) -> Scene:
    """Generate the scene of ``config``: layout from the seed, then textures in its style."""
    layout_rng, texture_rng = _streams(config.seed)
    layout = generate_layout(config, layout_rng)
    style = STYLES[config.style]
    rgb = synthesize_rgb(layout.labels, layout.dsm, config.gsd, style, texture_rng,
                         materials=layout.materials, instances=layout.instances)
    counts = np.bincount(layout.districts.ravel(), minlength=len(DISTRICTS))
    meta = {
        "generator": "sim3d.town",
        "seed": int(config.seed),
        "style": config.style,
        "season": style.season,
        "sun_azimuth_deg": float(style.sun_azimuth_deg),
        "sun_elevation_deg": float(style.sun_elevation_deg),
        "size_m": float(config.size_m),
        "gsd": float(config.gsd),
        "district_mix": [float(v) for v in config.district_mix],
        "construction_sites": int(config.construction_sites),
        "terrain_amplitude_m": float(config.terrain_amplitude_m),
        "district_fractions": {
            n: float(c) / layout.districts.size for n, c in zip(DISTRICTS, counts, strict=True)
        },
    }
    return Scene(rgb=rgb, dsm=layout.dsm, labels=layout.labels, gsd=config.gsd,
                 classes=POTSDAM, name=config.name, meta=meta)


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent (layout, texture) generators of one seed."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


# --- canvas -----------------------------------------------------------------------------


class _Canvas:
    """Rasters being drawn, with stamping helpers in metres."""

    def __init__(self, n: int, gsd: float, ground: np.ndarray) -> None:
        self.n, self.gsd = n, gsd
        self.ground = ground
        self.top = ground.copy()
        self.labels = np.full((n, n), LOW_VEG, np.uint8)
        self.mat = np.full((n, n), M.GRASS, np.uint8)
        self.inst = np.zeros((n, n), np.int32)
        self.district = np.zeros((n, n), np.uint8)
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

    def paint(self, sl, mask, label: int, material: int, inst: int = 0, z=None,
              mode: str = "over") -> None:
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
class _Quad:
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

    def sub(self, a0: float, a1: float, b0: float, b1: float) -> _Quad:
        return _Quad(self.at(np.array([a0, a1, a1, a0]), np.array([b0, b0, b1, b1])))


def _cross(p1, p2, q1, q2):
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
class _Road:
    p: np.ndarray
    q: np.ndarray
    width: float  # kerb to kerb plus both sidewalks, metres
    carriage: float  # carriageway width, metres
    main: bool


# --- layout -----------------------------------------------------------------------------


def generate_layout(config: TownConfig, rng: np.random.Generator | None = None) -> TownLayout:
    """Town geometry (labels, DSM, materials, instances, districts) of ``config``.

    ``rng`` defaults to the layout stream of ``config.seed``, the one :func:`generate_town`
    uses, so ``generate_layout(c).labels`` equals ``generate_town(c).labels``.
    """
    if rng is None:
        rng = _streams(config.seed)[0]
    size, gsd = float(config.size_m), float(config.gsd)
    n = int(round(size / gsd))
    ground = np.zeros((n, n), np.float32)
    if config.terrain_amplitude_m > 0:
        ground = fractal_noise((n, n), 160.0 / gsd, rng, octaves=2)
        ground -= ground.mean()
        ground *= np.float32(0.5 * config.terrain_amplitude_m / max(float(ground.std()), 1e-6))
    cv = _Canvas(n, gsd, ground)
    cells, roads = _road_grid(size, rng)
    kinds = _assign_districts(cells, size, config.district_mix, rng)
    blocks = []
    for (raw, inset), kind in zip(cells, kinds, strict=True):
        hit = cv.poly_mask(raw.p)
        if hit is not None:
            cv.district[hit[0]][hit[1]] = DISTRICTS.index(kind)
        subs, side = _subdivide(inset, kind, rng)
        roads += side
        blocks += [(q, kind) for q in subs]
    _draw_roads(cv, roads, rng)
    # construction sites replace blocks of the centre or residential districts
    order = rng.permutation(len(blocks))
    candidates = [i for i in order if blocks[i][1] in ("centre", "residential")
                  and _visible_share(blocks[i][0], size) > 0.9]
    areas = [blocks[i][0].la * blocks[i][0].lb for i in candidates]
    candidates = [i for i, a in zip(candidates, areas, strict=True)
                  if a <= np.median(areas)]  # smaller blocks: a rare region stays rare
    for i in candidates[: config.construction_sites]:
        blocks[i] = (blocks[i][0], "construction")
    for q, kind in blocks:
        if not _on_canvas(q, size):
            continue
        if kind == "construction":
            hit = cv.poly_mask(q.p)
            if hit is not None:
                cv.district[hit[0]][hit[1]] = DISTRICTS.index("construction")
        _BLOCK_PAINTERS[kind](cv, q, rng)
    _street_furniture(cv, roads, rng)
    dsm = np.maximum(cv.top, cv.ground - 5).astype(np.float32)
    return TownLayout(labels=cv.labels, dsm=dsm, ground=cv.ground, materials=cv.mat,
                      instances=cv.inst, districts=cv.district, gsd=gsd)


def _visible_share(q: _Quad, size: float) -> float:
    """Share of a quad's bounding box that lies on the canvas."""
    lo, hi = q.p.min(axis=0), q.p.max(axis=0)
    inside = np.clip(np.minimum(hi, size) - np.maximum(lo, 0), 0, None)
    return float(np.prod(inside) / max(np.prod(hi - lo), 1e-9))


def _on_canvas(q: _Quad, size: float) -> bool:
    lo, hi = q.p.min(axis=0), q.p.max(axis=0)
    return bool(np.all(hi > 0) and np.all(lo < size))


def _road_grid(size: float, rng: np.random.Generator):
    """Main roads as a perturbed grid -> (cells [(raw quad, inset quad)], roads)."""
    ext = 40.0

    def positions() -> list[float]:
        out, x = [], rng.uniform(35, 80)
        while x < size - 35:
            out.append(x)
            x += rng.uniform(95, 135)
        return out

    def lines(pos: list[float], vertical: bool):
        out = [(-ext + 10, 0.0, 0.0)]  # off-canvas border lines, not drawn
        out += [(x, rng.normal(0, 4), rng.uniform(11, 16)) for x in pos]
        out.append((size + ext - 10, 0.0, 0.0))
        segs = []
        for x, tilt, width in out:
            a = np.array([x - tilt, -ext]) if vertical else np.array([-ext, x - tilt])
            b = np.array([x + tilt, size + ext]) if vertical else np.array([size + ext, x + tilt])
            segs.append((a, b, width))
        return segs

    vs, hs = lines(positions(), True), lines(positions(), False)
    roads = [_Road(a, b, w, w - 2 * rng.uniform(2.2, 3.2), True)
             for a, b, w in vs[1:-1] + hs[1:-1]]
    cells = []
    for i in range(len(vs) - 1):
        for j in range(len(hs) - 1):
            corners = []
            for vi, hj in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                corners.append(_cross(vs[vi][0], vs[vi][1], hs[hj][0], hs[hj][1]))
            raw = _Quad(np.array(corners))
            wl, wr, wt, wb = vs[i][2] / 2, vs[i + 1][2] / 2, hs[j][2] / 2, hs[j + 1][2] / 2
            inset = raw.sub(wl, raw.la - wr, wt, raw.lb - wb)
            cells.append((raw, inset))
    return cells, roads


def _assign_districts(cells, size: float, mix, rng: np.random.Generator) -> list[str]:
    """District type per superblock: centre near the middle, industrial at the edge."""
    centre = size / 2 + rng.normal(0, 0.08 * size, 2)
    mids = np.array([np.clip(raw.p.mean(axis=0), 0, size) for raw, _ in cells])
    visible = np.array([_visible_share(inset, size) for _, inset in cells])
    dist = np.linalg.norm(mids - centre, axis=1)
    k = len(cells)
    share = np.asarray(mix, float) / np.sum(mix)
    counts = np.floor(share * k).astype(int)
    for idx in np.argsort(-(share * k - counts))[: k - counts.sum()]:
        counts[idx] += 1
    for idx in (2, 3):  # a rare district is present whenever asked for and there is room
        if share[idx] > 0 and counts[idx] == 0 and k >= 4:
            counts[idx], counts[1] = 1, counts[1] - 1
    kinds = ["residential"] * k
    near = list(np.argsort(dist))
    for c in near[: counts[0]]:
        kinds[c] = "centre"
    rest = near[counts[0]:]
    roomy = [c for c in rest if visible[c] > 0.5] or rest
    far = roomy[len(roomy) // 2:] or roomy
    ind = list(rng.permutation(far))[: counts[2]] if counts[2] else []
    for c in ind:
        kinds[c] = "industrial"
    free = [c for c in roomy if c not in ind] or [c for c in rest if c not in ind]
    for c in list(rng.permutation(free))[: counts[3]] if counts[3] and free else []:
        kinds[c] = "park"
    return kinds


def _subdivide(q: _Quad, kind: str, rng: np.random.Generator):
    """Split a superblock by side roads -> (blocks, side roads)."""
    if kind == "centre":
        na = max(1, round(q.la / rng.uniform(55, 75)))
        nb = max(1, round(q.lb / rng.uniform(55, 75)))
    elif kind == "residential":
        na, nb = max(1, round(q.la / 130)), max(1, round(q.lb / rng.uniform(44, 54)))
    else:
        return [q], []
    width = rng.uniform(8.5, 10.5)
    carriage = width - 2 * rng.uniform(1.6, 2.2)
    hw = width / 2
    cuts_a = np.linspace(0, q.la, na + 1)
    cuts_b = np.linspace(0, q.lb, nb + 1)
    cuts_a[1:-1] += rng.uniform(-0.08, 0.08, na - 1) * q.la / na
    cuts_b[1:-1] += rng.uniform(-0.08, 0.08, nb - 1) * q.lb / nb
    roads = []
    for a in cuts_a[1:-1]:
        roads.append(_Road(q.at(a, -8.0), q.at(a, q.lb + 8.0), width, carriage, False))
    for b in cuts_b[1:-1]:
        roads.append(_Road(q.at(-8.0, b), q.at(q.la + 8.0, b), width, carriage, False))
    blocks = []
    for i in range(na):
        for j in range(nb):
            a0 = cuts_a[i] + (hw if i > 0 else 0)
            a1 = cuts_a[i + 1] - (hw if i < na - 1 else 0)
            b0 = cuts_b[j] + (hw if j > 0 else 0)
            b1 = cuts_b[j + 1] - (hw if j < nb - 1 else 0)
            blocks.append(q.sub(a0, a1, b0, b1))
    return blocks, roads


def _draw_roads(cv: _Canvas, roads: list[_Road], rng: np.random.Generator) -> None:
    """Sidewalks, carriageways, dashed centre lines and zebra crossings."""
    g, n = cv.gsd, cv.n
    pave = np.zeros((n, n), np.uint8)
    asph = np.zeros((n, n), np.uint8)
    mark = np.zeros((n, n), np.uint8)

    def px(p):
        return tuple(int(round(v * 8 / g - 4)) for v in p)

    for r in roads:
        cv2.line(pave, px(r.p), px(r.q), 1, max(1, int(round(r.width / g))), cv2.LINE_8, 3)
    for r in roads:
        cv2.line(asph, px(r.p), px(r.q), 1, max(1, int(round(r.carriage / g))), cv2.LINE_8, 3)
    stroke = max(1, int(round(0.15 / g)))
    crossings = _crossings(roads)
    for r in roads:
        d = r.q - r.p
        length = float(np.linalg.norm(d))
        d = d / length
        if r.main:
            dash, gap = 3.0, 6.0
            for s in np.arange(rng.uniform(0, dash + gap), length - dash, dash + gap):
                cv2.line(mark, px(r.p + s * d), px(r.p + (s + dash) * d), 1, stroke, cv2.LINE_8, 3)
    # no centre lines inside junctions; zebra crossings at some main junctions
    for p, ra, rb in crossings:
        rad = max(ra.width, rb.width) / 2 + 1.0
        cv2.circle(mark, px(p), int(round(rad * 8 / g)), 0, -1, cv2.LINE_8, 3)
        if not (ra.main and rb.main) or rng.random() > 0.5:
            continue
        for r, other in ((ra, rb), (rb, ra)):
            d = (r.q - r.p) / np.linalg.norm(r.q - r.p)
            nrm = np.array([-d[1], d[0]])
            for sign in (-1, 1):
                c = p + sign * d * (other.width / 2 + 2.5)
                for off in np.arange(-r.carriage / 2 + 0.5, r.carriage / 2 - 0.3, 1.0):
                    a, b = c + nrm * off - d * 1.5, c + nrm * off + d * 1.5
                    cv2.line(mark, px(a), px(b), 1, max(1, int(round(0.5 / g))), cv2.LINE_8, 3)
    mark &= asph
    for m, material in ((pave, M.PAVING), (asph, M.ASPHALT), (mark, M.MARKING)):
        sel = m.astype(bool)
        cv.labels[sel] = IMP
        cv.mat[sel] = material
    rid = cv.new_id()
    cv.inst[pave.astype(bool)] = rid


def _crossings(roads: list[_Road]):
    out = []
    for i in range(len(roads)):
        for j in range(i + 1, len(roads)):
            p = _cross(roads[i].p, roads[i].q, roads[j].p, roads[j].q)
            if p is not None:
                out.append((p, roads[i], roads[j]))
    return out


# --- objects ----------------------------------------------------------------------------


def _roof(u, v, length, width, kind: str, eave: float, rise: float):
    """Roof height above the base (m) at local coordinates; gable/hip ridge along u."""
    if kind == "flat":
        return np.float32(eave)
    across = np.clip(1 - np.abs(v) / (width / 2), 0, 1)
    if kind == "gable":
        return eave + rise * across
    if kind == "hip":
        along = np.clip((length / 2 - np.abs(u)) / (width / 2), 0, 1)
        return eave + rise * np.minimum(across, along)
    if kind == "shed":
        return eave + rise * np.clip(0.5 + v / width, 0, 1)
    raise ValueError(f"unknown roof kind {kind!r}; use flat, gable, hip or shed")


def _building(cv: _Canvas, p, length: float, width: float, angle: float, kind: str,
              eave: float, material: int, rng: np.random.Generator, pitch_deg: float = 38.0,
              details: bool = True) -> None:
    """A building with a flat, gable, hip or shed roof; eave height above ground (m)."""
    hit = cv.rect(p, length, width, angle)
    if hit is None:
        return
    sl, inside, u, v = hit
    rise = 0.0 if kind == "flat" else min(width / 2 * np.tan(np.radians(pitch_deg)), 28.5 - eave)
    base = cv.base(p)
    z = base + _roof(u, v, length, width, kind, eave, rise)
    bid = cv.new_id()
    cv.paint(sl, inside, BUILDING, material, bid, z)
    if not details:
        return
    if kind == "flat":  # rooftop units, light metal boxes
        for _ in range(rng.integers(0, 4)):
            lu, lv = rng.uniform(1.2, 3.5, 2)
            if lu > length - 2 or lv > width - 2:
                continue
            cu = rng.uniform(-(length - lu) / 2 + 1, (length - lu) / 2 - 1)
            cvv = rng.uniform(-(width - lv) / 2 + 1, (width - lv) / 2 - 1)
            c = p + cu * np.array([np.cos(angle), np.sin(angle)]) \
                + cvv * np.array([-np.sin(angle), np.cos(angle)])
            box = cv.rect(c, lu, lv, angle)
            if box is not None:
                bsl, bin_, _, _ = box
                cv.paint(bsl, bin_ & (cv.inst[bsl] == bid), BUILDING, M.ROOF_METAL, bid,
                         base + eave + rng.uniform(0.8, 1.8))
    else:  # skylights / dormer windows on the slopes
        for _ in range(rng.integers(0, 4)):
            cu = rng.uniform(-length / 2 + 1.5, length / 2 - 1.5) if length > 4 else 0.0
            cvv = rng.choice([-1, 1]) * width * rng.uniform(0.15, 0.3)
            c = p + cu * np.array([np.cos(angle), np.sin(angle)]) \
                + cvv * np.array([-np.sin(angle), np.cos(angle)])
            box = cv.rect(c, 0.9, 1.2, angle)
            if box is not None:
                bsl, bin_, _, _ = box
                keep = bin_ & (cv.inst[bsl] == bid)
                cv.paint(bsl, keep, BUILDING, M.ROOF_SLATE, bid, cv.top[bsl] + 0.12)


def _tree(cv: _Canvas, p, radius: float, height: float, rng: np.random.Generator,
          conifer: bool = False) -> None:
    """A crown of 1-3 overlapping domes (or a cone) over whatever is lower."""
    base = cv.base(p)
    tid = cv.new_id()
    crown_base = height * rng.uniform(0.3, 0.5)
    parts = 1 if conifer else int(rng.integers(1, 4))
    for k in range(parts):
        off = np.zeros(2) if k == 0 else rng.normal(0, 0.35 * radius, 2)
        rk = radius * (1.0 if k == 0 else rng.uniform(0.55, 0.85))
        hk = height * (1.0 if k == 0 else rng.uniform(0.85, 0.97))
        hit = cv.disc(p + off, rk)
        if hit is None:
            continue
        sl, inside, r = hit
        t = np.clip(r / rk, 0, 1)
        shape = (1 - t) if conifer else np.sqrt(1 - t * t)
        z = base + crown_base + (hk - crown_base) * shape
        cv.paint(sl, inside, TREE, M.CONIFER if conifer else M.TREE, tid, z, mode="max")


def _car(cv: _Canvas, p, angle: float, rng: np.random.Generator) -> None:
    """A car about 4.5 x 1.8 m, 1.0 m at bonnet and boot, 1.5 m at the cabin roof."""
    length, width = rng.uniform(4.0, 4.9), rng.uniform(1.7, 1.9)
    hit = cv.rect(p, length, width, angle)
    if hit is None:
        return
    sl, inside, u, v = hit
    cabin = (np.abs(u + 0.1 * length) < 0.28 * length) & (np.abs(v) < 0.42 * width)
    z = cv.base(p) + np.where(cabin, rng.uniform(1.45, 1.65), 1.1)
    cv.paint(sl, inside, CAR, M.CAR, cv.new_id(), z)


def _box(cv: _Canvas, p, length, width, angle, height, label, material) -> None:
    """A box-shaped object (height 0 = painted at ground level)."""
    hit = cv.rect(p, length, width, angle)
    if hit is None:
        return
    sl, inside, _, _ = hit
    z = None if height == 0 else cv.base(p) + height
    cv.paint(sl, inside, label, material, cv.new_id(), z)


def _ground(cv: _Canvas, q: _Quad, label, material, inst=None) -> None:
    hit = cv.poly_mask(q.p)
    if hit is not None:
        cv.paint(hit[0], hit[1], label, material, cv.new_id() if inst is None else inst)


def _local(q: _Quad, a: float, b: float, along: bool = True) -> tuple[np.ndarray, float]:
    return q.at(a, b), q.angle + (0.0 if along else np.pi / 2)


def _parking(cv: _Canvas, q: _Quad, rng: np.random.Generator, occupancy: float) -> None:
    """A lot of 2.5 x 5 m stalls in double rows along a, with white lines and cars."""
    _ground(cv, q, IMP, M.ASPHALT)
    g = cv.gsd
    stroke = max(1, int(round(0.12 / g)))
    b = 0.5
    while b + 5 <= q.lb - 0.5:
        for a in np.arange(1.0, q.la - 2.5, 2.5):
            for bb in (b, b + 5) if b + 5 <= q.lb - 0.5 else (b,):
                p0, p1 = q.at(a, bb), q.at(a, bb + 5 - 0.3)
                hit = cv.window((p0 + p1) / 2, 3.0)
                if hit is not None:
                    sl = hit[0]
                    m = np.zeros((sl[0].stop - sl[0].start, sl[1].stop - sl[1].start), np.uint8)
                    o = np.array([sl[1].start, sl[0].start])
                    cv2.line(m, tuple(np.round(p0 / g - o - 0.5).astype(int)),
                             tuple(np.round(p1 / g - o - 0.5).astype(int)), 1, stroke)
                    cv.paint(sl, m.astype(bool), IMP, M.MARKING)
                if a + 2.5 <= q.la - 1 and rng.random() < occupancy:
                    c, ang = _local(q, a + 1.25 + rng.normal(0, 0.1), bb + 2.5, along=False)
                    _car(cv, c, ang + rng.normal(0, 0.04), rng)
        b += 16.0


# --- district painters ------------------------------------------------------------------


def _pitched_material(rng) -> int:
    return int(rng.choice([M.ROOF_TILE, M.ROOF_SLATE], p=[0.72, 0.28]))


def _flat_material(rng) -> int:
    return int(rng.choice([M.ROOF_CONCRETE, M.ROOF_BITUMEN, M.ROOF_GRAVEL, M.ROOF_GREEN],
                          p=[0.35, 0.3, 0.3, 0.05]))


def _centre_block(cv: _Canvas, q: _Quad, rng: np.random.Generator) -> None:
    """Perimeter block: 3-6 storey houses along the streets around a courtyard."""
    la, lb = q.la, q.lb
    _ground(cv, q, IMP, M.PAVING)
    depth = rng.uniform(11, 14)
    solid = min(la, lb) < 2 * depth + 10
    if not solid:  # courtyard: patches of lawn, paving and gravel
        ca, cb = np.linspace(depth, la - depth, 3), np.linspace(depth, lb - depth, 3)
        for i in range(2):
            for j in range(2):
                mat = rng.choice([M.GRASS, M.PAVING, M.GRAVEL], p=[0.62, 0.26, 0.12])
                label = LOW_VEG if mat == M.GRASS else IMP
                _ground(cv, q.sub(ca[i], ca[i + 1], cb[j], cb[j + 1]), label, int(mat))
    edges = [  # (start a/b, end, fixed coordinate, along-a?)
        (0.0, la, 0.0, True), (0.0, la, lb, True),
        (depth, lb - depth, 0.0, False), (depth, lb - depth, la, False),
    ]
    if solid:
        edges = edges[:2]
        depth = lb / 2
    for s0, s1, fixed, along_a in edges:
        s = s0
        while s1 - s > 4:
            w = min(rng.uniform(11, 22), s1 - s)
            if s1 - s - w < 8:
                w = s1 - s
            d = depth + rng.uniform(-1.5, 1.0) if not solid else depth
            inward = d / 2 if fixed == 0 else -d / 2
            if not solid and rng.random() < 0.12:  # a gap: gateway into the courtyard
                gap = min(rng.uniform(4, 9), s1 - s)
                s += gap
                continue
            mid = s + w / 2
            c = q.at(mid, fixed + inward) if along_a else q.at(fixed + inward, mid)
            ang = q.angle if along_a else q.angle + np.pi / 2
            tall = rng.random() < 0.12
            if tall or rng.random() < 0.3:
                storeys = rng.integers(6, 9) if tall else rng.integers(3, 6)
                _building(cv, c, w, d, ang, "flat", 3.0 * storeys + 0.6, _flat_material(rng), rng)
            else:
                kind = "gable" if rng.random() < 0.8 else "hip"
                _building(cv, c, w, d, ang, kind, 3.0 * rng.integers(3, 6) + 0.5,
                          _pitched_material(rng), rng, pitch_deg=rng.uniform(30, 45))
            s += w
    if solid:
        return
    inner = q.sub(depth + 2, la - depth - 2, depth + 2, lb - depth - 2)
    if inner.la < 4 or inner.lb < 4:
        return
    for _ in range(rng.integers(3, 9)):
        c = inner.at(rng.uniform(0, inner.la), rng.uniform(0, inner.lb))
        _tree(cv, c, rng.uniform(2.5, 5.5), rng.uniform(8, 18), rng)
    if rng.random() < 0.5 and inner.lb > 8:  # a row of parked cars along the courtyard
        for a in np.arange(1.5, inner.la - 1.5, 2.6):
            c, ang = _local(inner, a, 3.0, along=False)
            if rng.random() < 0.75 and _free(cv, c, 4.8, 2.0, ang):
                _ground_rect(cv, c, 5.2, 2.6, ang, IMP, M.ASPHALT)
                _car(cv, c, ang + rng.normal(0, 0.05), rng)
    for _ in range(rng.integers(2, 7)):
        c, ang = _local(inner, rng.uniform(1, inner.la - 1), rng.uniform(1, inner.lb - 1))
        if not _free(cv, c, 4.5, 3.0, ang):
            continue
        if rng.random() < 0.6:
            _box(cv, c, rng.uniform(2, 4), rng.uniform(1.5, 3), ang, rng.uniform(1.8, 2.6),
                 CLUTTER, int(rng.choice([M.MISC, M.CONTAINER])))
        else:
            _car(cv, c, ang + rng.choice([0, np.pi / 2]), rng)
    if rng.random() < 0.4:  # a row of garages along one courtyard side
        c, ang = _local(inner, inner.la / 2, inner.lb - 3)
        _building(cv, c, min(inner.la * 0.8, 18), 5.5, ang, "flat", 3.3, M.ROOF_BITUMEN, rng,
                  details=False)


def _residential_block(cv: _Canvas, q: _Quad, rng: np.random.Generator) -> None:
    """Detached houses on plots along the two long sides, with gardens and driveways."""
    la, lb = q.la, q.lb
    rows = ((0.0, 1.0), (lb, -1.0)) if lb > 26 else ((0.0, 1.0),)
    depth = lb / len(rows)
    for edge, sign in rows:
        a = 0.0
        while la - a > 10:
            w = min(rng.uniform(17, 27), la - a)
            if la - a - w < 12:
                w = la - a
            b0, b1 = (edge, edge + depth) if sign > 0 else (edge - depth, edge)
            plot = q.sub(a, a + w, b0, b1)
            _residential_plot(cv, plot, sign, rng)
            a += w


def _residential_plot(cv: _Canvas, plot: _Quad, sign: float, rng: np.random.Generator) -> None:
    """One plot; sign +1: street at b = 0, -1: street at b = lb."""
    la, lb = plot.la, plot.lb

    def at(a, b):  # b measured from the street
        return plot.at(a, b if sign > 0 else lb - b)

    _ground(cv, plot, LOW_VEG, M.GRASS if rng.random() < 0.85 else M.MEADOW)
    if rng.random() < 0.55:  # hedges on the plot boundary
        for a in (0.4, la - 0.4):
            c = (at(a, 0.5) + at(a, lb - 0.5)) / 2
            _box(cv, c, lb - 1, 0.9, plot.angle + np.pi / 2, 1.3, LOW_VEG, M.SHRUB)
    hl = min(rng.uniform(10, 15), la - 5)
    hw = min(rng.uniform(8.5, 12), lb * 0.45)
    setback = rng.uniform(3, 7)
    ha = rng.uniform(hl / 2 + 1, la - hl / 2 - 1) if la - hl > 2 else la / 2
    roll = rng.random()
    kind = "gable" if roll < 0.55 else "hip" if roll < 0.9 else "flat"
    across = kind != "flat" and rng.random() < 0.25 and la - hw > 4
    material = _pitched_material(rng) if kind != "flat" else _flat_material(rng)
    if across:  # ridge perpendicular to the street
        hl, hw = hw, min(hl, lb * 0.45)
        ha = float(np.clip(ha, hl / 2 + 1, max(hl / 2 + 1, la - hl / 2 - 1)))
        c, ang, length, width = at(ha, setback + hw / 2), plot.angle + np.pi / 2, hw, hl
    else:
        c, ang, length, width = at(ha, setback + hw / 2), plot.angle, hl, hw
    _building(cv, c, length, width, ang, kind, rng.uniform(3.5, 6.5), material, rng,
              pitch_deg=rng.uniform(32, 48))
    # driveway beside the house with a car and maybe a garage
    side = ha - hl / 2 - 2.0 if ha - hl / 2 > 4 else ha + hl / 2 + 2.0
    if 1.5 < side < la - 1.5:
        dl = setback + hw * 0.9
        _box(cv, at(side, dl / 2), 2.8, dl, plot.angle + np.pi / 2, 0, IMP, M.PAVING)
        if rng.random() < 0.6:
            _car(cv, at(side, rng.uniform(2.6, max(2.7, dl - 2.6))), plot.angle + np.pi / 2, rng)
        garage = at(side, dl + 3)
        if rng.random() < 0.35 and _free(cv, garage, 6.4, 3.4, plot.angle + np.pi / 2):
            _building(cv, garage, 6, 3.2, plot.angle + np.pi / 2, "flat", 3.3,
                      M.ROOF_BITUMEN, rng, details=False)
    back = setback + hw + 1
    if rng.random() < 0.5:  # terrace
        _box(cv, at(ha, back + 1.2), min(5, hl), 2.8, plot.angle, 0, IMP, M.PAVING)
    for _ in range(rng.integers(1, 6)):  # garden trees and bushes
        c = at(rng.uniform(2, la - 2), rng.uniform(back + 2, lb - 1.5)) if lb - back > 4 else None
        if c is None:
            break
        if rng.random() < 0.35:
            _tree(cv, c, rng.uniform(1.0, 2.0), rng.uniform(1.2, 2.5), rng)
        else:
            _tree(cv, c, rng.uniform(2.0, 4.5), rng.uniform(5, 13), rng,
                  conifer=rng.random() < 0.15)
    if rng.random() < 0.2 and lb - back > 7:  # trampoline or play equipment
        c = at(rng.uniform(3, la - 3), rng.uniform(back + 2.5, lb - 2.5))
        hit = cv.disc(c, rng.uniform(1.5, 2.2))
        if hit is not None:
            cv.paint(hit[0], hit[1], CLUTTER, M.MISC, cv.new_id(), cv.base(c) + 0.9)
    if rng.random() < 0.7 and lb - back > 5:  # garden shed
        _box(cv, at(rng.uniform(2, la - 2), lb - 2.2), rng.uniform(2, 3), rng.uniform(2, 2.8),
             plot.angle, rng.uniform(2.0, 2.5), CLUTTER, M.MISC)
    if rng.random() < 0.06 and lb - back > 8:  # pool
        _box(cv, at(la / 2, back + 4), 7, 3.5, plot.angle, 0, CLUTTER, M.WATER)


def _industrial_block(cv: _Canvas, q: _Quad, rng: np.random.Generator) -> None:
    """Halls with flat or shallow roofs, asphalt yards, parking lots, containers, trucks."""
    la, lb = q.la, q.lb
    _ground(cv, q, IMP, M.ASPHALT)
    n_parts = max(1, int(round(la / rng.uniform(45, 70))))
    cuts = np.linspace(0, la, n_parts + 1)
    for i in range(n_parts):
        part = q.sub(cuts[i], cuts[i + 1], 0, lb)
        pa, pb = part.la, part.lb
        hl, hb = pa * rng.uniform(0.6, 0.82), pb * rng.uniform(0.45, 0.65)
        north = rng.random() < 0.5
        hb0 = 4.0 if north else pb - 4.0 - hb
        c, ang = _local(part, pa / 2, hb0 + hb / 2)
        kind = "gable" if rng.random() < 0.3 else "flat"
        mat = int(rng.choice([M.ROOF_METAL, M.ROOF_BITUMEN, M.ROOF_GRAVEL, M.ROOF_CONCRETE],
                             p=[0.4, 0.3, 0.2, 0.1]))
        _building(cv, c, hl, hb, ang, kind, rng.uniform(7, 14), mat, rng, pitch_deg=7)
        if kind == "flat":  # skylight strips
            for k in np.linspace(-hl / 2 + 4, hl / 2 - 4, int(hl // 8)):
                sc = c + k * np.array([np.cos(ang), np.sin(ang)])
                hit = cv.rect(sc, 1.6, hb * 0.7, ang)
                if hit is not None:
                    sl, ins, _, _ = hit
                    keep = ins & (cv.labels[sl] == BUILDING)
                    cv.paint(sl, keep, BUILDING, M.ROOF_SLATE if mat == M.ROOF_METAL
                             else M.ROOF_METAL, int(cv.inst[sl][keep].max(initial=0)),
                             cv.top[sl] + 0.3)
        yard0, yard1 = (hb0 + hb + 3, pb - 1) if north else (1, hb0 - 3)
        if yard1 - yard0 < 6:
            continue
        roll = rng.random()
        yard = part.sub(2, pa - 2, yard0, yard1)
        if roll < 0.45:
            _parking(cv, yard, rng, occupancy=rng.uniform(0.5, 0.9))
        elif roll < 0.8:  # container and pallet yard
            if rng.random() < 0.5:
                _ground(cv, yard, IMP, M.GRAVEL)
            rows_b = np.arange(1.5, yard.lb - 2.4, rng.uniform(3.5, 5))
            for b in rows_b:
                a = rng.uniform(0.5, 4)
                while a + 6.1 < yard.la - 0.5:
                    if rng.random() < 0.8:
                        c2, ang2 = _local(yard, a + 3.05, b + 1.2)
                        _box(cv, c2, 6.0, 2.4, ang2, 2.6 * rng.integers(1, 4), CLUTTER,
                             M.CONTAINER)
                    a += 6.3
        else:  # trucks at the loading docks
            for k in range(int(rng.integers(1, 4))):
                c2, ang2 = _local(yard, 4 + k * 4.0, min(yard.lb / 2, 8), along=False)
                _box(cv, c2, 13.0, 2.55, ang2, 3.8, CLUTTER, M.MISC)
    for _ in range(rng.integers(2, 8)):  # trees along the block edge
        c = q.at(rng.uniform(1, la - 1), rng.choice([1.5, lb - 1.5]))
        _tree(cv, c, rng.uniform(2.5, 4.5), rng.uniform(7, 14), rng)


def _park_block(cv: _Canvas, q: _Quad, rng: np.random.Generator) -> None:
    """Lawns and meadows, winding paths, tree clusters, a pond, a playground."""
    la, lb = q.la, q.lb
    _ground(cv, q, LOW_VEG, M.GRASS)
    hit = cv.poly_mask(q.p)
    if hit is not None:  # unmown meadow in irregular patches
        sl, inside = hit
        shape = inside.shape
        patch = fractal_noise(shape, 25.0 / cv.gsd, rng, octaves=2) > 0.4
        cv.paint(sl, inside & patch, LOW_VEG, M.MEADOW, cv.new_id())
    ends = [q.at(la / 2, 0), q.at(la / 2, lb), q.at(0, lb / 2), q.at(la, lb / 2)]
    g = cv.gsd
    path = np.zeros((cv.n, cv.n), np.uint8)
    for i, j in ((0, 1), (2, 3)):
        t = np.linspace(0, 1, 40)[:, None]
        nrm = np.array([-(ends[j] - ends[i])[1], (ends[j] - ends[i])[0]])
        nrm = nrm / np.linalg.norm(nrm)
        wob = rng.uniform(4, 10) * np.sin(np.pi * t * rng.uniform(1, 2.5) + rng.uniform(0, 6))
        pts = ends[i] + t * (ends[j] - ends[i]) + wob * nrm
        cv2.polylines(path, [np.round(pts * 8 / g - 4).astype(np.int32)], False, 1,
                      max(1, int(round(rng.uniform(2.5, 3.5) / g))), cv2.LINE_8, 3)
    hit = cv.poly_mask(q.p)
    if hit is not None:
        sl, inside = hit
        cv.paint(sl, inside & path[sl].astype(bool), IMP, M.GRAVEL, cv.new_id())
    if rng.random() < 0.5:
        c = q.at(rng.uniform(0.25, 0.75) * la, rng.uniform(0.25, 0.75) * lb)
        _ellipse_ground(cv, c, rng.uniform(8, 16), rng.uniform(5, 10), rng.uniform(0, np.pi),
                        CLUTTER, M.WATER)
    if rng.random() < 0.5:
        c, ang = _local(q, rng.uniform(10, la - 10), rng.uniform(10, lb - 10))
        _box(cv, c, rng.uniform(8, 12), rng.uniform(6, 10), ang, 0, CLUTTER, M.SAND)
    for _ in range(max(2, int(la * lb / rng.uniform(1200, 2000)))):  # clusters, coniferous too
        cc = np.array([rng.uniform(0, la), rng.uniform(0, lb)])
        spread = rng.uniform(5, 13)
        conifer = rng.random() < 0.3
        for _ in range(rng.integers(8, 26)):
            a, b = cc + rng.normal(0, spread, 2)
            if 0 <= a <= la and 0 <= b <= lb:
                _tree(cv, q.at(a, b), rng.uniform(2.5, 5.5), rng.uniform(9, 22), rng,
                      conifer=conifer and rng.random() < 0.8)
    for _ in range(rng.integers(3, 10)):  # solitary trees
        _tree(cv, q.at(rng.uniform(0, la), rng.uniform(0, lb)), rng.uniform(3, 6.5),
              rng.uniform(10, 24), rng)


def _construction_block(cv: _Canvas, q: _Quad, rng: np.random.Generator) -> None:
    """Bare soil, a pit, a half-built concrete structure, heaps, site cabins, machines."""
    la, lb = q.la, q.lb
    _ground(cv, q, CLUTTER, M.SOIL)
    pit = q.sub(la * 0.15, la * rng.uniform(0.45, 0.6), lb * 0.2, lb * rng.uniform(0.55, 0.8))
    hit = cv.poly_mask(pit.p)
    if hit is not None:
        cv.paint(hit[0], hit[1], CLUTTER, M.SOIL, cv.new_id(), cv.ground[hit[0]] - 3.0)
    c, ang = _local(q, la * 0.75, lb * 0.55)
    _building(cv, c, min(20, la * 0.3), min(14, lb * 0.4), ang, "flat", rng.uniform(3.5, 7),
              M.ROOF_CONCRETE, rng, details=False)
    for _ in range(rng.integers(3, 8)):  # heaps of sand and gravel
        c = q.at(rng.uniform(3, la - 3), rng.uniform(3, lb - 3))
        r = rng.uniform(2, 4)
        hit = cv.disc(c, r)
        if hit is not None:
            sl, ins, rr = hit
            z = cv.base(c) + rng.uniform(1, 3) * (1 - (rr / r) ** 2)
            cv.paint(sl, ins, CLUTTER, int(rng.choice([M.SAND, M.GRAVEL])), cv.new_id(), z)
    for k in range(rng.integers(2, 5)):  # site cabins and material stacks
        c, ang = _local(q, 4 + 6.5 * k, lb - 3)
        _box(cv, c, 6.0, 2.4, ang, 2.6, CLUTTER, M.CONTAINER)
    for _ in range(rng.integers(3, 9)):
        c, ang = _local(q, rng.uniform(3, la - 3), rng.uniform(3, lb - 3))
        _box(cv, c, rng.uniform(1.5, 4), rng.uniform(1.2, 2.5), ang + rng.uniform(0, 3),
             rng.uniform(0.5, 1.5), CLUTTER, M.MISC)
    for _ in range(rng.integers(1, 3)):  # excavators, dumpers
        c, ang = _local(q, rng.uniform(5, la - 5), rng.uniform(5, lb - 5))
        _box(cv, c, 5.5, 2.8, ang + rng.uniform(0, 3), 3.0, CLUTTER, M.MISC)
    for _ in range(rng.integers(0, 3)):  # scaffolding and formwork stacks
        c, ang = _local(q, rng.uniform(4, la - 4), rng.uniform(4, lb - 4))
        _box(cv, c, rng.uniform(4, 8), rng.uniform(2, 3), ang, rng.uniform(1, 2.5), CLUTTER,
             M.CONTAINER)


def _ground_rect(cv, c, length, width, ang, label, material) -> None:
    hit = cv.rect(c, length, width, ang)
    if hit is not None:
        sl, inside, _, _ = hit
        keep = inside & (cv.labels[sl] != BUILDING) & (cv.labels[sl] != TREE)
        cv.paint(sl, keep, label, material, cv.new_id())


def _ellipse_ground(cv, c, ra, rb, ang, label, material) -> None:
    hit = cv.rect(c, 2 * ra, 2 * rb, ang)
    if hit is not None:
        sl, _, u, v = hit
        cv.paint(sl, (u / ra) ** 2 + (v / rb) ** 2 <= 1, label, material, cv.new_id())


_BLOCK_PAINTERS = {
    "centre": _centre_block,
    "residential": _residential_block,
    "industrial": _industrial_block,
    "park": _park_block,
    "construction": _construction_block,
}


def _street_furniture(cv: _Canvas, roads: list[_Road], rng: np.random.Generator) -> None:
    """Street trees on sidewalks, cars parked at the kerbs and driving in the lanes."""
    junctions = np.array([p for p, _, _ in _crossings(roads)] or [[-1e9, -1e9]])
    g = cv.gsd
    for r in roads:
        d = r.q - r.p
        length = float(np.linalg.norm(d))
        d = d / length
        nrm = np.array([-d[1], d[0]])
        ang = float(np.arctan2(d[1], d[0]))
        for side in (-1, 1):
            if rng.random() < (0.65 if r.main else 0.3):
                lat = side * (r.width / 2 - (r.width - r.carriage) / 4)
                for s in np.arange(rng.uniform(0, 10), length, rng.uniform(9, 13)):
                    p = r.p + s * d + lat * nrm
                    if np.min(np.linalg.norm(junctions - p, axis=1)) > 11:
                        _tree(cv, p, rng.uniform(3, 5), rng.uniform(10, 18), rng)
        park_p = 0.7 if r.main else 0.6
        for side in (-1, 1):
            lat = side * (r.carriage / 2 - 1.15)
            for s in np.arange(rng.uniform(0, 6), length, 6.0):
                if rng.random() > park_p:
                    continue
                p = r.p + s * d + lat * nrm
                if np.min(np.linalg.norm(junctions - p, axis=1)) < r.width / 2 + 9:
                    continue
                probe = p + side * nrm * (r.width - r.carriage)
                ci, ri = int(probe[0] / g), int(probe[1] / g)
                if not (0 <= ci < cv.n and 0 <= ri < cv.n) or cv.mat[ri, ci] == M.ASPHALT:
                    continue
                if _lane_free(cv, p, ang):
                    _car(cv, p, ang + rng.normal(0, 0.02), rng)
        for _ in range(rng.integers(0, 3)):  # kiosks, recycling bins, barriers on sidewalks
            s = rng.uniform(0, length)
            lat = rng.choice([-1, 1]) * (r.width / 2 - (r.width - r.carriage) / 4)
            p = r.p + s * d + lat * nrm
            if np.min(np.linalg.norm(junctions - p, axis=1)) > 8 and _free(cv, p, 3, 2, ang):
                _box(cv, p, rng.uniform(1.5, 3.0), rng.uniform(1.0, 1.6), ang,
                     rng.uniform(1.2, 2.6), CLUTTER, int(rng.choice([M.CONTAINER, M.MISC])))
        if r.main:
            for _ in range(rng.integers(2, 8)):
                s = rng.uniform(0, length)
                lat = rng.choice([-1, 1]) * r.carriage / 4
                p = r.p + s * d + lat * nrm
                if np.min(np.linalg.norm(junctions - p, axis=1)) > 6 and _lane_free(cv, p, ang):
                    _car(cv, p, ang + rng.normal(0, 0.02), rng)


def _free(cv: _Canvas, p, length: float, width: float, ang: float) -> bool:
    """Whether an oriented rectangle holds no building, car or clutter yet."""
    hit = cv.rect(p, length, width, ang)
    if hit is None:
        return False
    sl, inside, _, _ = hit
    lab = cv.labels[sl][inside]
    return not bool(np.any((lab == BUILDING) | (lab == CAR) | (lab == CLUTTER)))


def _lane_free(cv: _Canvas, p, ang: float) -> bool:
    hit = cv.rect(p, 5.0, 2.0, ang)
    if hit is None:
        return False
    sl, inside, _, _ = hit
    m = cv.mat[sl][inside]
    return bool(np.all((m == M.ASPHALT) | (m == M.MARKING)))
