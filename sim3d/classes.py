"""Class tables: the names and display colours of a scene's semantic classes, and class
files that describe a data set's own classes.

Class ids are the row indices of the table; ``IGNORE`` (255) marks pixels without a label
and is never a class of its own. A class file (TOML or JSON, :func:`read_class_file`)
gives a data set's classes with the label ids its rasters use and the id of unlabelled
pixels; an importer turns those ids into the table's rows. Without one a scene has the six
Potsdam classes, label ids 0..5 and 255 ignore (:data:`DEFAULT_CLASSES`)::

    ignore = 0                      # label id of unlabelled pixels (default 255)
    [[classes]]
    name = "ground"
    id = 1                          # its label id in the label raster
    colour = [128, 128, 128]        # display colour, and its colour in colour-coded labels
    town = ["impervious"]           # recipes only: the generated town's classes it takes
"""

from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_CLASSES",
    "IGNORE",
    "POTSDAM",
    "ClassFile",
    "ClassTable",
    "class_file_from_dict",
    "read_class_file",
]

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


@dataclass(frozen=True)
class ClassFile:
    """A class table with the label ids of the rasters it describes, as read from a
    class file (:func:`read_class_file`).

    ``table``: the scene's classes; class ``k`` of the scene is row ``k``, the file's
    ``k``-th class. ``ids`` (K,): the label id of each class in a label raster. ``ignore``:
    the label id of unlabelled pixels. ``ignore_colour``: the colour of unlabelled pixels
    in colour-coded label rasters. ``town`` (K,): per class, the classes of a generated town
    (:data:`POTSDAM` names) it takes when a recipe names the file; empty: none.
    """

    table: ClassTable
    ids: tuple[int, ...]
    ignore: int = IGNORE
    ignore_colour: tuple[int, int, int] = (0, 0, 0)
    town: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self) -> None:
        k = self.table.num_classes
        if len(self.ids) != k or (self.town and len(self.town) != k):
            raise ValueError(f"a class file needs one id (and town list) per class, got {self.ids}")
        if len(set(self.ids)) != k or self.ignore in self.ids:
            raise ValueError(f"label ids {list(self.ids)} and ignore {self.ignore} must differ")

    @property
    def is_identity(self) -> bool:
        """Whether label ids are the scene's class ids already (0..K-1, ignore 255)."""
        return self.ids == tuple(range(self.table.num_classes)) and self.ignore == IGNORE

    def decode(
        self, ids: np.ndarray, nodata: float | None = None, source: str = "labels"
    ) -> np.ndarray:
        """Label ids (H, W) integer, as a label raster holds them -> the scene's class ids
        (H, W) uint8, ``ignore`` and ``nodata`` to :data:`IGNORE`. Any other id is refused
        with its pixel count (ValueError)."""
        ids = np.asarray(ids)
        lut = np.full(int(max(self.ids + (self.ignore,))) + 1, -1, np.int64)
        lut[list(self.ids)] = np.arange(self.table.num_classes)
        lut[self.ignore] = IGNORE
        inside = (ids >= 0) & (ids < len(lut))
        out = np.full(ids.shape, -1, np.int64)
        out[inside] = lut[ids[inside]]
        if nodata is not None and np.isfinite(nodata):
            out[ids == nodata] = IGNORE
        bad = out < 0
        if bad.any():
            values, counts = np.unique(ids[bad], return_counts=True)
            listed = ", ".join(
                f"{int(v)} ({int(c)} px)" for v, c in zip(values[:5], counts[:5], strict=True)
            )
            known = ", ".join(f"{i} {n}" for i, n in zip(self.ids, self.table.names, strict=True))
            raise ValueError(
                f"{source} holds ids {listed} outside the table of {self.table.num_classes} "
                f"classes ({known}; {self.ignore} ignore); remap them first, or give a class "
                "file (--classes) that lists them"
            )
        return out.astype(np.uint8)

    def from_town(self, labels: np.ndarray) -> np.ndarray:
        """A generated town's labels (H, W) uint8 (:data:`POTSDAM` ids) -> this table's
        class ids (H, W) uint8: each class takes the town classes of its ``town`` list; the
        others become :data:`IGNORE`."""
        lut = np.full(256, IGNORE, np.uint8)
        for k, names in enumerate(self.town):
            for name in names:
                lut[POTSDAM.index(name)] = k
        return lut[labels]

    def to_dict(self) -> dict:
        """Plain data, as the file holds it."""
        classes = []
        for k, name in enumerate(self.table.names):
            entry = {"name": name, "id": self.ids[k], "colour": list(self.table.colours[k])}
            if self.town:
                entry["town"] = list(self.town[k])
            classes.append(entry)
        return {
            "ignore": self.ignore,
            "ignore_colour": list(self.ignore_colour),
            "classes": classes,
        }


