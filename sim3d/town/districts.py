"""District painters of a procedural town: how centre, residential, industrial, park,
construction, container depot and parking blocks are filled, and the street furniture
along the roads."""

from __future__ import annotations

import cv2
import numpy as np

from sim3d.textures import fractal_noise
from sim3d.town.canvas import (
    BUILDING,
    CAR,
    CLUTTER,
    IMP,
    LOW_VEG,
    TREE,
    Canvas,
    M,
    Quad,
    Road,
    road_crossings,
)
from sim3d.town.objects import (
    local_point,
    paint_box,
    paint_building,
    paint_car,
    paint_ground,
    paint_parking,
    paint_tree,
)

__all__ = ["BLOCK_PAINTERS", "paint_street_furniture"]


def _pitched_material(rng) -> int:
    return int(rng.choice([M.ROOF_TILE, M.ROOF_SLATE], p=[0.72, 0.28]))


def _flat_material(rng) -> int:
    return int(
        rng.choice(
            [M.ROOF_CONCRETE, M.ROOF_BITUMEN, M.ROOF_GRAVEL, M.ROOF_GREEN], p=[0.35, 0.3, 0.3, 0.05]
        )
    )


def _centre_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """Perimeter block: 3-6 storey houses along the streets around a courtyard."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, IMP, M.PAVING)
    depth = rng.uniform(11, 14)
    solid = min(la, lb) < 2 * depth + 10
    if not solid:  # courtyard: patches of lawn, paving and gravel
        ca, cb = np.linspace(depth, la - depth, 3), np.linspace(depth, lb - depth, 3)
        for i in range(2):
            for j in range(2):
                mat = rng.choice([M.GRASS, M.PAVING, M.GRAVEL], p=[0.62, 0.26, 0.12])
                label = LOW_VEG if mat == M.GRASS else IMP
                paint_ground(cv, q.sub(ca[i], ca[i + 1], cb[j], cb[j + 1]), label, int(mat))
    edges = [  # (start a/b, end, fixed coordinate, along-a?)
        (0.0, la, 0.0, True),
        (0.0, la, lb, True),
        (depth, lb - depth, 0.0, False),
        (depth, lb - depth, la, False),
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
                paint_building(
                    cv, c, w, d, ang, "flat", 3.0 * storeys + 0.6, _flat_material(rng), rng
                )
            else:
                kind = "gable" if rng.random() < 0.8 else "hip"
                paint_building(
                    cv,
                    c,
                    w,
                    d,
                    ang,
                    kind,
                    3.0 * rng.integers(3, 6) + 0.5,
                    _pitched_material(rng),
                    rng,
                    pitch_deg=rng.uniform(30, 45),
                )
            s += w
    if solid:
        return
    inner = q.sub(depth + 2, la - depth - 2, depth + 2, lb - depth - 2)
    if inner.la < 4 or inner.lb < 4:
        return
    for _ in range(rng.integers(3, 9)):
        c = inner.at(rng.uniform(0, inner.la), rng.uniform(0, inner.lb))
        paint_tree(cv, c, rng.uniform(2.5, 5.5), rng.uniform(8, 18), rng)
    if rng.random() < 0.5 and inner.lb > 8:  # a row of parked cars along the courtyard
        for a in np.arange(1.5, inner.la - 1.5, 2.6):
            c, ang = local_point(inner, a, 3.0, along=False)
            if rng.random() < 0.75 and _free(cv, c, 4.8, 2.0, ang):
                _ground_rect(cv, c, 5.2, 2.6, ang, IMP, M.ASPHALT)
                paint_car(cv, c, ang + rng.normal(0, 0.05), rng)
    for _ in range(rng.integers(2, 7)):
        c, ang = local_point(inner, rng.uniform(1, inner.la - 1), rng.uniform(1, inner.lb - 1))
        if not _free(cv, c, 4.5, 3.0, ang):
            continue
        if rng.random() < 0.6:
            paint_box(
                cv,
                c,
                rng.uniform(2, 4),
                rng.uniform(1.5, 3),
                ang,
                rng.uniform(1.8, 2.6),
                CLUTTER,
                int(rng.choice([M.MISC, M.CONTAINER])),
            )
        else:
            paint_car(cv, c, ang + rng.choice([0, np.pi / 2]), rng)
    if rng.random() < 0.4:  # a row of garages along one courtyard side
        c, ang = local_point(inner, inner.la / 2, inner.lb - 3)
        paint_building(
            cv,
            c,
            min(inner.la * 0.8, 18),
            5.5,
            ang,
            "flat",
            3.3,
            M.ROOF_BITUMEN,
            rng,
            details=False,
        )


def _residential_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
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


def _residential_plot(cv: Canvas, plot: Quad, sign: float, rng: np.random.Generator) -> None:
    """One plot; sign +1: street at b = 0, -1: street at b = lb."""
    la, lb = plot.la, plot.lb

    def at(a, b):  # b measured from the street
        return plot.at(a, b if sign > 0 else lb - b)

    paint_ground(cv, plot, LOW_VEG, M.GRASS if rng.random() < 0.85 else M.MEADOW)
    if rng.random() < 0.55:  # hedges on the plot boundary
        for a in (0.4, la - 0.4):
            c = (at(a, 0.5) + at(a, lb - 0.5)) / 2
            paint_box(cv, c, lb - 1, 0.9, plot.angle + np.pi / 2, 1.3, LOW_VEG, M.SHRUB)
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
    paint_building(
        cv,
        c,
        length,
        width,
        ang,
        kind,
        rng.uniform(3.5, 6.5),
        material,
        rng,
        pitch_deg=rng.uniform(32, 48),
    )
    # driveway beside the house with a car and maybe a garage
    side = ha - hl / 2 - 2.0 if ha - hl / 2 > 4 else ha + hl / 2 + 2.0
    if 1.5 < side < la - 1.5:
        dl = setback + hw * 0.9
        paint_box(cv, at(side, dl / 2), 2.8, dl, plot.angle + np.pi / 2, 0, IMP, M.PAVING)
        if rng.random() < 0.6:
            spot = at(side, rng.uniform(2.6, max(2.7, dl - 2.6)))
            paint_car(cv, spot, plot.angle + np.pi / 2, rng)
        garage = at(side, dl + 3)
        if rng.random() < 0.35 and _free(cv, garage, 6.4, 3.4, plot.angle + np.pi / 2):
            paint_building(
                cv,
                garage,
                6,
                3.2,
                plot.angle + np.pi / 2,
                "flat",
                3.3,
                M.ROOF_BITUMEN,
                rng,
                details=False,
            )
    back = setback + hw + 1
    if rng.random() < 0.5:  # terrace
        paint_box(cv, at(ha, back + 1.2), min(5, hl), 2.8, plot.angle, 0, IMP, M.PAVING)
    for _ in range(rng.integers(1, 6)):  # garden trees and bushes
        c = at(rng.uniform(2, la - 2), rng.uniform(back + 2, lb - 1.5)) if lb - back > 4 else None
        if c is None:
            break
        if rng.random() < 0.35:
            paint_tree(cv, c, rng.uniform(1.0, 2.0), rng.uniform(1.2, 2.5), rng)
        else:
            paint_tree(
                cv, c, rng.uniform(2.0, 4.5), rng.uniform(5, 13), rng, conifer=rng.random() < 0.15
            )
    if rng.random() < 0.2 and lb - back > 7:  # trampoline or play equipment
        c = at(rng.uniform(3, la - 3), rng.uniform(back + 2.5, lb - 2.5))
        hit = cv.disc(c, rng.uniform(1.5, 2.2))
        if hit is not None:
            cv.paint(hit[0], hit[1], CLUTTER, M.MISC, cv.new_id(), cv.base(c) + 0.9)
    if rng.random() < 0.7 and lb - back > 5:  # garden shed
        paint_box(
            cv,
            at(rng.uniform(2, la - 2), lb - 2.2),
            rng.uniform(2, 3),
            rng.uniform(2, 2.8),
            plot.angle,
            rng.uniform(2.0, 2.5),
            CLUTTER,
            M.MISC,
        )
    if rng.random() < 0.06 and lb - back > 8:  # pool
        paint_box(cv, at(la / 2, back + 4), 7, 3.5, plot.angle, 0, CLUTTER, M.WATER)


def _industrial_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """Halls with flat or shallow roofs, asphalt yards, parking lots, containers, trucks."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, IMP, M.ASPHALT)
    n_parts = max(1, int(round(la / rng.uniform(45, 70))))
    cuts = np.linspace(0, la, n_parts + 1)
    for i in range(n_parts):
        part = q.sub(cuts[i], cuts[i + 1], 0, lb)
        pa, pb = part.la, part.lb
        hl, hb = pa * rng.uniform(0.6, 0.82), pb * rng.uniform(0.45, 0.65)
        north = rng.random() < 0.5
        hb0 = 4.0 if north else pb - 4.0 - hb
        c, ang = local_point(part, pa / 2, hb0 + hb / 2)
        kind = "gable" if rng.random() < 0.3 else "flat"
        mat = int(
            rng.choice(
                [M.ROOF_METAL, M.ROOF_BITUMEN, M.ROOF_GRAVEL, M.ROOF_CONCRETE],
                p=[0.4, 0.3, 0.2, 0.1],
            )
        )
        paint_building(cv, c, hl, hb, ang, kind, rng.uniform(7, 14), mat, rng, pitch_deg=7)
        if kind == "flat":  # skylight strips
            for k in np.linspace(-hl / 2 + 4, hl / 2 - 4, int(hl // 8)):
                sc = c + k * np.array([np.cos(ang), np.sin(ang)])
                hit = cv.rect(sc, 1.6, hb * 0.7, ang)
                if hit is not None:
                    sl, ins, _, _ = hit
                    keep = ins & (cv.labels[sl] == BUILDING)
                    cv.paint(
                        sl,
                        keep,
                        BUILDING,
                        M.ROOF_SLATE if mat == M.ROOF_METAL else M.ROOF_METAL,
                        int(cv.inst[sl][keep].max(initial=0)),
                        cv.top[sl] + 0.3,
                    )
        yard0, yard1 = (hb0 + hb + 3, pb - 1) if north else (1, hb0 - 3)
        if yard1 - yard0 < 6:
            continue
        roll = rng.random()
        yard = part.sub(2, pa - 2, yard0, yard1)
        if roll < 0.45:
            paint_parking(cv, yard, rng, occupancy=rng.uniform(0.5, 0.9))
        elif roll < 0.8:  # container and pallet yard
            if rng.random() < 0.5:
                paint_ground(cv, yard, IMP, M.GRAVEL)
            rows_b = np.arange(1.5, yard.lb - 2.4, rng.uniform(3.5, 5))
            for b in rows_b:
                a = rng.uniform(0.5, 4)
                while a + 6.1 < yard.la - 0.5:
                    if rng.random() < 0.8:
                        c2, ang2 = local_point(yard, a + 3.05, b + 1.2)
                        paint_box(
                            cv, c2, 6.0, 2.4, ang2, 2.6 * rng.integers(1, 4), CLUTTER, M.CONTAINER
                        )
                    a += 6.3
        else:  # trucks at the loading docks
            for k in range(int(rng.integers(1, 4))):
                c2, ang2 = local_point(yard, 4 + k * 4.0, min(yard.lb / 2, 8), along=False)
                paint_box(cv, c2, 13.0, 2.55, ang2, 3.8, CLUTTER, M.MISC)
    for _ in range(rng.integers(2, 8)):  # trees along the block edge
        c = q.at(rng.uniform(1, la - 1), rng.choice([1.5, lb - 1.5]))
        paint_tree(cv, c, rng.uniform(2.5, 4.5), rng.uniform(7, 14), rng)


def _park_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """Lawns and meadows, winding paths, tree clusters, a pond, a playground."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, LOW_VEG, M.GRASS)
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
        cv2.polylines(
            path,
            [np.round(pts * 8 / g - 4).astype(np.int32)],
            False,
            1,
            max(1, int(round(rng.uniform(2.5, 3.5) / g))),
            cv2.LINE_8,
            3,
        )
    hit = cv.poly_mask(q.p)
    if hit is not None:
        sl, inside = hit
        cv.paint(sl, inside & path[sl].astype(bool), IMP, M.GRAVEL, cv.new_id())
    if rng.random() < 0.5:
        c = q.at(rng.uniform(0.25, 0.75) * la, rng.uniform(0.25, 0.75) * lb)
        _ellipse_ground(
            cv, c, rng.uniform(8, 16), rng.uniform(5, 10), rng.uniform(0, np.pi), CLUTTER, M.WATER
        )
    if rng.random() < 0.5:
        c, ang = local_point(q, rng.uniform(10, la - 10), rng.uniform(10, lb - 10))
        paint_box(cv, c, rng.uniform(8, 12), rng.uniform(6, 10), ang, 0, CLUTTER, M.SAND)
    for _ in range(max(2, int(la * lb / rng.uniform(1200, 2000)))):  # clusters, coniferous too
        cc = np.array([rng.uniform(0, la), rng.uniform(0, lb)])
        spread = rng.uniform(5, 13)
        conifer = rng.random() < 0.3
        for _ in range(rng.integers(8, 26)):
            a, b = cc + rng.normal(0, spread, 2)
            if 0 <= a <= la and 0 <= b <= lb:
                paint_tree(
                    cv,
                    q.at(a, b),
                    rng.uniform(2.5, 5.5),
                    rng.uniform(9, 22),
                    rng,
                    conifer=conifer and rng.random() < 0.8,
                )
    for _ in range(rng.integers(3, 10)):  # solitary trees
        paint_tree(
            cv,
            q.at(rng.uniform(0, la), rng.uniform(0, lb)),
            rng.uniform(3, 6.5),
            rng.uniform(10, 24),
            rng,
        )


def _construction_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """Bare soil, a pit, a half-built concrete structure, heaps, site cabins, machines."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, CLUTTER, M.SOIL)
    pit = q.sub(la * 0.15, la * rng.uniform(0.45, 0.6), lb * 0.2, lb * rng.uniform(0.55, 0.8))
    hit = cv.poly_mask(pit.p)
    if hit is not None:
        cv.paint(hit[0], hit[1], CLUTTER, M.SOIL, cv.new_id(), cv.ground[hit[0]] - 3.0)
    c, ang = local_point(q, la * 0.75, lb * 0.55)
    paint_building(
        cv,
        c,
        min(20, la * 0.3),
        min(14, lb * 0.4),
        ang,
        "flat",
        rng.uniform(3.5, 7),
        M.ROOF_CONCRETE,
        rng,
        details=False,
    )
    for _ in range(rng.integers(3, 8)):  # heaps of sand and gravel
        c = q.at(rng.uniform(3, la - 3), rng.uniform(3, lb - 3))
        r = rng.uniform(2, 4)
        hit = cv.disc(c, r)
        if hit is not None:
            sl, ins, rr = hit
            z = cv.base(c) + rng.uniform(1, 3) * (1 - (rr / r) ** 2)
            cv.paint(sl, ins, CLUTTER, int(rng.choice([M.SAND, M.GRAVEL])), cv.new_id(), z)
    for k in range(rng.integers(2, 5)):  # site cabins and material stacks
        c, ang = local_point(q, 4 + 6.5 * k, lb - 3)
        paint_box(cv, c, 6.0, 2.4, ang, 2.6, CLUTTER, M.CONTAINER)
    for _ in range(rng.integers(3, 9)):
        c, ang = local_point(q, rng.uniform(3, la - 3), rng.uniform(3, lb - 3))
        paint_box(
            cv,
            c,
            rng.uniform(1.5, 4),
            rng.uniform(1.2, 2.5),
            ang + rng.uniform(0, 3),
            rng.uniform(0.5, 1.5),
            CLUTTER,
            M.MISC,
        )
    for _ in range(rng.integers(1, 3)):  # excavators, dumpers
        c, ang = local_point(q, rng.uniform(5, la - 5), rng.uniform(5, lb - 5))
        paint_box(cv, c, 5.5, 2.8, ang + rng.uniform(0, 3), 3.0, CLUTTER, M.MISC)
    for _ in range(rng.integers(0, 3)):  # scaffolding and formwork stacks
        c, ang = local_point(q, rng.uniform(4, la - 4), rng.uniform(4, lb - 4))
        paint_box(
            cv,
            c,
            rng.uniform(4, 8),
            rng.uniform(2, 3),
            ang,
            rng.uniform(1, 2.5),
            CLUTTER,
            M.CONTAINER,
        )


def _depot_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """A container depot: gravel or asphalt yards with stacked container rows, a hall,
    lorries at the gate (a rare zone; clutter dominates)."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, IMP, M.GRAVEL if rng.random() < 0.6 else M.ASPHALT)
    hall_a = min(40.0, 0.3 * la)
    c, ang = local_point(q, hall_a / 2 + 3, lb * 0.25)
    paint_building(
        cv,
        c,
        hall_a,
        min(24.0, 0.35 * lb),
        ang,
        "flat",
        rng.uniform(8, 12),
        int(rng.choice([M.ROOF_METAL, M.ROOF_BITUMEN])),
        rng,
        pitch_deg=5,
    )
    yard = q.sub(hall_a + 8, la - 2, 2, lb - 2)
    for b in np.arange(1.5, yard.lb - 2.4, rng.uniform(6.5, 8.5)):  # double rows, lanes
        for off in (0.0, 2.5):
            a = rng.uniform(0.5, 3)
            while a + 6.1 < yard.la - 0.5:
                if rng.random() < 0.85:
                    c2, ang2 = local_point(yard, a + 3.05, b + off + 1.2)
                    height = 2.6 * rng.integers(1, 5)
                    paint_box(cv, c2, 6.0, 2.4, ang2, height, CLUTTER, M.CONTAINER)
                a += 6.3
    for k in range(int(rng.integers(2, 6))):  # lorries and trailers by the hall
        c2, ang2 = local_point(
            q, 4 + k * 4.5, lb * 0.25 + min(24.0, 0.35 * lb) / 2 + 9, along=False
        )
        paint_box(cv, c2, 13.0, 2.55, ang2, 3.8, CLUTTER, M.MISC)


def _parking_block(cv: Canvas, q: Quad, rng: np.random.Generator) -> None:
    """Large parking lots (a park-and-ride, a stadium's or a mall's) split by planted
    strips with trees (a rare zone; cars dominate)."""
    la, lb = q.la, q.lb
    paint_ground(cv, q, LOW_VEG, M.GRASS)
    n = max(1, int(round(lb / rng.uniform(34, 44))))
    cuts = np.linspace(0, lb, n + 1)
    occupancy = rng.uniform(0.55, 0.95)
    for i in range(n):
        lot = q.sub(2, la - 2, cuts[i] + 2, cuts[i + 1] - 2)
        paint_parking(cv, lot, rng, occupancy=occupancy)
        for a in np.arange(rng.uniform(3, 8), la - 3, rng.uniform(10, 16)):
            if i + 1 < n:
                paint_tree(cv, q.at(a, cuts[i + 1]), rng.uniform(2.5, 4), rng.uniform(7, 12), rng)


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


BLOCK_PAINTERS = {
    "centre": _centre_block,
    "residential": _residential_block,
    "industrial": _industrial_block,
    "park": _park_block,
    "construction": _construction_block,
    "depot": _depot_block,
    "parking": _parking_block,
}


def paint_street_furniture(cv: Canvas, roads: list[Road], rng: np.random.Generator) -> None:
    """Street trees on sidewalks, cars parked at the kerbs and driving in the lanes."""
    junctions = np.array([p for p, _, _ in road_crossings(roads)] or [[-1e9, -1e9]])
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
                        paint_tree(cv, p, rng.uniform(3, 5), rng.uniform(10, 18), rng)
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
                    paint_car(cv, p, ang + rng.normal(0, 0.02), rng)
        for _ in range(rng.integers(0, 3)):  # kiosks, recycling bins, barriers on sidewalks
            s = rng.uniform(0, length)
            lat = rng.choice([-1, 1]) * (r.width / 2 - (r.width - r.carriage) / 4)
            p = r.p + s * d + lat * nrm
            if np.min(np.linalg.norm(junctions - p, axis=1)) > 8 and _free(cv, p, 3, 2, ang):
                paint_box(
                    cv,
                    p,
                    rng.uniform(1.5, 3.0),
                    rng.uniform(1.0, 1.6),
                    ang,
                    rng.uniform(1.2, 2.6),
                    CLUTTER,
                    int(rng.choice([M.CONTAINER, M.MISC])),
                )
        if r.main:
            for _ in range(rng.integers(2, 8)):
                s = rng.uniform(0, length)
                lat = rng.choice([-1, 1]) * r.carriage / 4
                p = r.p + s * d + lat * nrm
                if np.min(np.linalg.norm(junctions - p, axis=1)) > 6 and _lane_free(cv, p, ang):
                    paint_car(cv, p, ang + rng.normal(0, 0.02), rng)


def _free(cv: Canvas, p, length: float, width: float, ang: float) -> bool:
    """Whether an oriented rectangle holds no building, car or clutter yet."""
    hit = cv.rect(p, length, width, ang)
    if hit is None:
        return False
    sl, inside, _, _ = hit
    lab = cv.labels[sl][inside]
    return not bool(np.any((lab == BUILDING) | (lab == CAR) | (lab == CLUTTER)))


def _lane_free(cv: Canvas, p, ang: float) -> bool:
    hit = cv.rect(p, 5.0, 2.0, ang)
    if hit is None:
        return False
    sl, inside, _, _ = hit
    m = cv.mat[sl][inside]
    return bool(np.all((m == M.ASPHALT) | (m == M.MARKING)))
