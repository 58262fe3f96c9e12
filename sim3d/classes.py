"""Class tables: the names and display colours of a scene's semantic classes.

Class ids are the row indices of the table; ``IGNORE`` (255) marks pixels without a label
and is never a class of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["IGNORE", "ClassTable", "POTSDAM"]

IGNORE = 255
"""Label id of unlabelled pixels (ignored by losses and metrics)."""


@dataclass(frozen=True)
class ClassTable:
    """Names and RGB display colours of K classes; class id ``k`` is row ``k``."""

    names: tuple[str, ...]
    colours: tuple[tuple[int, int, int], ...]

    def __post_init__(self) -> None:
        if len(self.names) != len(self.colours):
            raise ValueError(
                f"class table has {len(self.names)} names but {len(self.colours)} colours; "
                "give one colour per class"
            )
        if not 0 < len(self.names) < IGNORE:
            raise ValueError(f"a class table needs 1..254 classes, got {len(self.names)}")

    @property
    def num_classes(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Class id of ``name``; a clear error lists the known names."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(
                f"unknown class {name!r}; known classes: {', '.join(self.names)}"
            ) from None

    def colourise(self, labels: np.ndarray) -> np.ndarray:
        """labels (H, W) uint8 class ids -> (H, W, 3) uint8 colours; ignore is black."""
        lut = np.zeros((256, 3), np.uint8)
        lut[: self.num_classes] = np.asarray(self.colours, np.uint8)
        return lut[labels]

    def to_dict(self) -> dict:
        return {"names": list(self.names), "colours": [list(c) for c in self.colours]}

    @classmethod
    def from_dict(cls, data: dict) -> ClassTable:
        return cls(tuple(data["names"]), tuple(tuple(int(v) for v in c) for c in data["colours"]))


POTSDAM = ClassTable(
    names=("impervious", "building", "low_vegetation", "tree", "car", "clutter"),
    colours=((255, 255, 255), (0, 0, 255), (0, 255, 255), (0, 255, 0), (255, 255, 0), (255, 0, 0)),
)
"""The six ISPRS Potsdam classes with the benchmark's official colours."""
