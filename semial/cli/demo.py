"""``semial demo``: the main job, the ``quick`` campaign on the embedded default scene."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def demo(
    out: Annotated[Path, typer.Option(help="Run folder of the demo.")] = Path("runs/demo"),
    preset: Annotated[str, typer.Option(help="Campaign preset.")] = "quick",
    planner: Annotated[str, typer.Option(help="Planner.")] = "frontier",
    strategy: Annotated[str, typer.Option(help="Labelling strategy.")] = "semi",
) -> None:
    """Run the quick campaign on the default target-style town (the source-style
    pre-trained model is built on first use and cached), then write its report.

    An interrupted demo resumes where it stopped; a finished one is only re-reported.

    Example: semial demo --out runs/demo
    """
    from semial.analysis.report import write_report
    from semial.campaign import campaign_preset, run_campaign, with_overrides

    config = with_overrides(
        campaign_preset(preset), {"planner": planner, "labelling": {"strategy": strategy}}
    )
    resume = (out / "config.toml").is_file()
    if resume:
        from semial.campaign.run_folder import RunFolder
        from sim3d.errors import UserError

        stored = RunFolder.stored_config(out)
        asked = {"preset": preset, "planner": planner, "strategy": strategy}
        had = {
            "preset": stored.preset,
            "planner": stored.planner,
            "strategy": stored.labelling.strategy,
        }
        if asked != had:  # resuming would silently ignore the new options
            differ = ", ".join(
                f"--{k} {asked[k]} (the run has {had[k]})" for k in asked if asked[k] != had[k]
            )
            raise UserError(
                f"{out} holds a demo of other settings: {differ}; give another --out, or "
                "delete the folder to start over"
            )
        typer.echo(f"{out} exists: resuming it (delete it to start over)")
    result = run_campaign(None if resume else config, out, resume=resume)
    report = write_report([result.run], result.run / "report", force=True)
    typer.echo("")
    typer.echo(report.read_text().split("![")[0].strip())
    typer.echo("")
    typer.echo(f"report: {report.resolve()}")
