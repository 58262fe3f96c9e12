"""Per-class texture synthesis: class layouts (+ heights) -> a plausible aerial orthophoto.

Used by the procedural town generator and reusable by importers that only have a class
layout (e.g. a rasterised classified point cloud). Appearance comes from three inputs:

* ``labels`` (H, W) uint8 Potsdam class ids (see :mod:`sim3d.classes`);
* an optional ``materials`` (H, W) uint8 raster of :class:`Material` codes that refines a
  class (a building's roof material, a road's lane marking); ``Material.AUTO`` (0) pixels
  get a material chosen from their class;
* an optional ``instances`` (H, W) int32 raster of object ids: pixels of one object share
  a colour draw (each roof its own tile colour, each car its own paint). Without it the
  connected components of each class are the objects.

A :class:`Style` fixes palette, season and sun; ``STYLES["source"]`` and ``STYLES["target"]``
differ enough for a real domain gap. Heights (a DSM in metres) add slope shading and
cast shadows (:func:`cast_shadows`).

Raster convention as in :mod:`sim3d.scene`: north-up, row 0 is the northern edge, sun
azimuth in degrees clockwise from north, elevation in degrees above the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np

from sim3d.classes import IGNORE

__all__ = [
    "Material",
    "PlaceTints",
    "STYLES",
    "Style",
    "cast_shadows",
    "default_materials",
    "fractal_noise",
    "label_instances",
    "slope_shading",
    "synthesize_rgb",
]

RGB = tuple[int, int, int]


class Material(IntEnum):
    """Appearance codes that refine a class; the class itself stays in the label raster."""

    AUTO = 0
    ASPHALT = 1
    PAVING = 2
    MARKING = 3
    GRAVEL = 4
    ROOF_TILE = 10
    ROOF_SLATE = 11
    ROOF_CONCRETE = 12
    ROOF_BITUMEN = 13
    ROOF_GRAVEL = 14
    ROOF_METAL = 15
    ROOF_GREEN = 16
    GRASS = 20
    MEADOW = 21
    SHRUB = 22
    TREE = 30
    CONIFER = 31
    CAR = 40
    SOIL = 50
    SAND = 51
    CONTAINER = 52
    MISC = 53
    WATER = 54


@dataclass(frozen=True)
class PlaceTints:
    """Colours by place (drawn by :func:`sim3d.town.places.place_tints`), for
    :func:`synthesize_rgb`."""

    zone: np.ndarray
    """(H, W) int zone (superblock) id of each pixel; 0: none."""
    gain: np.ndarray
    """(Z, 256, 3) float32 colour gain per zone, material and channel (1: as painted)."""
    keep: np.ndarray
    """(Z, 256, 16) bool: which of a material's palette choices a zone's objects draw from
    (a zone that keeps none of a material's choices draws from all)."""


@dataclass(frozen=True)
class Style:
    """Palette, season and sun of a synthetic orthophoto. Colours are sRGB 0..255 triples;
    a tuple of several colours is a set of choices drawn per object."""

    name: str = "source"
    """Name used in scene metadata."""
    season: str = "summer"
    """Free-form season tag (summer, autumn, winter); recorded in metadata."""
    sun_azimuth_deg: float = 155.0
    """Sun azimuth, degrees clockwise from north."""
    sun_elevation_deg: float = 50.0
    """Sun elevation above the horizon in degrees; low sun gives long shadows."""
    ambient: float = 0.42
    """Share of the light that reaches shadowed surfaces (0 black shadows, 1 no shadows)."""
    sun_colour: tuple[float, float, float] = (1.03, 1.0, 0.95)
    """Multiplier of direct sunlight per RGB channel."""
    sky_colour: tuple[float, float, float] = (0.86, 0.94, 1.12)
    """Multiplier of the ambient (sky) light per RGB channel; bluish shadows."""
    brightness: float = 1.0
    """Global gain after lighting."""
    contrast: float = 1.0
    """Contrast around mid-grey after lighting."""
    saturation: float = 1.0
    """Colour saturation factor (0 grey, 1 as painted)."""
    haze: float = 0.0
    """Share of haze colour mixed into every pixel."""
    haze_colour: RGB = (190, 195, 205)
    """Colour of atmospheric haze."""
    asphalt: tuple[RGB, ...] = ((112, 112, 110), (100, 101, 101), (122, 120, 116))
    paving: tuple[RGB, ...] = ((168, 164, 156), (150, 148, 143), (178, 170, 160))
    marking: tuple[RGB, ...] = ((226, 226, 220),)
    gravel: tuple[RGB, ...] = ((176, 168, 150), (160, 152, 138))
    roof_tile: tuple[RGB, ...] = (
        (176, 82, 58),
        (158, 70, 52),
        (190, 104, 72),
        (140, 64, 50),
        (120, 78, 62),
    )
    roof_slate: tuple[RGB, ...] = ((84, 86, 92), (70, 72, 78), (98, 96, 98))
    roof_concrete: tuple[RGB, ...] = ((170, 168, 162), (150, 150, 148), (186, 182, 174))
    roof_bitumen: tuple[RGB, ...] = ((74, 74, 74), (60, 62, 64), (88, 86, 84))
    roof_gravel: tuple[RGB, ...] = ((158, 150, 138), (140, 136, 128))
    roof_metal: tuple[RGB, ...] = ((190, 194, 198), (160, 170, 178), (132, 140, 148))
    roof_green: tuple[RGB, ...] = ((104, 124, 70), (120, 130, 80))
    grass: tuple[RGB, ...] = ((92, 132, 58), (104, 140, 64), (84, 122, 54), (116, 146, 72))
    meadow: tuple[RGB, ...] = ((118, 140, 72), (128, 146, 82))
    shrub: tuple[RGB, ...] = ((70, 102, 48), (82, 110, 54))
    dry_patch: RGB = (150, 146, 100)
    """Colour of worn or dry patches in lawns and meadows."""
    dry_amount: float = 0.18
    """How much of a lawn shows dry patches (0..1)."""
    tree: tuple[RGB, ...] = ((58, 92, 42), (66, 102, 46), (50, 84, 40), (74, 108, 52))
    conifer: tuple[RGB, ...] = ((40, 66, 40), (46, 72, 44))
    car: tuple[RGB, ...] = (
        (220, 220, 222),
        (30, 30, 34),
        (130, 134, 140),
        (180, 184, 190),
        (40, 60, 110),
        (150, 30, 30),
        (60, 62, 66),
        (200, 200, 205),
        (90, 40, 30),
        (235, 235, 235),
    )
    soil: tuple[RGB, ...] = ((140, 112, 82), (124, 100, 76), (152, 126, 94))
    sand: tuple[RGB, ...] = ((200, 182, 146), (188, 170, 132))
    container: tuple[RGB, ...] = (
        (170, 60, 40),
        (40, 90, 150),
        (70, 120, 70),
        (200, 160, 50),
        (140, 140, 140),
    )
    misc: tuple[RGB, ...] = ((150, 130, 110), (110, 110, 120), (190, 170, 120), (90, 80, 70))
    water: tuple[RGB, ...] = ((54, 74, 78), (60, 84, 86))

    def __post_init__(self) -> None:
        if not 0 < self.sun_elevation_deg <= 90:
            raise ValueError(f"sun_elevation_deg must lie in (0, 90], got {self.sun_elevation_deg}")
        if not 0 <= self.ambient <= 1:
            raise ValueError(f"ambient must lie in [0, 1], got {self.ambient}")

    def colours(self, material: Material) -> np.ndarray:
        """(k, 3) float32 colour choices of one material."""
        return np.asarray(getattr(self, _PALETTE_FIELD[Material(material)]), np.float32)


_PALETTE_FIELD = {
    Material.ASPHALT: "asphalt",
    Material.PAVING: "paving",
    Material.MARKING: "marking",
    Material.GRAVEL: "gravel",
    Material.ROOF_TILE: "roof_tile",
    Material.ROOF_SLATE: "roof_slate",
    Material.ROOF_CONCRETE: "roof_concrete",
    Material.ROOF_BITUMEN: "roof_bitumen",
    Material.ROOF_GRAVEL: "roof_gravel",
    Material.ROOF_METAL: "roof_metal",
    Material.ROOF_GREEN: "roof_green",
    Material.GRASS: "grass",
    Material.MEADOW: "meadow",
    Material.SHRUB: "shrub",
    Material.TREE: "tree",
    Material.CONIFER: "conifer",
    Material.CAR: "car",
    Material.SOIL: "soil",
    Material.SAND: "sand",
    Material.CONTAINER: "container",
    Material.MISC: "misc",
    Material.WATER: "water",
}

STYLES: dict[str, Style] = {
    "source": Style(),
    "target": Style(
        name="target",
        season="autumn",
        sun_azimuth_deg=215.0,
        sun_elevation_deg=21.0,
        ambient=0.5,
        sun_colour=(1.06, 0.98, 0.86),
        sky_colour=(0.82, 0.9, 1.1),
        brightness=0.9,
        contrast=0.92,
        saturation=0.78,
        haze=0.06,
        asphalt=((78, 80, 86), (70, 72, 78), (88, 88, 92)),
        paving=((148, 146, 142), (134, 134, 132), (160, 154, 146)),
        marking=((204, 204, 196),),
        gravel=((160, 154, 140), (146, 140, 130)),
        roof_tile=((140, 92, 78), (126, 90, 80), (150, 104, 86), (112, 84, 76), (108, 96, 90)),
        roof_slate=((92, 94, 100), (80, 82, 88), (104, 104, 108)),
        roof_concrete=((156, 156, 154), (140, 142, 144), (168, 166, 162)),
        roof_bitumen=((66, 68, 72), (56, 58, 62), (80, 80, 82)),
        roof_metal=((170, 176, 182), (150, 158, 166), (124, 130, 138)),
        roof_green=((116, 112, 74), (124, 118, 84)),
        grass=((142, 134, 72), (152, 138, 78), (128, 124, 66), (160, 142, 86)),
        meadow=((170, 146, 88), (176, 154, 98)),
        shrub=((110, 96, 56), (96, 90, 54)),
        dry_patch=((170, 150, 104)),
        dry_amount=0.4,
        tree=((170, 120, 48), (150, 86, 40), (128, 110, 52), (112, 96, 60), (176, 146, 62)),
        conifer=((50, 66, 44), (56, 70, 48)),
        soil=((112, 94, 76), (100, 86, 72), (124, 104, 84)),
        water=((50, 62, 70), (56, 68, 74)),
    ),
    "winter": Style(
        name="winter",
        season="winter",
        sun_azimuth_deg=185.0,
        sun_elevation_deg=13.0,
        ambient=0.6,
        sun_colour=(1.05, 0.98, 0.9),
        sky_colour=(0.85, 0.92, 1.08),
        brightness=0.92,
        saturation=0.55,
        haze=0.1,
        grass=((132, 130, 96), (120, 122, 92), (140, 136, 104)),
        meadow=((150, 140, 110),),
        shrub=((98, 90, 74),),
        dry_patch=(160, 150, 120),
        dry_amount=0.5,
        tree=((100, 90, 80), (90, 84, 76), (110, 100, 88)),
        conifer=((50, 64, 48),),
    ),
    "places": Style(
        name="places",
        season="late summer",
        # A survey flight's sun: photogrammetric flights are planned near midday, with the
        # sun 35-55 degrees high, so that shadows stay short (the target's 21 degrees put
        # 64 % of its town in cast shadow).
        sun_azimuth_deg=165.0,
        sun_elevation_deg=44.0,
        ambient=0.45,
        sun_colour=(1.04, 1.0, 0.93),
        sky_colour=(0.84, 0.92, 1.1),
        brightness=0.95,
        contrast=0.96,
        saturation=0.85,
        haze=0.04,
        # Dark roofs, asphalt and gravel kept apart as they are in real imagery: slate is a
        # blue-grey, bitumen near black, asphalt a neutral mid-grey; gravel roofs are pale
        # washed pebbles, gravel ground a darker brown-grey (the target's pairs differed by
        # 3.5-4.9 RGB, less than one object's jitter).
        asphalt=((98, 98, 100), (90, 91, 94), (108, 107, 106)),
        paving=((158, 154, 146), (144, 142, 138), (170, 162, 150)),
        gravel=((148, 136, 116), (136, 126, 110)),
        roof_tile=((168, 86, 62), (150, 76, 58), (182, 108, 78), (132, 70, 56), (118, 82, 66)),
        roof_slate=((70, 78, 100), (62, 70, 90), (82, 88, 108)),
        roof_concrete=((176, 174, 168), (160, 160, 158), (190, 186, 178)),
        roof_bitumen=((48, 48, 50), (40, 42, 44), (56, 54, 54)),
        roof_gravel=((186, 178, 160), (174, 168, 154)),
        roof_metal=((186, 192, 198), (158, 170, 180), (136, 146, 156)),
        roof_green=((98, 126, 64), (112, 132, 72)),
        grass=((104, 134, 60), (116, 140, 66), (96, 126, 56), (126, 144, 74)),
        meadow=((140, 144, 80), (150, 148, 90)),
        # shrubs are paler and yellower than tree crowns, which also read by their shadows
        shrub=((108, 124, 62), (118, 130, 68)),
        dry_patch=(156, 148, 102),
        dry_amount=0.25,
        tree=((52, 86, 40), (60, 96, 44), (46, 78, 38), (68, 100, 48)),
        conifer=((34, 58, 40), (40, 64, 44)),
        soil=((142, 114, 84), (126, 102, 78), (154, 128, 96)),
        water=((52, 70, 76), (58, 78, 82)),
    ),
}
"""Named styles: ``source`` (summer, high sun, lush green, warm red roofs) and ``target``
(late autumn, low sun with long shadows, brown-yellow vegetation, greyer roofs, darker
asphalt); ``winter`` (leafless trees, very low sun) as a further domain; ``places`` (late
summer under a survey flight's sun, with dark roofs, asphalt and gravel told apart), the
style of the ``places`` world, whose appearance also varies by place
(:mod:`sim3d.town.places`)."""


# --- noise ------------------------------------------------------------------------------


def fractal_noise(
    shape: tuple[int, int], scale_px: float, rng: np.random.Generator, octaves: int = 1
) -> np.ndarray:
    """Smooth value noise (H, W) float32, zero mean and about unit standard deviation.

    ``scale_px`` is the feature size (pixels) of the coarsest octave; each further octave
    halves it and weighs half as much.
    """
    h, w = shape
    out = np.zeros(shape, np.float32)
    amp, scale, total = 1.0, float(scale_px), 0.0
    for _ in range(octaves):
        if scale < 1.5:
            grid = rng.standard_normal(shape, dtype=np.float32)
        else:
            gh, gw = int(np.ceil(h / scale)) + 3, int(np.ceil(w / scale)) + 3
            grid = rng.standard_normal((gh, gw), dtype=np.float32)
            big = cv2.resize(
                grid,
                (int((gw - 1) * scale) + 1, int((gh - 1) * scale) + 1),
                interpolation=cv2.INTER_CUBIC,
            )
            grid = big[:h, :w] / 0.86  # cubic interpolation of white noise loses ~14 % std
        out += amp * grid
        total += amp**2
        amp, scale = amp * 0.5, scale * 0.5
    return out / np.float32(np.sqrt(total))


# --- geometry-driven light --------------------------------------------------------------


def _sun_vector(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])


