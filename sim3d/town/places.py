"""Variety by place: what makes one part of a town look and hold other things than another.

A town of today's recipes is statistically the same everywhere: one palette, each object's
colour drawn independently of where it stands, districts changing only how often each
material appears. Real towns vary by place (quarters built in one period with one roof
material, streets resurfaced together, one park planted with conifers, one yard full of
containers), and that is what makes where a robot flies decide what its model learns.
Three things here, each off unless a recipe asks for it (``TownConfig.place_variety``,
``TownConfig.rare_zones``), so today's recipes give today's scenes:

* **Rare zones** (:func:`place_rare_zones`): clusters of adjacent superblocks turned into
  rare districts (container ``depot``, ``parking`` lots, ``construction``), each cluster
  around a seeded point away from the town centre. The campaign's start changes with its
  seed, so the distance from the start to each zone does too.
* **Materials by place** (:func:`vary_materials`): each superblock (a *zone*) has its own
  roof families (which pitched and which flat roof material its buildings use), lawn kind
  (mown grass or meadow) and tree kind (broadleaf or conifer); each object adopts its
  zone's choice with probability ``variety``.
* **Colours by place** (:class:`sim3d.textures.PlaceTints`): per zone and material a
  brightness gain and a colour tint, and a subset of the palette's choices its objects draw
  from, applied by :func:`sim3d.textures.synthesize_rgb`.

Every draw comes from a random stream of its own (:func:`place_rng`), so a recipe with the
features off draws exactly what it drew before.
"""

from __future__ import annotations

import numpy as np

from sim3d.textures import Material, PlaceTints

__all__ = [
    "RARE_KINDS",
    "place_rare_zones",
    "place_rng",
    "place_tints",
    "vary_materials",
]

M = Material

RARE_KINDS = ("depot", "parking", "construction")
"""District kinds of the rare zones, in the order the zones are placed."""

_PLACE_STREAM = 29
"""Second entry of the place streams' seed sequence ``[seed, _PLACE_STREAM, k]``."""

_PITCHED = (M.ROOF_TILE, M.ROOF_SLATE)
_FLAT = (M.ROOF_CONCRETE, M.ROOF_BITUMEN, M.ROOF_GRAVEL, M.ROOF_METAL, M.ROOF_GREEN)


def place_rng(seed: int, k: int) -> np.random.Generator:
    """The ``k``-th random stream of variety by place of a town of layout seed ``seed``
    (0: rare zones, 1: materials, 2: colours), independent of the layout and texture
    streams."""
    return np.random.default_rng(np.random.SeedSequence([seed, _PLACE_STREAM, k]))


def place_rare_zones(
    mids: np.ndarray,
    visible: np.ndarray,
    kinds: list[str],
    size_m: float,
    zones: int,
    blocks_per_zone: int,
    rng: np.random.Generator,
) -> tuple[list[str], np.ndarray]:
    """Turn clusters of superblocks into rare districts.

    mids (C, 2) metres: superblock centres; visible (C,): share of each on the canvas;
    kinds: each superblock's district. For zone ``i`` (kind ``RARE_KINDS[i % 3]``) a centre
    is drawn uniformly over the town's middle 80 %, at least 30 % of the side from the
    town centre and from earlier zones' centres where possible; the ``blocks_per_zone``
    superblocks nearest to it that are mostly on the canvas and not yet rare become that
    kind. Returns (new kinds, zone centres (zones, 2) metres).
    """
    kinds = list(kinds)
    centres: list[np.ndarray] = []
    middle = np.array([size_m / 2, size_m / 2])
    for i in range(zones):
        for _ in range(200):
            c = rng.uniform(0.1 * size_m, 0.9 * size_m, 2)
            far = [np.linalg.norm(c - o) for o in [middle, *centres]]
            if min(far) >= 0.3 * size_m:
                break
        centres.append(c)
        free = [j for j in range(len(kinds)) if visible[j] > 0.5 and kinds[j] not in RARE_KINDS]
        near = sorted(free, key=lambda j: float(np.linalg.norm(mids[j] - c)))
        for j in near[:blocks_per_zone]:
            kinds[j] = RARE_KINDS[i % len(RARE_KINDS)]
    return kinds, np.array(centres, float).reshape(-1, 2)


def vary_materials(
    mat: np.ndarray,
    inst: np.ndarray,
    zone: np.ndarray,
    variety: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Materials (H, W) uint8 with each object's material replaced by its zone's choice
    with probability ``variety``: pitched roofs by the zone's pitched material, flat roofs
    by one of its (one or two) flat materials, lawns by its lawn kind, trees by its tree
    kind. ``mat`` and ``inst`` as in :class:`sim3d.town.TownLayout`; ``zone`` (H, W) int
    superblock ids (0: none, kept as drawn)."""
    n_zones = int(zone.max()) + 1
    n_inst = int(inst.max()) + 1
    remap = np.tile(np.arange(256, dtype=np.uint8), (n_zones, 1))
    for z in range(1, n_zones):
        pitched = _PITCHED[int(rng.random() < 0.35)]
        flats = rng.choice(len(_FLAT), size=2, replace=False, p=[0.3, 0.25, 0.2, 0.2, 0.05])
        for m in _PITCHED:
            remap[z, m] = pitched
        for k, m in enumerate(_FLAT):
            remap[z, m] = _FLAT[int(flats[k % 2])]
        lawn = M.MEADOW if rng.random() < 0.3 else M.GRASS
        remap[z, M.GRASS] = remap[z, M.MEADOW] = lawn
        tree = M.CONIFER if rng.random() < 0.25 else M.TREE
        remap[z, M.TREE] = remap[z, M.CONIFER] = tree
    adopt = rng.random(n_inst) < variety
    adopt[0] = variety > 0  # unnumbered ground (lawns painted without an object id)
    out = mat.copy()
    sel = adopt[inst] & (zone > 0)
    out[sel] = remap[zone[sel], mat[sel]]
    return out


def place_tints(zone: np.ndarray, variety: float, rng: np.random.Generator) -> PlaceTints:
    """Per zone and material: a brightness gain (standard deviation ``0.10 * variety``), a
    tint per channel (``0.04 * variety``) and, where ``variety`` > 0, about half of the
    palette's choices. Zone 0 and markings stay as painted."""
    n_zones = int(zone.max()) + 1
    shape = (n_zones, 256)
    brightness = 1 + rng.normal(0, 0.10 * variety, shape)
    tint = 1 + rng.normal(0, 0.04 * variety, shape + (3,))
    gain = np.clip(brightness[..., None] * tint, 0.6, 1.4).astype(np.float32)
    keep = rng.random(shape + (16,)) < (1 - 0.5 * min(variety, 1.0))
    gain[0], keep[0] = 1.0, True
    gain[:, M.MARKING], keep[:, M.MARKING] = 1.0, True
    return PlaceTints(zone=zone, gain=gain, keep=keep)
