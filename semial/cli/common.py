"""Helpers shared by the commands: ``--set`` parsing and scene summaries."""

from __future__ import annotations

import tomllib
from pathlib import Path

import typer

__all__ = ["load_scene", "parse_sets", "print_scene_info"]


def parse_sets(items: list[str]) -> dict:
    """['mission.budget_s=120', ...] -> nested dict with TOML-typed values (text that is
    not a TOML value stays a string, for the config's validation to judge)."""
    out: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(p.strip() for p in parts):
            raise typer.BadParameter(f"--set {item!r} needs KEY=VALUE, e.g. mission.budget_s=120")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part.strip(), {})
            if not isinstance(child, dict):
                raise typer.BadParameter(f"--set {item!r}: {part} was already set to a value")
            node = child
        node[parts[-1].strip()] = value
    return out


def print_scene_info(scene) -> None:
    """Size, GSD, heights and class shares of ``scene``, one line each."""
    sx, sy = scene.size_m
    lo, hi = scene.height_range
    typer.echo(f"scene {scene.name}: {sx:.1f} x {sy:.1f} m, {scene.shape[1]} x {scene.shape[0]} px")
    typer.echo(f"gsd {scene.gsd} m/px, heights {lo:.2f} .. {hi:.2f} m")
    typer.echo(f"ignored pixels {100 * scene.ignore_fraction():.1f} %")
    for name, frac in scene.class_fractions().items():
        typer.echo(f"  {name:<16} {100 * frac:5.1f} %")


def load_scene(spec: str):
    """The scene of a folder, or of a recipe name or ``.toml`` recipe (built and cached on
    first use, as ``campaign --scene`` does); a folder of that name wins."""
    from sim3d.recipes import available_recipes, resolve_scene
    from sim3d.scene import Scene

    if not Path(spec).exists() and (spec in available_recipes() or spec.endswith(".toml")):
        return resolve_scene(spec)
    return Scene.load(spec)
