"""An open-addressing hash index: int64 voxel keys -> dense int32 voxel ids.

Ids are handed out 0, 1, 2, ... as keys first appear and never change, so every per-voxel
layer is a plain numpy array indexed by id, and ids given to planners stay valid while the
map grows. The table holds only int32 ids (keys live once, in ``keys[id]``), linear probing,
load factor at most 1/2, multiplicative (Fibonacci) hashing; the probing loops are compiled
(:mod:`semial.mapping.kernels`), the fusion kernel probes the same table.
"""

from __future__ import annotations

import numpy as np

from semial.mapping import kernels

__all__ = ["VoxelIndex"]

_EMPTY = -1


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
        _, new = index.insert_or_find(keys)
        if new != len(keys):
            raise ValueError(f"keys must be distinct: {len(keys) - new} repeats")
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
            # Re-inserting the stored keys in id order gives every key its old id back.
            ids = np.empty(self.size, np.int32)
            kernels.index_insert(self.table, bits, self.keys, 0, self.keys[: self.size], ids)

    def find(self, keys: np.ndarray) -> np.ndarray:
        """keys (n,) int64 -> ids (n,) int32, -1 where a key is absent."""
        keys = np.ascontiguousarray(keys, np.int64).ravel()
        out = np.empty(len(keys), np.int32)
        kernels.index_find(self.table, self.bits, self.keys, keys, out)
        return out

    def insert_or_find(self, keys: np.ndarray) -> tuple[np.ndarray, int]:
        """keys (n,) int64, duplicates allowed -> (ids (n,) int32, number of new keys);
        new keys get the next ids in order of first appearance."""
        keys = np.ascontiguousarray(keys, np.int64).ravel()
        if len(keys) and keys.min() < 0:
            raise ValueError(f"keys must be >= 0, got {keys.min()}")
        self.reserve(len(keys))
        out = np.empty(len(keys), np.int32)
        start = self.size
        self.size = kernels.index_insert(self.table, self.bits, self.keys, start, keys, out)
        return out, self.size - start
