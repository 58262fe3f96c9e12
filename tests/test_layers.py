"""The packages import one way: each layer only from the layers below it (so no cycles),
and ``sim3d`` (the world) never from ``semial`` (the learning loop). Read from the source
with ``ast``, every import (also those inside functions) counted."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = (
    "sim3d",
    "semial.config_io",
    "semial.provenance",
    "semial.metrics",
    "semial.model",
    "semial.training",
    "semial.mapping",
    "semial.label_selection",
    "semial.planning",
    "semial.pretrain",
    "semial.campaign",
    "semial.viz",
    "semial.sweep",
    "semial.cli",
    "semial.__main__",
)
"""From the bottom up."""


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "sim3d":
        return "sim3d"
    if parts[0] == "semial" and len(parts) > 1:
        return f"semial.{parts[1]}"
    return None


def imports() -> dict[str, set[tuple[str, str]]]:
    """Per layer, the (importing file, imported layer) pairs that cross layers."""
    out: dict[str, set[tuple[str, str]]] = {}
    for package in ("sim3d", "semial"):
        for path in (ROOT / package).rglob("*.py"):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            own = layer_of(module.removesuffix(".__init__")) or package
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    other = layer_of(name)
                    if other is not None and other != own:
                        out.setdefault(own, set()).add((str(path.relative_to(ROOT)), other))
    return out


def test_every_layer_is_listed():
    found = {
        layer_of(".".join(p.relative_to(ROOT).with_suffix("").parts))
        for p in (ROOT / "semial").glob("*")
    }
    found |= {"sim3d"}
    assert found - {None, "semial.__init__", "semial.__pycache__"} <= set(LAYERS)


def test_each_layer_imports_only_from_below():
    rank = {name: i for i, name in enumerate(LAYERS)}
    upward = [
        f"{path} imports {other}"
        for own, pairs in imports().items()
        for path, other in sorted(pairs)
        if rank[other] >= rank[own]
    ]
    assert upward == []