DEFAULT_CLASSES = ClassFile(
    POTSDAM, ids=tuple(range(POTSDAM.num_classes)), town=tuple((n,) for n in POTSDAM.names)
)
"""The classes a scene has without a class file: :data:`POTSDAM`, label ids 0..5 in its
order (0 impervious, 1 building, 2 low_vegetation, 3 tree, 4 car, 5 clutter), 255 ignore,
black ignore colour."""

_CLASS_KEYS = {"name", "id", "colour", "town"}


def read_class_file(path: str | os.PathLike) -> ClassFile:
    """Read a class file: TOML (``.toml``) or JSON (``.json``).

    ``ignore`` (label id of unlabelled pixels, default 255), ``ignore_colour`` (default
    black) and a list ``classes`` of tables with ``name``, ``id`` (0..254), ``colour``
    ([r, g, b]) and, for recipes, ``town`` (the generated town's classes it takes). A bad
    file is refused in one line naming the key (ValueError)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeError) as err:
        raise ValueError(f"cannot read the class file {path}: {err}") from None
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise ValueError(
            f"class file {path} is not valid {path.suffix[1:].upper()}: {err}"
        ) from None
    return class_file_from_dict(data, str(path))


def class_file_from_dict(data: object, source: str = "class file") -> ClassFile:
    """A :class:`ClassFile` of plain data (see :func:`read_class_file`)."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a table with a 'classes' list")
    unknown = set(data) - {"ignore", "ignore_colour", "classes"}
    if unknown:
        raise ValueError(
            f"{source}: unknown keys {sorted(unknown)}; allowed: ignore, ignore_colour, classes"
        )
    entries = data.get("classes")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{source}: 'classes' must be a non-empty list of tables")
    ignore = _label_id(data.get("ignore", IGNORE), f"{source}: ignore", top=255)
    ignore_colour = _colour(data.get("ignore_colour", [0, 0, 0]), f"{source}: ignore_colour")
    names, ids, colours, towns = [], [], [], []
    for i, entry in enumerate(entries):
        where = f"{source}: classes[{i}]"
        if not isinstance(entry, dict):
            raise ValueError(f"{where} must be a table with name, id and colour")
        extra = set(entry) - _CLASS_KEYS
        missing = {"name", "id", "colour"} - set(entry)
        if extra or missing:
            raise ValueError(
                f"{where}: {'unknown keys ' + str(sorted(extra)) if extra else ''}"
                f"{'; ' if extra and missing else ''}"
                f"{'missing ' + str(sorted(missing)) if missing else ''}; "
                "a class has name, id, colour (and town)"
            )
        name = entry["name"]
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise ValueError(f"{where}.name must be a non-empty name, got {name!r}")
        names.append(name)
        ids.append(_label_id(entry["id"], f"{where}.id", top=254))
        colours.append(_colour(entry["colour"], f"{where}.colour"))
        town = entry.get("town", [])
        if isinstance(town, str):
            town = [town]
        if not isinstance(town, list) or any(t not in POTSDAM.names for t in town):
            raise ValueError(
                f"{where}.town must list classes of a generated town ({', '.join(POTSDAM.names)}), "
                f"got {town!r}"
            )
        towns.append(tuple(town))
    for what, values in (("names", names), ("ids", ids), ("colours", colours)):
        dup = sorted({str(v) for v in values if values.count(v) > 1})
        if dup:
            raise ValueError(f"{source}: class {what} must differ; repeated: {', '.join(dup)}")
    if ignore in ids:
        raise ValueError(f"{source}: ignore id {ignore} is also the id of a class")
    if ignore_colour in colours:
        raise ValueError(
            f"{source}: ignore_colour {list(ignore_colour)} is also a class's colour; "
            "give another ignore_colour"
        )
    taken = [t for town in towns for t in town]
    dup = sorted({t for t in taken if taken.count(t) > 1})
    if dup:
        raise ValueError(f"{source}: town classes {', '.join(dup)} are taken by two classes")
    return ClassFile(
        ClassTable(tuple(names), tuple(colours)),
        tuple(ids),
        ignore,
        ignore_colour,
        tuple(towns) if any(towns) else (),
    )


def _label_id(value: object, where: str, top: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
        raise ValueError(f"{where} must be an integer label id in 0..{top}, got {value!r}")
    return value


def _colour(value: object, where: str) -> tuple[int, int, int]:
    ok = isinstance(value, list | tuple) and len(value) == 3
    if not ok or any(
        isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255 for v in value
    ):
        raise ValueError(f"{where} must be [r, g, b] with integers 0..255, got {value!r}")
    return tuple(value)  # type: ignore[return-value]
