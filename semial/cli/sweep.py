"""``semial sweep``: a grid of campaigns on Ray (local by default, a cluster with --address)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer


def sweep(
    spec: Annotated[Path, typer.Argument(help="Sweep spec (TOML): preset, set, grid, variants.")],
    out: Annotated[Path, typer.Option(help="Sweep folder: one run folder per trial.")],
    address: Annotated[
        str | None, typer.Option(help="Ray cluster to join (default: a local instance).")
    ] = None,
    device: Annotated[str | None, typer.Option(help="auto, cpu, cuda or cuda:N.")] = None,
    force: Annotated[bool, typer.Option(help="Delete an existing sweep and start over.")] = False,
    dry_run: Annotated[
        bool,
        typer.Option(help="List the trials and where each stands; start and change nothing."),
    ] = False,
) -> None:
    """Run every trial of SPEC as a run folder OUT/<trial>, then OUT/report.

    Rerunning the same command skips finished trials and resumes unfinished ones. Exits
    with code 1 when a trial failed (its error is in OUT/<trial>/error.txt).

    Example: semial sweep sweeps/places.toml --out runs/places --dry-run
    """
    from semial.config_io import load_toml
    from semial.sweep import parse_spec, run_sweep

    data = load_toml(spec)
    if device is not None:
        data["device"] = device
    parsed = parse_spec(data, f"sweep spec {spec}")
    if dry_run:
        from semial.sweep.runner import status_lines, sweep_status

        statuses = sweep_status(parsed, out)
        for line in status_lines(statuses):
            typer.echo(line)
        done = sum(s.finished for s in statuses)
        typer.echo(f"{len(statuses)} trials, {done} finished; nothing was started")
        return
    result = run_sweep(parsed, out, address=address, force=force)
    if result.failed:
        typer.secho(
            f"{len(result.failed)} of {len(result.trials)} trials did not finish: "
            + ", ".join(t.name for t in result.failed),
            fg="red",
            err=True,
        )
        sys.exit(1)