def slope_shading(
    dsm: np.ndarray, gsd: float, sun_azimuth_deg: float, sun_elevation_deg: float
) -> np.ndarray:
    """Lambertian direct-light factor (H, W) float32 of the DSM's facets, 1 on flat ground.

    dsm (H, W) metres, gsd metres/pixel. Slopes are clamped at 60 degrees so that walls
    (DSM steps) give a thin bright or dark edge rather than extreme values. Values lie in
    [0, 1 / sin(elevation)] and are clipped to [0, 1.6].
    """
    d_row, d_col = np.gradient(np.asarray(dsm, np.float32), gsd)
    gx, gy = d_col, -d_row  # east, north slopes
    mag = np.sqrt(gx * gx + gy * gy)
    lim = np.float32(np.tan(np.radians(60)))
    f = np.where(mag > lim, lim / np.maximum(mag, 1e-6), 1).astype(np.float32)
    gx, gy = gx * f, gy * f
    s = _sun_vector(sun_azimuth_deg, sun_elevation_deg).astype(np.float32)
    dot = (-gx * s[0] - gy * s[1] + s[2]) / np.sqrt(gx * gx + gy * gy + 1)
    return np.clip(dot / s[2], 0, 1.6).astype(np.float32)


def cast_shadows(
    dsm: np.ndarray,
    gsd: float,
    sun_azimuth_deg: float,
    sun_elevation_deg: float,
    soft_px: float = 0.7,
) -> np.ndarray:
    """Cast shadows of a DSM: (H, W) float32 in [0, 1], 1 fully sunlit, 0 in shadow.

    dsm (H, W) metres above datum, gsd metres/pixel, sun azimuth degrees clockwise from
    north, elevation degrees above the horizon. A pixel is in shadow when some surface
    point towards the sun rises above the sun ray through it. The DSM is rotated so that
    the sun lies along +columns; then the horizon of every pixel is one reverse cumulative
    maximum per row (``max_{j>i} z_j - (j - i) gsd tan(el)``), and the result is rotated
    back. ``soft_px`` blurs the shadow edge (penumbra). About 0.5 s for 2000 x 2000.
    """
    z = np.ascontiguousarray(dsm, np.float32)
    if z.ndim != 2:
        raise ValueError(f"dsm must be an (H, W) array, got shape {z.shape}")
    if not 0 < sun_elevation_deg <= 90:
        raise ValueError(f"sun_elevation_deg must lie in (0, 90], got {sun_elevation_deg}")
    if sun_elevation_deg >= 89.9:
        return np.ones(z.shape, np.float32)
    h, w = z.shape
    az = np.radians(sun_azimuth_deg)
    dc, dr = np.sin(az), -np.cos(az)  # unit vector towards the sun in (col, row)
    n = int(np.ceil(np.hypot(h, w))) + 4
    cu = cv = (n - 1) / 2
    cx, cy = (w - 1) / 2, (h - 1) / 2
    # M maps rotated (u, v) -> original (x, y): u runs towards the sun.
    m = np.array([[dc, -dr, cx - dc * cu + dr * cv], [dr, dc, cy - dr * cu - dc * cv]], np.float64)
    rot = cv2.warpAffine(
        z,
        m,
        (n, n),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    outside = (
        cv2.warpAffine(
            np.ones(z.shape, np.uint8),
            m,
            (n, n),
            flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        == 0
    )
    rot[outside] = float(z.min()) - 1.0  # nothing outside the raster casts shadows
    step = np.float32(gsd * np.tan(np.radians(sun_elevation_deg)))
    j = np.arange(n, dtype=np.float32) * step
    g = rot - j  # z_j - j * step
    rev = np.maximum.accumulate(g[:, ::-1], axis=1)[:, ::-1]
    horizon = np.full_like(rot, -np.inf)
    horizon[:, :-1] = rev[:, 1:] + j[:-1]
    lit_rot = (horizon <= rot + np.float32(0.08 + 0.5 * step)).astype(np.float32)
    lit_rot[outside] = 1.0
    lit = cv2.warpAffine(
        lit_rot, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    if soft_px > 0:
        lit = cv2.GaussianBlur(lit, (0, 0), soft_px)
    return np.clip(lit, 0, 1).astype(np.float32)


# --- materials and instances ------------------------------------------------------------


def label_instances(labels: np.ndarray) -> np.ndarray:
    """Object ids (H, W) int32: the 8-connected components of each class, numbered from 1."""
    out = np.zeros(labels.shape, np.int32)
    offset = 0
    for k in np.unique(labels):
        if k == IGNORE:
            continue
        n, comp = cv2.connectedComponents((labels == k).astype(np.uint8), connectivity=8)
        sel = comp > 0
        out[sel] = comp[sel] + offset
        offset += n - 1
    return out


_AUTO_BY_CLASS = {
    1: (
        Material.ROOF_TILE,
        Material.ROOF_SLATE,
        Material.ROOF_CONCRETE,
        Material.ROOF_BITUMEN,
        Material.ROOF_GRAVEL,
        Material.ROOF_METAL,
    ),
    2: (Material.GRASS,),
    3: (Material.TREE,),
    4: (Material.CAR,),
    5: (Material.SOIL, Material.CONTAINER, Material.MISC),
}


def default_materials(
    labels: np.ndarray, instances: np.ndarray, gsd: float, rng: np.random.Generator
) -> np.ndarray:
    """Materials (H, W) uint8 chosen from classes alone, one draw per object.

    Impervious pixels within 2.5 m of other classes become paving, the rest asphalt;
    roofs and clutter objects draw one material each; ignore pixels stay ``AUTO``.
    """
    mat = np.zeros(labels.shape, np.uint8)
    imp = labels == 0
    if imp.any():
        dist = cv2.distanceTransform(imp.astype(np.uint8), cv2.DIST_L2, 5) * gsd
        mat[imp] = np.where(dist[imp] > 2.5, Material.ASPHALT, Material.PAVING)
    n_inst = int(instances.max()) + 1
    for k, choices in _AUTO_BY_CLASS.items():
        sel = labels == k
        pick = np.asarray(choices, np.uint8)[rng.integers(0, len(choices), n_inst)]
        mat[sel] = pick[instances[sel]]
    return mat


# --- painting ---------------------------------------------------------------------------

# material -> (per-object brightness jitter, fine grain, 0.5 m, 3 m, 20 m noise amplitudes)
_GRAIN = {
    Material.ASPHALT: (0.04, 0.05, 0.04, 0.04, 0.05),
    Material.PAVING: (0.05, 0.05, 0.04, 0.05, 0.04),
    Material.MARKING: (0.02, 0.04, 0.06, 0.05, 0.0),
    Material.GRAVEL: (0.05, 0.12, 0.06, 0.05, 0.03),
    Material.ROOF_TILE: (0.08, 0.05, 0.03, 0.04, 0.0),
    Material.ROOF_SLATE: (0.07, 0.04, 0.03, 0.04, 0.0),
    Material.ROOF_CONCRETE: (0.06, 0.04, 0.04, 0.05, 0.0),
    Material.ROOF_BITUMEN: (0.08, 0.05, 0.05, 0.07, 0.0),
    Material.ROOF_GRAVEL: (0.06, 0.14, 0.05, 0.04, 0.0),
    Material.ROOF_METAL: (0.06, 0.02, 0.02, 0.03, 0.0),
    Material.ROOF_GREEN: (0.06, 0.12, 0.10, 0.08, 0.0),
    Material.GRASS: (0.06, 0.06, 0.05, 0.07, 0.06),
    Material.MEADOW: (0.06, 0.09, 0.08, 0.09, 0.06),
    Material.SHRUB: (0.06, 0.12, 0.12, 0.06, 0.0),
    Material.TREE: (0.08, 0.10, 0.16, 0.05, 0.04),
    Material.CONIFER: (0.06, 0.12, 0.14, 0.05, 0.03),
    Material.CAR: (0.05, 0.02, 0.0, 0.0, 0.0),
    Material.SOIL: (0.06, 0.10, 0.08, 0.10, 0.05),
    Material.SAND: (0.05, 0.06, 0.05, 0.06, 0.03),
    Material.CONTAINER: (0.10, 0.03, 0.02, 0.0, 0.0),
    Material.MISC: (0.14, 0.08, 0.08, 0.04, 0.0),
    Material.WATER: (0.03, 0.01, 0.02, 0.04, 0.03),
}
_ROOFS = (
    Material.ROOF_TILE,
    Material.ROOF_SLATE,
    Material.ROOF_CONCRETE,
    Material.ROOF_BITUMEN,
    Material.ROOF_GRAVEL,
    Material.ROOF_METAL,
    Material.ROOF_GREEN,
)
_LAWNS = (Material.GRASS, Material.MEADOW)


def synthesize_rgb(
    labels: np.ndarray,
    heights: np.ndarray | None,
    gsd: float,
    style: Style,
    rng: np.random.Generator,
    *,
    materials: np.ndarray | None = None,
    instances: np.ndarray | None = None,
    tints: PlaceTints | None = None,
) -> np.ndarray:
    """Paint an orthophoto (H, W, 3) uint8 from a class layout.

    labels (H, W) uint8 class ids (Potsdam table; 255 painted neutral grey), heights
    (H, W) float32 DSM metres or None (no slope shading, no shadows), gsd metres/pixel,
    ``materials`` (H, W) uint8 :class:`Material` codes (``AUTO`` pixels get one from
    their class), ``instances`` (H, W) int32 object ids, ``tints`` colours by place
    (:class:`PlaceTints`: each object draws from its zone's share of
    the palette, each pixel takes its zone's gain; ``rng`` draws the same numbers with
    or without). Same inputs and rng state give the same image.
    """
    labels = np.asarray(labels)
    if labels.ndim != 2 or labels.dtype != np.uint8:
        raise ValueError(f"labels must be an (H, W) uint8 array, got {labels.dtype} {labels.shape}")
    shape = labels.shape
    for name, arr in (("heights", heights), ("materials", materials), ("instances", instances)):
        if arr is not None and np.shape(arr) != shape:
            raise ValueError(f"{name} has shape {np.shape(arr)} but labels have {shape}")
    if not gsd > 0:
        raise ValueError(f"gsd must be positive metres per pixel, got {gsd}")
    inst = label_instances(labels) if instances is None else np.asarray(instances, np.int32)
    mat = default_materials(labels, inst, gsd, rng)
    if materials is not None:
        mat = np.where(materials != Material.AUTO, materials, mat).astype(np.uint8)
    n_inst = int(inst.max()) + 1
    px = 1.0 / gsd  # pixels per metre
    fine = rng.standard_normal(shape, dtype=np.float32)
    n05 = fractal_noise(shape, 0.5 * px, rng)
    n3 = fractal_noise(shape, 3.0 * px, rng, octaves=2)
    n20 = fractal_noise(shape, 20.0 * px, rng, octaves=2)
    slope = None
    if heights is not None:
        heights = np.asarray(heights, np.float32)
        d_row, d_col = np.gradient(heights, gsd)
        slope = np.sqrt(d_row * d_row + d_col * d_col)
    rgb = np.full(shape + (3,), 128.0, np.float32)
    # flat views; each material's pixels are one run of a stable sort by material
    fine, n05, n3, n20 = (a.reshape(-1) for a in (fine, n05, n3, n20))
    flat_h = None if heights is None else heights.reshape(-1)
    flat_slope = None if slope is None else slope.reshape(-1)
    flat_inst, flat_rgb = inst.reshape(-1), rgb.reshape(-1, 3)
    flat_zone = None if tints is None else np.asarray(tints.zone).reshape(-1)
    order = np.argsort(mat.reshape(-1), kind="stable")
    bounds = np.concatenate([[0], np.cumsum(np.bincount(mat.reshape(-1), minlength=256))])
    for m in np.flatnonzero(np.diff(bounds)):
        if m == Material.AUTO:
            continue
        material = Material(int(m))
        sel = order[bounds[m] : bounds[m + 1]]
        ids = flat_inst[sel]
        choices = style.colours(material)
        pick = rng.integers(0, len(choices), n_inst)
        if flat_zone is not None:
            zones = flat_zone[sel]
            pick = _pick_in_zone(pick, ids, zones, tints.keep[:, m, : len(choices)], n_inst)
        jit, a_fine, a05, a3, a20 = _GRAIN[material]
        gain = 1 + rng.normal(0, jit, n_inst).astype(np.float32)
        tone = (1 + a_fine * fine[sel] + a05 * n05[sel] + a3 * n3[sel] + a20 * n20[sel]) * gain[ids]
        col = choices[pick[ids]] * tone[:, None]
        if material in _LAWNS:
            # mowing stripes in a per-object direction, dry patches
            ang = rng.uniform(0, np.pi, n_inst).astype(np.float32)[ids]
            period = np.float32(1.6 * px)
            rows, cols = np.divmod(sel, shape[1])
            pos = cols * np.cos(ang) + rows * np.sin(ang)
            stripes = np.where(np.sin(2 * np.pi * pos / period) > 0, 1.04, 0.96)
            has = rng.random(n_inst) < 0.6
            col *= np.where(has[ids], stripes, 1)[:, None].astype(np.float32)
            dry = np.clip((n3[sel] * 0.6 + n20[sel] * 0.6 - 1.6 + 2.2 * style.dry_amount), 0, 1)
            col += (np.asarray(style.dry_patch, np.float32) - col) * (0.7 * dry)[:, None]
        elif material == Material.ROOF_TILE and flat_slope is not None:
            # tile rows follow the height contours of a pitched roof, about 0.35 m apart
            run = flat_h[sel] / np.maximum(flat_slope[sel], np.float32(0.3))
            wave = np.sin(2 * np.pi * run / np.float32(0.35))
            col *= (1 + 0.06 * wave)[:, None].astype(np.float32)
        if flat_zone is not None:
            col *= tints.gain[zones, m]
        flat_rgb[sel] = col
    rgb = _object_details(rgb, labels, mat, inst, gsd, rng)
    if heights is not None:
        z = np.asarray(heights, np.float32)
        direct = slope_shading(z, gsd, style.sun_azimuth_deg, style.sun_elevation_deg)
        lit = cast_shadows(z, gsd, style.sun_azimuth_deg, style.sun_elevation_deg)
        direct = direct * lit
    else:
        direct = np.ones(shape, np.float32)
    a = np.float32(style.ambient)
    light = a * np.asarray(style.sky_colour, np.float32) + (1 - a) * direct[..., None] * np.asarray(
        style.sun_colour, np.float32
    )
    rgb *= light
    rgb[labels == IGNORE] = 128.0
    return _grade(rgb, style, rng)


def _pick_in_zone(
    pick: np.ndarray, ids: np.ndarray, zones: np.ndarray, keep: np.ndarray, n_inst: int
) -> np.ndarray:
    """Palette choices (n_inst,) moved into each object's zone's share of the palette.

    pick (n_inst,) drawn choices; ids, zones (P,) object and zone of the material's
    pixels; keep (Z, k) the choices each zone keeps (none kept: all)."""
    keep = keep.copy()
    keep[~keep.any(axis=1)] = True
    obj_zone = np.zeros(n_inst, np.int64)
    obj_zone[ids] = zones  # an object across zones takes one of them
    kept = keep.sum(axis=1)
    first = np.argsort(~keep, axis=1, kind="stable")  # each zone's kept choices first
    return first[obj_zone, pick % kept[obj_zone]]


def _object_details(
    rgb: np.ndarray,
    labels: np.ndarray,
    mat: np.ndarray,
    inst: np.ndarray,
    gsd: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Edges that make objects read from above: darker tree rims, car windows, parapets."""
    px = 1.0 / gsd
    tree = (labels == 3).astype(np.uint8)
    if tree.any():
        d = cv2.distanceTransform(tree, cv2.DIST_L2, 3) / px  # metres into the crown
        rim = np.clip(1 - d / 1.2, 0, 1) * tree
        rgb *= (1 - 0.28 * rim)[..., None]
    car = (labels == 4).astype(np.uint8)
    if car.any():
        d = cv2.distanceTransform(car, cv2.DIST_L2, 3) / px
        glass = (d > 0.22) & (d < 0.55) & (car > 0)
        rgb[glass] = rgb[glass] * 0.25 + np.float32(18)
    building = (labels == 1).astype(np.uint8)
    if building.any():
        # parapets / eaves: a thin lighter rim on flat roofs, darker gutters on tiles
        d = cv2.distanceTransform(building, cv2.DIST_L2, 3) / px
        edge = (d < 0.35) & (building > 0)
        flat = np.isin(
            mat,
            (
                Material.ROOF_CONCRETE,
                Material.ROOF_BITUMEN,
                Material.ROOF_GRAVEL,
                Material.ROOF_METAL,
            ),
        )
        rgb[edge & flat] *= np.float32(1.18)
        rgb[edge & ~flat] *= np.float32(0.8)
    marking = mat == Material.MARKING
    if marking.any():
        wear = fractal_noise(labels.shape, 0.3 * px, rng)
        worn = marking & (wear < -0.9)
        rgb[worn] = rgb[worn] * 0.55 + np.float32(40)
    return rgb


def _grade(rgb: np.ndarray, style: Style, rng: np.random.Generator) -> np.ndarray:
    """Global colour grading, a touch of optical blur and sensor noise -> uint8."""
    grey = rgb.mean(axis=2, keepdims=True)
    rgb = grey + (rgb - grey) * np.float32(style.saturation)
    rgb = (rgb - 128) * np.float32(style.contrast) + 128
    rgb *= np.float32(style.brightness)
    if style.haze > 0:
        rgb += (np.asarray(style.haze_colour, np.float32) - rgb) * np.float32(style.haze)
    rgb = cv2.GaussianBlur(rgb, (0, 0), 0.55)
    rgb += np.float32(1.8) * rng.standard_normal(rgb.shape, dtype=np.float32)
    return np.clip(rgb + 0.5, 0, 255).astype(np.uint8)
