"""Compiled (numba) loops of :mod:`sim3d.raycast`: which blocks each ray meets, in which
scene each block is cast, and the gathers and scatters around the casts. All numba code of
the block caster lives in this one module (numba caches per source file)."""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "frame_cells",
    "gather",
    "group",
    "holders",
    "meets",
    "rest",
    "route",
    "scatter_min",
]

_JIT = {"cache": True, "nogil": True}


@numba.njit(**_JIT)
def _cell(b, inv_step, v, d, hint):
    """Cell of coordinate ``v`` among ascending boundaries ``b`` (about ``1 / inv_step``
    apart), trying cell ``hint`` first, moving in direction ``d``: a point on a boundary
    goes to the cell behind it, so that no cell along the way is skipped."""
    last = len(b) - 2
    c = hint
    if not (b[c] < v < b[c + 1]):
        c = min(max(int((v - b[0]) * inv_step), 0), last)
    while c > 0 and (v < b[c] or (d > 0 and v == b[c])):
        c -= 1
    while c < last and (v > b[c + 1] or (d <= 0 and v == b[c + 1])):
        c += 1
    return c


@numba.njit(**_JIT)
def _slab(o, inv, d, lo, hi, ta, tb):
    """[ta, tb] cut to where ``o + t d`` lies in [lo, hi] (inv = 1 / d, unused if d = 0)."""
    if d == 0.0:
        if lo <= o <= hi:
            return ta, tb
        return np.inf, -np.inf
    ua, ub = (lo - o) * inv, (hi - o) * inv
    return max(ta, min(ua, ub)), min(tb, max(ua, ub))


@numba.njit(**_JIT)
def _meet(ox, oy, oz, dx, dy, dz, ix, iy, iz, x0, x1, y0, y1, z0, z1, t0, t1):
    """Entry distance of a ray (origin o, direction d, 1 / d = i) into the box [x0, x1] x
    [y0, y1] x [z0, z1] within [t0, t1], or inf when it misses the box."""
    ta, tb = _slab(ox, ix, dx, x0, x1, t0, t1)
    ta, tb = _slab(oy, iy, dy, y0, y1, ta, tb)
    ta, tb = _slab(oz, iz, dz, z0, z1, ta, tb)
    return ta if ta <= tb else np.inf


@numba.njit(**_JIT)
def _grid_zrange(zlo, zhi):
    """The z range (lo, hi) of the non-empty blocks (inf, -inf when all are empty)."""
    gzlo = np.inf
    gzhi = -np.inf
    for b in range(len(zlo)):
        if zlo[b] <= zhi[b]:
            gzlo = min(gzlo, zlo[b])
            gzhi = max(gzhi, zhi[b])
    return gzlo, gzhi


