"""Town configuration and generation: the road grid, districts and blocks of the layout,
painted by :mod:`sim3d.town.districts`, then textured in a style."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim3d.classes import POTSDAM
from sim3d.scene import Scene
from sim3d.textures import STYLES, fractal_noise, synthesize_rgb
from sim3d.town.canvas import IMP, Canvas, M, Quad, Road, cross_segments, road_crossings
from sim3d.town.districts import BLOCK_PAINTERS, paint_street_furniture
from sim3d.town.places import place_rare_zones, place_rng, place_tints, vary_materials

__all__ = ["DISTRICTS", "TownConfig", "TownLayout", "generate_layout", "generate_town"]

DISTRICTS = ("centre", "residential", "industrial", "park", "construction", "depot", "parking")
"""District types; index ``k`` is the value ``k`` in :attr:`TownLayout.districts`. Depot
and parking districts exist only in rare zones (``TownConfig.rare_zones``)."""


GENERATOR_VERSION = 1
"""Revision of the generator's output: part of the cache key of built recipe scenes. Bump
it with any change that makes the same TownConfig give another scene."""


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
    place_variety: float = 0.0
    """Strength of appearance by place, 0..1 (:mod:`sim3d.town.places`): each superblock's
    roof, lawn and tree kinds and its colours' gains, tints and palette share; 0: one
    appearance everywhere (today's towns)."""
    rare_zones: int = 0
    """Clusters of superblocks turned into rare districts (depot, parking, construction,
    in turn) around seeded points away from the centre; 0: none."""
    rare_zone_blocks: int = 2
    """Superblocks per rare zone (1..6)."""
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
        # Recipes come from TOML: a float or negative seed would only fail deep in the build.
        for name in ("seed", "construction_sites", "rare_zones", "rare_zone_blocks"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if not 0 <= self.place_variety <= 1:
            raise ValueError(f"place_variety must lie in 0..1, got {self.place_variety}")
        if self.rare_zones > 6 or not 1 <= self.rare_zone_blocks <= 6:
            raise ValueError(
                f"rare_zones must lie in 0..6 and rare_zone_blocks in 1..6, got "
                f"{self.rare_zones} and {self.rare_zone_blocks}"
            )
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
    zones: np.ndarray | None = None
    """int16 superblock id + 1 of each pixel (0: none), the places of
    :mod:`sim3d.town.places`."""
    rare_centres: np.ndarray | None = None
    """(Z, 2) metres (u east, v south): the centres the rare zones were placed around."""


def generate_town(config: TownConfig) -> Scene:
    """Generate the scene of ``config``: layout from the seed, then textures in its style."""
    layout_rng, texture_rng = _streams(config.seed)
    layout = generate_layout(config, layout_rng)
    style = STYLES[config.style]
    tints = None
    if config.place_variety > 0:
        tints = place_tints(layout.zones, config.place_variety, place_rng(config.seed, 2))
    rgb = synthesize_rgb(
        layout.labels,
        layout.dsm,
        config.gsd,
        style,
        texture_rng,
        materials=layout.materials,
        instances=layout.instances,
        tints=tints,
    )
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
        "place_variety": float(config.place_variety),
        "rare_zones": int(config.rare_zones),
        # in scene coordinates: x east, y north from the south-west corner, metres
        "rare_zone_centres_m": [
            [float(u), float(config.size_m - v)] for u, v in layout.rare_centres
        ],
        "district_fractions": {
            n: float(c) / layout.districts.size for n, c in zip(DISTRICTS, counts, strict=True)
        },
    }
    return Scene(
        rgb=rgb,
        dsm=layout.dsm,
        labels=layout.labels,
        gsd=config.gsd,
        classes=POTSDAM,
        name=config.name,
        meta=meta,
    )


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent (layout, texture) generators of one seed."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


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
    cv = Canvas(n, gsd, ground)
    cells, roads = _road_grid(size, rng)
    kinds = _assign_districts(cells, size, config.district_mix, rng)
    rare_centres = np.zeros((0, 2))
    if config.rare_zones:
        mids = np.array([np.clip(raw.p.mean(axis=0), 0, size) for raw, _ in cells])
        visible = np.array([_visible_share(inset, size) for _, inset in cells])
        kinds, rare_centres = place_rare_zones(
            mids,
            visible,
            kinds,
            size,
            config.rare_zones,
            config.rare_zone_blocks,
            place_rng(config.seed, 0),
        )
    blocks = []
    for index, ((raw, inset), kind) in enumerate(zip(cells, kinds, strict=True)):
        hit = cv.poly_mask(raw.p)
        if hit is not None:
            cv.district[hit[0]][hit[1]] = DISTRICTS.index(kind)
            cv.zone[hit[0]][hit[1]] = index + 1
        subs, side = _subdivide(inset, kind, rng)
        roads += side
        blocks += [(q, kind) for q in subs]
    _draw_roads(cv, roads, rng)
    # construction sites replace blocks of the centre or residential districts
    order = rng.permutation(len(blocks))
    candidates = [
        i
        for i in order
        if blocks[i][1] in ("centre", "residential") and _visible_share(blocks[i][0], size) > 0.9
    ]
    areas = [blocks[i][0].la * blocks[i][0].lb for i in candidates]
    candidates = [
        i for i, a in zip(candidates, areas, strict=True) if a <= np.median(areas)
    ]  # smaller blocks: a rare region stays rare
    for i in candidates[: config.construction_sites]:
        blocks[i] = (blocks[i][0], "construction")
    for q, kind in blocks:
        if not _on_canvas(q, size):
            continue
        if kind == "construction":
            hit = cv.poly_mask(q.p)
            if hit is not None:
                cv.district[hit[0]][hit[1]] = DISTRICTS.index("construction")
        BLOCK_PAINTERS[kind](cv, q, rng)
    paint_street_furniture(cv, roads, rng)
    if config.place_variety > 0:
        cv.mat = vary_materials(
            cv.mat, cv.inst, cv.zone, config.place_variety, place_rng(config.seed, 1)
        )
    dsm = np.maximum(cv.top, cv.ground - 5).astype(np.float32)
    return TownLayout(
        labels=cv.labels,
        dsm=dsm,
        ground=cv.ground,
        materials=cv.mat,
        instances=cv.inst,
        districts=cv.district,
        gsd=gsd,
        zones=cv.zone,
        rare_centres=rare_centres,
    )


def _visible_share(q: Quad, size: float) -> float:
    """Share of a quad's bounding box that lies on the canvas."""
    lo, hi = q.p.min(axis=0), q.p.max(axis=0)
    inside = np.clip(np.minimum(hi, size) - np.maximum(lo, 0), 0, None)
    return float(np.prod(inside) / max(np.prod(hi - lo), 1e-9))


def _on_canvas(q: Quad, size: float) -> bool:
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
    roads = [Road(a, b, w, w - 2 * rng.uniform(2.2, 3.2), True) for a, b, w in vs[1:-1] + hs[1:-1]]
    cells = []
    for i in range(len(vs) - 1):
        for j in range(len(hs) - 1):
            corners = []
            for vi, hj in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                corners.append(cross_segments(vs[vi][0], vs[vi][1], hs[hj][0], hs[hj][1]))
            raw = Quad(np.array(corners))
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
    rest = near[counts[0] :]
    roomy = [c for c in rest if visible[c] > 0.5] or rest
    far = roomy[len(roomy) // 2 :] or roomy
    ind = list(rng.permutation(far))[: counts[2]] if counts[2] else []
    for c in ind:
        kinds[c] = "industrial"
    free = [c for c in roomy if c not in ind] or [c for c in rest if c not in ind]
    for c in list(rng.permutation(free))[: counts[3]] if counts[3] and free else []:
        kinds[c] = "park"
    return kinds


def _subdivide(q: Quad, kind: str, rng: np.random.Generator):
    """Split a superblock by side roads -> (blocks, side roads)."""
    if kind in ("centre", "construction"):  # a construction zone: sites along site roads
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
        roads.append(Road(q.at(a, -8.0), q.at(a, q.lb + 8.0), width, carriage, False))
    for b in cuts_b[1:-1]:
        roads.append(Road(q.at(-8.0, b), q.at(q.la + 8.0, b), width, carriage, False))
    blocks = []
    for i in range(na):
        for j in range(nb):
            a0 = cuts_a[i] + (hw if i > 0 else 0)
            a1 = cuts_a[i + 1] - (hw if i < na - 1 else 0)
            b0 = cuts_b[j] + (hw if j > 0 else 0)
            b1 = cuts_b[j + 1] - (hw if j < nb - 1 else 0)
            blocks.append(q.sub(a0, a1, b0, b1))
    return blocks, roads


def _draw_roads(cv: Canvas, roads: list[Road], rng: np.random.Generator) -> None:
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
    crossings = road_crossings(roads)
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
