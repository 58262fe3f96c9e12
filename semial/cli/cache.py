"""``semial cache``: the built scenes and pre-trained models semial keeps (:mod:`semial.cache`)."""

from __future__ import annotations

from typing import Annotated

import typer


def _mb(size_bytes: int) -> str:
    return f"{size_bytes / 1e6:.1f} MB"


def cache(
    clear: Annotated[
        bool, typer.Option(help="Remove every listed entry (each is built again on first use).")
    ] = False,
) -> None:
    """List the cache ($SEMIAL_CACHE, else ~/.cache/semial): each built scene and
    pre-trained model with its size and what it is (recipe and size; model preset, source
    scene, camera, precision, threads); --clear removes them. Nothing else in the folder is
    touched. A running campaign reads its pre-trained model from here at every re-training:
    clear only while none runs.

    Example: semial cache --clear
    """
    from semial.cache import cache_entries, clear_cache
    from sim3d.recipes import cache_dir

    root = cache_dir()
    entries = cache_entries(root)
    typer.echo(f"cache {root}: {len(entries)} entries, {_mb(sum(e.size_bytes for e in entries))}")
    for e in entries:
        typer.echo(f"{e.kind:<5}  {_mb(e.size_bytes):>9}  {e.path.relative_to(root)}  {e.about}")
    if clear and entries:
        removed, skipped = clear_cache(entries)
        typer.echo(f"removed {len(removed)} entries, {_mb(sum(e.size_bytes for e in removed))}")
        for e in skipped:
            typer.echo(f"left {e.path.relative_to(root)}: another process is building it")