@numba.njit(**_JIT)
def route(rays, xb, yb, zlo, zhi, pad, inside, pair_block, pair_t, ray_start):
    """Blocks met by every ray -> the number of (ray, block) pairs m, -1 when the buffers
    are too short. Ray i's pairs are ``ray_start[i]:ray_start[i + 1]`` of pair_block (flat
    block ids bx * nby + by) and pair_t (entry distances).

    rays (n, 6) float32 (origin, direction); xb (nbx + 1,), yb (nby + 1,) float64 cell
    boundaries; zlo, zhi (nbx * nby,) float64 block z ranges (zlo > zhi: empty block);
    inside (n,) int64: a cell whose interior holds the ray's whole segment in the grid's
    z range (:func:`frame_cells`), or -1. Such a ray gets that block (unless it is empty)
    with entry distance 0 and no test of its box: a ray that misses the box hits no
    triangle of the block, and a ray's only pair needs no true entry distance (nothing is
    ordered by it), so the hits are those of the full test.
    """
    nbx = len(xb) - 1
    nby = len(yb) - 1
    nb = nbx * nby
    cap = len(pair_block)
    gzlo, gzhi = _grid_zrange(zlo, zhi)
    inv_x = nbx / (xb[nbx] - xb[0])
    inv_y = nby / (yb[nby] - yb[0])
    mark = np.full(nb, -1, np.int64)
    hx = hy = 0  # the last ray's cells: neighbouring rays mostly share them
    m = 0
    for i in range(len(rays)):
        ray_start[i] = m
        if inside[i] >= 0:
            b = inside[i]
            if zlo[b] <= zhi[b]:
                if m == cap:
                    return -1
                pair_block[m] = b
                pair_t[m] = 0.0
                m += 1
            continue
        ox, oy, oz = np.float64(rays[i, 0]), np.float64(rays[i, 1]), np.float64(rays[i, 2])
        dx, dy, dz = np.float64(rays[i, 3]), np.float64(rays[i, 4]), np.float64(rays[i, 5])
        ix = 1.0 / dx if dx != 0.0 else 0.0
        iy = 1.0 / dy if dy != 0.0 else 0.0
        iz = 1.0 / dz if dz != 0.0 else 0.0
        # The ray's interval inside the grid's padded box.
        t0, t1 = _slab(ox, ix, dx, xb[0] - pad, xb[nbx] + pad, 0.0, np.inf)
        t0, t1 = _slab(oy, iy, dy, yb[0] - pad, yb[nby] + pad, t0, t1)
        t0, t1 = _slab(oz, iz, dz, gzlo - pad, gzhi + pad, t0, t1)
        if not t0 <= t1:
            continue
        xa = xz = ox  # the segment's xy extent (inf * 0 guarded)
        if dx != 0.0:
            xa, xz = ox + t0 * dx, ox + t1 * dx
        ya = yz = oy
        if dy != 0.0:
            ya, yz = oy + t0 * dy, oy + t1 * dy
        cx0 = _cell(xb, inv_x, min(xa, xz) - pad, 1.0, hx)
        cx1 = _cell(xb, inv_x, max(xa, xz) + pad, 1.0, cx0)
        cy0 = _cell(yb, inv_y, min(ya, yz) - pad, 1.0, hy)
        cy1 = _cell(yb, inv_y, max(ya, yz) + pad, 1.0, cy0)
        hx, hy = cx0, cy0
        if cx1 - cx0 <= 1 and cy1 - cy0 <= 1:
            for cx in range(cx0, cx1 + 1):
                for cy in range(cy0, cy1 + 1):
                    b = cx * nby + cy
                    te = _meet(
                        ox,
                        oy,
                        oz,
                        dx,
                        dy,
                        dz,
                        ix,
                        iy,
                        iz,
                        xb[cx] - pad,
                        xb[cx + 1] + pad,
                        yb[cy] - pad,
                        yb[cy + 1] + pad,
                        zlo[b] - pad,
                        zhi[b] + pad,
                        t0,
                        t1,
                    )
                    if te < np.inf:
                        if m == cap:
                            return -1
                        pair_block[m] = b
                        pair_t[m] = te
                        m += 1
            continue
        # A longer segment: walk its cells (2D DDA), taking neighbours within pad.
        bx = _cell(xb, inv_x, xa, dx, cx0)
        by = _cell(yb, inv_y, ya, dy, cy0)
        ta = t0  # where the ray enters the cell (bx, by)
        while True:
            tx = np.inf
            if dx > 0:
                tx = (xb[bx + 1] - ox) * ix
            elif dx < 0:
                tx = (xb[bx] - ox) * ix
            ty = np.inf
            if dy > 0:
                ty = (yb[by + 1] - oy) * iy
            elif dy < 0:
                ty = (yb[by] - oy) * iy
            # This cell, and a neighbour where the ray's extent here comes within pad.
            tb = min(tx, ty, t1)
            xa = xz = ox
            if dx != 0.0:
                xa, xz = ox + ta * dx, ox + tb * dx
            ya = yz = oy
            if dy != 0.0:
                ya, yz = oy + ta * dy, oy + tb * dy
            ex0 = bx - 1 if bx > 0 and min(xa, xz) < xb[bx] + pad else bx
            ex1 = bx + 1 if bx + 1 < nbx and max(xa, xz) > xb[bx + 1] - pad else bx
            ey0 = by - 1 if by > 0 and min(ya, yz) < yb[by] + pad else by
            ey1 = by + 1 if by + 1 < nby and max(ya, yz) > yb[by + 1] - pad else by
            for cx in range(ex0, ex1 + 1):
                for cy in range(ey0, ey1 + 1):
                    b = cx * nby + cy
                    if mark[b] == i:
                        continue
                    te = _meet(
                        ox,
                        oy,
                        oz,
                        dx,
                        dy,
                        dz,
                        ix,
                        iy,
                        iz,
                        xb[cx] - pad,
                        xb[cx + 1] + pad,
                        yb[cy] - pad,
                        yb[cy + 1] + pad,
                        zlo[b] - pad,
                        zhi[b] + pad,
                        t0,
                        t1,
                    )
                    if te < np.inf:
                        mark[b] = i
                        if m == cap:
                            return -1
                        pair_block[m] = b
                        pair_t[m] = te
                        m += 1
            if tb >= t1:
                break
            if tx <= ty:
                bx += 1 if dx > 0 else -1
            else:
                by += 1 if dy > 0 else -1
            if bx < 0 or bx >= nbx or by < 0 or by >= nby:
                break
            ta = tb
    ray_start[len(rays)] = m
    return m


