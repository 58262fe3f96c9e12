"""``semial sequence``: a deployment sequence (:mod:`semial.continual.sequence`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def sequence(
    spec: Annotated[
        Path | None,
        typer.Argument(
            help="Sequence file (TOML): preset, set, and one deployments table per world."
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Sequence folder.")] = None,
    device: Annotated[
        str, typer.Option(help="auto, cpu, cuda or cuda:N (this session's; a resume may move).")
    ] = "auto",
    resume: Annotated[bool, typer.Option(help="Continue a killed sequence.")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing sequence folder.")] = False,
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
) -> None:
    """Fly one world after another, the model carried from each deployment to the next;
    print the accuracy matrix (test mIoU of each model on each world) and the transfer.

    Example: semial sequence sequences/target-winter-town.toml --out runs/sequence
    """
    import numpy as np

    from semial.config_io import load_toml
    from semial.continual.sequence import parse_sequence, run_sequence

    if out is None:
        raise typer.BadParameter("give the sequence folder: --out DIR", param_hint="--out")
    if spec is None and not resume:
        raise typer.BadParameter("give the sequence file (or --resume a sequence folder)")
    config = None if spec is None else parse_sequence(load_toml(spec), f"sequence file {spec}")
    result = run_sequence(
        config, out, resume=resume, force=force, device=device, progress=not quiet
    )
    typer.echo(f"sequence folder: {result.root}")
    t = result.scores.shape[1]
    typer.echo("test mIoU      " + "".join(f"  world {j}" for j in range(t)))
    for i, row in enumerate(result.scores):
        name = "pre-trained" if i == 0 else f"after {i - 1}"
        typer.echo(f"{name:<14}" + "".join(f"  {v:7.3f}" for v in row))
    m = result.measures

    def fmt(v: float) -> str:
        return "-" if np.isnan(v) else f"{v:+.3f}"

    typer.echo(
        f"average accuracy {m.average_accuracy:.3f}, backward transfer "
        f"{fmt(m.backward_transfer)}, forward transfer {fmt(m.forward_transfer)}, mean "
        f"forgetting {fmt(m.mean_forgetting)}"
    )
