"""Plug-ins by name: the one registry idiom of planners, labelling strategies and memories.

Every plug-in class carries its ``name``; a registry maps names to classes and finds a
name in three places, in this order:

1. the classes registered with :meth:`Registry.register` (semial's own, and any module the
   user imported before building a config);
2. a ``"module:Class"`` name (``"my_lab.planners:SpiralConfig"``): the module is imported
   and the class registered under that whole name, so a config that names it works in
   every process that can import the module: a ``--resume``, ``semial report``, a Ray
   worker;
3. the Python entry points of the registry's group (``semial.planners``,
   ``semial.strategies``, ``semial.memories``) of every installed distribution: a
   package that declares

       [project.entry-points."semial.planners"]
       spiral = "my_lab.planners:SpiralConfig"

   makes ``planner = "spiral"`` work everywhere it is installed, with no import to write.

A class found by 2 or 3 is checked to have what its kind needs (a strategy subclasses
``Strategy``, a planner config has ``build``, ``uses_map`` ...), and an entry point's class
to carry the entry point's name (``name = "spiral"``).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from importlib.metadata import entry_points
from typing import Generic, TypeVar

__all__ = ["PluginError", "Registry"]

T = TypeVar("T")


class PluginError(ValueError):
    """A name that no registered class, module or entry point gives, or a plug-in that
    does not fit its registry."""


class Registry(Generic[T]):
    """Classes of one kind (``kind``: "planner", "strategy", "memory") by ``name``."""

    def __init__(self, kind: str, group: str, base: type) -> None:
        self.kind = kind
        self.group = group
        """Entry-point group that installed distributions declare their plug-ins in."""
        self.base = base
        """The class every plug-in subclasses (it declares ``name`` and the hooks)."""
        self._classes: dict[str, type[T]] = {}
        self._imported: dict[str, type[T]] = {}
        """``"module:Class"`` names resolved so far (not listed by :meth:`names`)."""
        self._entry_points_read = False

    def register(self, cls: type[T]) -> type[T]:
        """Add ``cls`` under its ``name`` (a decorator); a second class of a name is
        refused."""
        self._check(cls, cls.__qualname__)
        name = cls.name  # type: ignore[attr-defined]
        if name in self._classes and self._classes[name] is not cls:
            raise PluginError(f"a {self.kind} named {name!r} is registered already")
        self._classes[name] = cls
        return cls

    def get(self, name: str) -> type[T]:
        """The class of ``name`` (see the module docstring for where it is looked up)."""
        if name in self._classes:
            return self._classes[name]
        if ":" in name:
            if name not in self._imported:
                self._imported[name] = self._from_module(name)
            return self._imported[name]
        self._read_entry_points()
        if name in self._classes:
            return self._classes[name]
        raise PluginError(
            f"unknown {self.kind} {name!r}; choose one of {', '.join(self.names())}, or "
            f"name one of your own as 'module:Class'"
        )

    def __contains__(self, name: object) -> bool:
        if not isinstance(name, str):
            return False
        try:
            self.get(name)
        except PluginError:
            return False
        return True

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def names(self) -> tuple[str, ...]:
        """Every name known without importing a module: registered and installed."""
        self._read_entry_points()
        return tuple(self._classes)

    def values(self) -> Iterator[type[T]]:
        return (cls for _, cls in self.items())

    def items(self) -> Iterator[tuple[str, type[T]]]:
        self._read_entry_points()
        return iter(list(self._classes.items()))

    def _check(self, cls: object, where: str) -> None:
        if not isinstance(cls, type):
            raise PluginError(f"{self.kind} {where}: not a class")
        if not issubclass(cls, self.base):
            raise PluginError(f"{self.kind} {where}: not a subclass of {self.base.__qualname__}")
        name = cls.name  # type: ignore[attr-defined]
        if not isinstance(name, str) or not name:
            raise PluginError(f"{self.kind} {where}: needs a non-empty name")

    def _from_module(self, name: str) -> type[T]:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise PluginError(
                f"{self.kind} {name!r}: cannot import {module_name!r} ({err})"
            ) from None
        cls = getattr(module, attr, None)
        if not isinstance(cls, type):
            raise PluginError(f"{self.kind} {name!r}: {module_name} has no class {attr!r}")
        self._check(cls, name)
        return cls

    def _read_entry_points(self) -> None:
        if self._entry_points_read:
            return
        for point in entry_points(group=self.group):
            if point.name in self._classes:
                continue
            try:
                cls = point.load()
            except Exception as err:  # whatever its import raises, named as the plug-in's
                raise PluginError(
                    f"{self.kind} {point.name!r} of entry point {point.value!r} "
                    f"({self.group}) cannot be loaded: {err}"
                ) from None
            self._check(cls, point.value)
            if getattr(cls, "name", None) != point.name:
                raise PluginError(
                    f"entry point {point.name!r} ({self.group}) gives {point.value}, whose "
                    f"name is {getattr(cls, 'name', None)!r}; they must agree"
                )
            self._classes[point.name] = cls
        self._entry_points_read = True  # only once all loaded: a broken one is named each time
