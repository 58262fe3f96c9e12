"""A vectorised open-addressing hash index: int64 voxel keys -> dense int32 voxel ids.

Ids are handed out 0, 1, 2, ... as keys first appear and never change, so every per-voxel
layer is a plain numpy array indexed by id, and ids given to planners stay valid while the
map grows. The table holds only int32 ids (keys live once, in ``keys[id]``), linear probing,
load factor at most 1/2, multiplicative (Fibonacci) hashing. Every operation is a handful of
numpy gathers and scatters over the whole batch per probe round; batch duplicates are
resolved by "last writer wins" claims, so a batch may hold the same key many times.
"""

from __future__ import annotations

import numpy as np

__all__ = ["VoxelIndex"]

_EMPTY = -1
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _hash(keys: np.ndarray, bits: int) -> np.ndarray:
    """keys (n,) int64 >= 0 -> table positions (n,) int64 in [0, 2**bits)."""
    h = keys.astype(np.uint64, copy=False) * _GOLDEN
    return (h >> np.uint64(64 - bits)).astype(np.int64)


def _insert_unique(table: np.ndarray, bits: int, keys: np.ndarray, ids: np.ndarray) -> None:
    """Place ``ids`` of distinct keys absent from ``table`` (in place)."""
    mask = (1 << bits) - 1
    pos = _hash(keys, bits)
    todo = np.arange(len(keys))
    while todo.size:
        p = pos[todo]
        free = table[p] == _EMPTY
        pf, tf = p[free], todo[free]
        claim = -2 - np.arange(len(pf), dtype=np.int32)
        table[pf] = claim
        won = table[pf] == claim
        table[pf[won]] = ids[tf[won]]
        moved = np.ones(len(todo), bool)
        moved[np.flatnonzero(free)[won]] = False
        todo = todo[moved]
        pos[todo] = (pos[todo] + 1) & mask


class VoxelIndex:
    """Maps int64 keys (>= 0) to int32 ids in insertion order; grows by doubling."""

    def __init__(self, capacity: int = 1 << 16) -> None:
        capacity = max(int(capacity), 16)
        self.bits = int(np.ceil(np.log2(2 * capacity)))
        self.table = np.full(1 << self.bits, _EMPTY, np.int32)
        self.keys = np.empty(capacity, np.int64)
        self.size = 0

    @classmethod
    def from_keys(cls, keys: np.ndarray) -> VoxelIndex:
        """An index whose id ``i`` is ``keys[i]``; keys must be distinct."""
        keys = np.ascontiguousarray(keys, np.int64)
        index = cls(max(len(keys), 16))
        index.keys[: len(keys)] = keys
        index.size = len(keys)
        _insert_unique(index.table, index.bits, keys, np.arange(len(keys), dtype=np.int32))
        return index

    @property
    def nbytes(self) -> int:
        return self.table.nbytes + self.keys.nbytes

    def reserve(self, extra: int) -> None:
        """Make room for ``extra`` more keys (table load <= 1/2 afterwards)."""
        need = self.size + int(extra)
        if need > len(self.keys):
            keys = np.empty(max(need, 2 * len(self.keys)), np.int64)
            keys[: self.size] = self.keys[: self.size]
            self.keys = keys
        if 2 * need > len(self.table):
            bits = self.bits
            while 2 * need > (1 << bits):
                bits += 1
            self.bits = bits
            self.table = np.full(1 << bits, _EMPTY, np.int32)
            ids = np.arange(self.size, dtype=np.int32)
            _insert_unique(self.table, bits, self.keys[: self.size], ids)

    def find(self, keys: np.ndarray) -> np.ndarray:
        """keys (n,) int64 -> ids (n,) int32, -1 where a key is absent."""
        keys = np.asarray(keys, np.int64).ravel()
        out = np.full(len(keys), -1, np.int32)
        mask = (1 << self.bits) - 1
        pos = _hash(keys, self.bits)
        todo = np.arange(len(keys))
        while todo.size:
            s = self.table[pos[todo]]
            occupied = s >= 0
            hit = occupied & (self.keys[np.maximum(s, 0)] == keys[todo])
            out[todo[hit]] = s[hit]
            todo = todo[occupied & ~hit]
            pos[todo] = (pos[todo] + 1) & mask
        return out

    def insert_or_find(self, keys: np.ndarray) -> tuple[np.ndarray, int]:
        """keys (n,) int64, duplicates allowed -> (ids (n,) int32, number of new keys)."""
        keys = np.asarray(keys, np.int64).ravel()
        self.reserve(len(keys))
        table, store = self.table, self.keys
        out = np.empty(len(keys), np.int32)
        mask = (1 << self.bits) - 1
        pos = _hash(keys, self.bits)
        todo = np.arange(len(keys))
        start = self.size
        while todo.size:
            p = pos[todo]
            s = table[p]
            occupied = s >= 0
            hit = occupied & (store[np.maximum(s, 0)] == keys[todo])
            out[todo[hit]] = s[hit]
            free = np.flatnonzero(~occupied)
            if free.size:
                pf, tf = p[free], todo[free]
                claim = -2 - np.arange(len(pf), dtype=np.int32)
                table[pf] = claim
                won = table[pf] == claim
                new = self.size + np.arange(int(won.sum()), dtype=np.int32)
                table[pf[won]] = new
                store[new] = keys[tf[won]]
                out[tf[won]] = new
                self.size += len(new)
                hit[free[won]] = True
            # Losers of a claim retry the same position (it may now hold their own key);
            # keys that met another key move on.
            advance = occupied & ~hit
            keep = ~hit
            todo, advance = todo[keep], advance[keep]
            pos[todo[advance]] = (pos[todo[advance]] + 1) & mask
        return out, self.size - start