@numba.njit(**_JIT)
def _segment_cell(rays, i, xb, yb, gzlo, gzhi, pad):
    """The cell whose interior (a pad inside its edges) holds ray i's segment within the
    grid's padded box, or -1; -1 also when the ray does not point down (dz >= 0)."""
    nbx = len(xb) - 1
    nby = len(yb) - 1
    ox, oy, oz = np.float64(rays[i, 0]), np.float64(rays[i, 1]), np.float64(rays[i, 2])
    dx, dy, dz = np.float64(rays[i, 3]), np.float64(rays[i, 4]), np.float64(rays[i, 5])
    if not dz < 0.0:
        return -1
    ix = 1.0 / dx if dx != 0.0 else 0.0
    iy = 1.0 / dy if dy != 0.0 else 0.0
    t0, t1 = _slab(ox, ix, dx, xb[0] - pad, xb[nbx] + pad, 0.0, np.inf)
    t0, t1 = _slab(oy, iy, dy, yb[0] - pad, yb[nby] + pad, t0, t1)
    t0, t1 = _slab(oz, 1.0 / dz, dz, gzlo - pad, gzhi + pad, t0, t1)
    if not t0 <= t1 or not np.isfinite(t1):
        return -1
    xa, xz = ox + t0 * dx, ox + t1 * dx
    ya, yz = oy + t0 * dy, oy + t1 * dy
    lo_x, hi_x = min(xa, xz) - 2 * pad, max(xa, xz) + 2 * pad
    lo_y, hi_y = min(ya, yz) - 2 * pad, max(ya, yz) + 2 * pad
    cx = _cell(xb, nbx / (xb[nbx] - xb[0]), lo_x, 1.0, 0)
    cy = _cell(yb, nby / (yb[nby] - yb[0]), lo_y, 1.0, 0)
    if xb[cx] < lo_x and hi_x < xb[cx + 1] and yb[cy] < lo_y and hi_y < yb[cy + 1]:
        return cx * nby + cy
    return -1


@numba.njit(**_JIT)
def _one_origin(rays, first, w, rows, cols):
    """Whether the rays of a rows x cols pixel block (row length w, its first ray
    ``first``) share one origin."""
    for v in range(rows):
        for u in range(cols):
            i = first + v * w + u
            for a in range(3):
                if rays[i, a] != rays[first, a]:
                    return False
    return True


@numba.njit(**_JIT)
def frame_cells(rays, h, w, step, xb, yb, zlo, zhi, pad):
    """For rays (P * h * w, 6) of P pinhole frames of h x w pixels (row-major, one origin
    per frame): per ray the cell whose interior holds its whole segment in the grid's z
    range, found for step x step pixel blocks at once, or -1 (n,) int64. A block takes the
    cell when its rays share one origin and its four corner rays point down and lie in that
    cell's interior a pad inside its edges: the segment of any ray between them runs from
    the common origin (or the plane z = top of the grid) down to the plane z = bottom, and
    on each plane its point lies in the convex hull of the corners' points, so inside the
    cell too."""
    n = len(rays)
    out = np.full(n, -1, np.int64)
    if h * w == 0 or n % (h * w) != 0:
        return out
    gzlo, gzhi = _grid_zrange(zlo, zhi)
    if not gzlo <= gzhi:
        return out
    for p in range(n // (h * w)):
        base = p * h * w
        for v0 in range(0, h, step):
            v1 = min(v0 + step, h) - 1
            for u0 in range(0, w, step):
                u1 = min(u0 + step, w) - 1
                first = base + v0 * w + u0
                if not _one_origin(rays, first, w, v1 - v0 + 1, u1 - u0 + 1):
                    continue
                c = _segment_cell(rays, first, xb, yb, gzlo, gzhi, pad)
                if c < 0:
                    continue
                for corner in (first + u1 - u0, first + (v1 - v0) * w, base + v1 * w + u1):
                    if _segment_cell(rays, corner, xb, yb, gzlo, gzhi, pad) != c:
                        c = -1
                        break
                if c >= 0:
                    for v in range(v0, v1 + 1):
                        out[base + v * w + u0 : base + v * w + u1 + 1] = c
    return out


@numba.njit(**_JIT)
def rest(first, second, t, ray_start, entry):
    """The pairs (k,) int64, other than the first, that may hold a nearer hit than ``t``
    (n,): of the rays whose hit lies beyond their second entry distance, those entered
    before the hit; ray by ray."""
    out = np.empty(ray_start[-1], np.int64)
    m = 0
    for i in range(len(first)):
        if not t[i] > second[i]:
            continue
        for k in range(ray_start[i], ray_start[i + 1]):
            if k != first[i] and entry[k] < t[i]:
                out[m] = k
                m += 1
    return out[:m]


@numba.njit(**_JIT)
def group(blocks, nb):
    """Positions (m,) of ``blocks`` (m,) grouped by block, in order within each, and the
    block starts (nb + 1,) int64 (a counting sort)."""
    starts = np.zeros(nb + 1, np.int64)
    for k in range(len(blocks)):
        starts[blocks[k] + 1] += 1
    for b in range(nb):
        starts[b + 1] += starts[b]
    fill = starts[:-1].copy()
    order = np.empty(len(blocks), np.int64)
    for k in range(len(blocks)):
        b = blocks[k]
        order[fill[b]] = k
        fill[b] += 1
    return starts, order


@numba.njit(**_JIT)
def meets(ray_start, units, split):
    """(n,) bool: rays with a pair in a ``split`` unit."""
    n = len(ray_start) - 1
    out = np.zeros(n, np.bool_)
    for i in range(n):
        for p in range(ray_start[i], ray_start[i + 1]):
            if split[units[p]]:
                out[i] = True
                break
    return out


@numba.njit(**_JIT)
def holders(
    u_start,
    u_ids,
    u_entry,
    split,
    sub_of_ray,
    b_start,
    b_ids,
    b_entry,
    block_unit,
    nb,
    merged,
    stale,
):
    """(ray, unit) pairs, and (ray, block) pairs of the rays meeting split units -> (ray,
    holder) pairs: ray_start (n + 1,), holder (m,) int64, entry (m,) float64, pair_ray (m,)
    int64 (the ray of each pair), and per ray the pair of smallest entry distance (n,)
    int64 (-1: none) and the smallest entry distance of its other pairs (n,) float64 (inf:
    none). A ray is cast against a unit's merged scene (holder nb + unit) when the unit is
    not split, or when its merged scene is still built and the ray meets none of its stale
    blocks; otherwise against each block of the unit it meets (holder = block id).
    sub_of_ray (n,) maps a ray to its row of the block pairs (-1: none)."""
    n = len(u_start) - 1
    out_start = np.empty(n + 1, np.int64)
    cap = u_start[n] + b_start[len(b_start) - 1]
    out_holder = np.empty(cap, np.int64)
    out_t = np.empty(cap)
    pair_ray = np.empty(cap, np.int64)
    first = np.full(n, -1, np.int64)
    second = np.full(n, np.inf)
    k = 0
    for i in range(n):
        out_start[i] = k
        j = sub_of_ray[i]
        for p in range(u_start[i], u_start[i + 1]):
            u = u_ids[p]
            use_unit = not split[u]
            if not use_unit and merged[u]:
                use_unit = True
                for q in range(b_start[j], b_start[j + 1]):
                    if block_unit[b_ids[q]] == u and stale[b_ids[q]]:
                        use_unit = False
                        break
            if use_unit:
                out_holder[k] = nb + u
                out_t[k] = u_entry[p]
                k += 1
                continue
            for q in range(b_start[j], b_start[j + 1]):
                if block_unit[b_ids[q]] == u:
                    out_holder[k] = b_ids[q]
                    out_t[k] = b_entry[q]
                    k += 1
        for q in range(out_start[i], k):
            pair_ray[q] = i
            if first[i] < 0 or out_t[q] < out_t[first[i]]:
                if first[i] >= 0:
                    second[i] = min(second[i], out_t[first[i]])
                first[i] = q
            else:
                second[i] = min(second[i], out_t[q])
    out_start[n] = k
    return out_start, out_holder[:k], out_t[:k], pair_ray[:k], first, second


@numba.njit(**_JIT)
def gather(rays, idx):
    """Rows ``idx`` (k,) of rays (n, 6) float32 -> (k, 6) float32, contiguous."""
    out = np.empty((len(idx), 6), np.float32)
    for j in range(len(idx)):
        for a in range(6):
            out[j, a] = rays[idx[j], a]
    return out


@numba.njit(**_JIT)
def scatter_min(t, idx, hit):
    """t[idx[j]] = min(t[idx[j]], hit[j]) for every j."""
    for j in range(len(idx)):
        if hit[j] < t[idx[j]]:
            t[idx[j]] = hit[j]
