"""``semial pretrain``, ``campaign``, ``report`` and ``viz``: the learning jobs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semial.cli.common import parse_sets


def pretrain(
    out: Annotated[Path, typer.Option(help="Checkpoint file to write (.pt).")],
    preset: Annotated[str, typer.Option(help="Model preset: cpu or paper.")] = "cpu",
    scene: Annotated[str | None, typer.Option(help="Source-domain scene or recipe.")] = None,
    image_size: Annotated[int | None, typer.Option(help="Mission image side, px.")] = None,
    fov: Annotated[float, typer.Option(help="Mission camera field of view, degrees.")] = 90.0,
    crop_size: Annotated[int | None, typer.Option(help="Training crops, px (same m/px).")] = None,
    num_train: Annotated[int | None, typer.Option(help="Training images.")] = None,
    epochs: Annotated[int | None, typer.Option(help="Most epochs.")] = None,
    gap_images: Annotated[int, typer.Option(help="Images per style for the gap check.")] = 16,
    force: Annotated[bool, typer.Option(help="Replace an existing checkpoint file.")] = False,
    device: Annotated[str, typer.Option(help="auto, cpu, cuda or cuda:N.")] = "auto",
) -> None:
    """Pre-train the network on a source-style town and report the domain gap.

    Unset options take the campaign's PretrainConfig defaults. A campaign starts from the
    result with --set pretrain.weights=FILE.

    Example: semial pretrain --preset cpu --out models/cpu.pt
    """
    from semial.config_io import ConfigError, from_plain, to_plain
    from semial.model import load_checkpoint
    from semial.model.device import resolve_device
    from semial.pretrain import PretrainConfig, domain_gap
    from semial.training.presets import MODEL_PRESETS
    from sim3d.classes import POTSDAM
    from sim3d.files import check_output_file
    from sim3d.recipes import check_scene

    if preset not in MODEL_PRESETS:
        raise ConfigError(f"unknown model preset {preset!r}; choose {', '.join(MODEL_PRESETS)}")
    check_output_file(out, suffix=".pt", kind="checkpoint", force=force)
    where = resolve_device(device)
    model_preset = MODEL_PRESETS[preset]
    size = image_size or model_preset.image_size or 200
    given = {"scene": scene, "crop_size": crop_size, "num_train": num_train, "epochs": epochs}
    data = dict(to_plain(PretrainConfig()), **{k: v for k, v in given.items() if v is not None})
    cfg = from_plain(PretrainConfig, data, "pretrain")
    check_scene(cfg.scene)
    path = cfg.checkpoint(preset, size, fov, out=out, force=force, device=where)
    ckpt = load_checkpoint(path, device=where)
    report = ckpt.metadata["pretrain"]
    typer.echo(
        f"wrote {path}: {report['epochs_run']} epochs, val mIoU {report['best_val_miou']:.3f}"
    )
    if ckpt.class_names != POTSDAM.names:  # the gap towns are labelled in the Potsdam classes
        typer.echo("domain gap: not measured (the gap towns have other classes than the model)")
        return
    gap = domain_gap(ckpt.model, model_preset, image_size=size, fov_deg=fov, num_images=gap_images)
    typer.echo(
        f"domain gap: mIoU {gap['source']:.3f} on source-style images, "
        f"{gap['target']:.3f} on target-style images of the same layout"
    )


def campaign(
    out: Annotated[Path | None, typer.Option(help="Run folder (required to run).")] = None,
    preset: Annotated[
        str | None,
        typer.Option(help="smoke, quick, study, places or paper (semial list presets); quick."),
    ] = None,
    planner: Annotated[
        str | None, typer.Option(help="Planner (semial list planners); default: the preset's.")
    ] = None,
    strategy: Annotated[
        str | None, typer.Option(help="full, semi, self or clicks; default: the preset's.")
    ] = None,
    scene: Annotated[
        str | None, typer.Option(help="Scene folder or recipe; default: the preset's.")
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed of the run; default: the preset's.")
    ] = None,
    missions: Annotated[
        int | None, typer.Option(help="Number of missions; default: the preset's.")
    ] = None,
    budget: Annotated[
        float | None, typer.Option(help="Flight budget per mission, s; default: the preset's.")
    ] = None,
    threads: Annotated[
        int | None, typer.Option(help="Torch threads (0: all cores); default: the preset's.")
    ] = None,
    device: Annotated[
        str, typer.Option(help="auto, cpu, cuda or cuda:N (this session's; a resume may move).")
    ] = "auto",
    config: Annotated[Path | None, typer.Option(help="TOML file of config overrides.")] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a config key: KEY=VALUE.")
    ] = None,
    resume: Annotated[bool, typer.Option(help="Continue an interrupted run.")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing run folder.")] = False,
    viz: Annotated[bool, typer.Option(help="Stream the missions to a meshcat viewer.")] = False,
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
    tensorboard: Annotated[
        bool, typer.Option(help="Write TensorBoard event files into OUT/tensorboard.")
    ] = True,
    print_config: Annotated[
        bool, typer.Option(help="Print the resolved config as TOML and exit; nothing runs.")
    ] = False,
) -> None:
    """Run a campaign of missions with re-training and evaluation (the main job).

    The run folder gets log.txt, status.json and TensorBoard event files
    (tensorboard --logdir OUT).

    Example: semial campaign --preset study --planner coverage --seed 1 --out runs/cov1

    Unset options take the preset's values; --print-config shows them all.
    """
    from semial.campaign import campaign_preset, run_campaign, with_overrides
    from semial.campaign.config import merge_overrides
    from semial.config_io import load_toml

    overrides: dict = load_toml(config) if config else {}
    given = {
        "planner": planner,
        "scene": scene,
        "seed": seed,
        "missions": missions,
        "threads": threads,
        "labelling": None if strategy is None else {"strategy": strategy},
        "mission": None if budget is None else {"budget_s": budget},
    }
    overrides = merge_overrides(overrides, {k: v for k, v in given.items() if v is not None})
    overrides = merge_overrides(overrides, parse_sets(set_ or []))
    cfg = None
    if preset is not None or overrides or not resume:
        cfg = with_overrides(campaign_preset(preset or "quick"), overrides)
    if print_config:
        import tomli_w

        if cfg is None:  # --resume alone: the run's stored config
            from semial.campaign.run_folder import RunFolder

            if out is None:
                raise typer.BadParameter("--resume --print-config needs --out RUN")
            cfg = RunFolder.stored_config(out)
        typer.echo(tomli_w.dumps(cfg.to_dict()), nl=False)
        return
    if out is None:
        raise typer.BadParameter("give the run folder: --out DIR", param_hint="--out")
    on_waypoint = None
    if viz:
        from semial.campaign.run_folder import RunFolder
        from semial.viz import LiveMission

        if cfg is None:
            RunFolder.check_paths(out, RunFolder.stored_config(out), ("scene",))
        live = LiveMission(cfg or RunFolder.stored_config(out))
        typer.echo(f"meshcat viewer (while this campaign runs): {live.url}")
        on_waypoint = live.on_waypoint
    result = run_campaign(
        cfg,
        out,
        resume=resume,
        force=force,
        progress=not quiet,
        on_waypoint=on_waypoint,
        device=device,
        tensorboard=tensorboard,
    )
    typer.echo(f"run folder: {result.run}")
    for row in result.rows:
        typer.echo(
            f"mission {row['mission']}: mIoU {row['miou']:.3f} acc {row['accuracy']:.3f} "
            f"human images {row['human_images']} pixels {row['human_pixels']} "
            f"clicks {row.get('human_clicks', 0)} seconds {row.get('human_seconds', 0):.0f}"
        )


def list_(
    what: Annotated[
        str, typer.Argument(help="presets, planners, strategies, memories or scenes.")
    ] = "presets",
) -> None:
    """List what exists, one line each: presets, planners, strategies, memories (of a
    deployment sequence) or scene recipes; plug-ins of installed packages included.

    Example: semial list scenes
    """
    from semial.campaign.config import PRESET_DESCRIPTIONS, PRESETS

    if what == "presets":
        rows = {name: PRESET_DESCRIPTIONS.get(name, "") for name in PRESETS}
    elif what == "planners":
        from semial.planning import PLANNERS

        rows = {name: _first_line(cls.__doc__) for name, cls in PLANNERS.items()}
    elif what == "strategies":
        from semial.labelling.strategies import STRATEGIES

        rows = {name: cls.description for name, cls in STRATEGIES.items()}
    elif what == "memories":
        from semial.continual.memory import MEMORIES

        rows = {name: cls.description for name, cls in MEMORIES.items()}
    elif what == "scenes":
        from sim3d.recipes import SCENES_DIR, available_recipes, load_recipe

        rows = {name: str(load_recipe(name).get("description", "")) for name in available_recipes()}
        typer.echo(f"scene recipes in {SCENES_DIR} (or pass a scene folder):")
    else:
        raise typer.BadParameter(
            f"{what!r}: choose presets, planners, strategies, memories or scenes",
            param_hint="WHAT",
        )
    width = max(map(len, rows))
    for name, text in rows.items():
        typer.echo(f"{name:<{width}}  {text}")


def _first_line(doc: str | None) -> str:
    return (doc or "").strip().splitlines()[0] if doc and doc.strip() else ""


def report(
    runs: Annotated[list[Path], typer.Argument(help="Run folders, or sequence folders.")],
    out: Annotated[Path, typer.Option(help="Folder for the figures and report.md.")],
    force: Annotated[
        bool,
        typer.Option(help="Replace the report in an existing report folder (other files stay)."),
    ] = False,
) -> None:
    """Learning curves, flown paths and a markdown table of one or more runs; of deployment
    sequences (semial sequence), their accuracy matrices and transfer measures.

    Example: semial report runs/study/*-seed? --out reports/study
    """
    from semial.analysis.report import write_report
    from semial.continual.sequence_report import is_sequence_folder, write_sequence_report

    sequences = [is_sequence_folder(r) for r in runs]
    if any(sequences) and not all(sequences):
        raise typer.BadParameter("give run folders or sequence folders, not both")
    if all(sequences):
        path = write_sequence_report(runs, out, force=force)
    else:
        path = write_report(runs, out, force=force)
    typer.echo(f"wrote {path}")


def viz(
    run: Annotated[Path, typer.Argument(help="A run folder.")],
    html: Annotated[Path, typer.Option(help="HTML file to write.")],
    mode: Annotated[str, typer.Option(help="Map colours: class, uncertainty or counts.")] = "class",
    force: Annotated[bool, typer.Option(help="Replace an existing HTML file.")] = False,
) -> None:
    """Write one self-contained meshcat HTML file of a run (scene, paths, final map, and
    with strategy clicks each mission's answered segments, coloured by class); open it in
    a browser, now or later: it needs no server, and the command prints only its path.

    Example: semial viz runs/demo --html runs/demo.html
    """
    from semial.viz import export_run_html

    path = export_run_html(run, html, mode, force=force)
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


def status(
    folders: Annotated[list[Path], typer.Argument(help="Run folders, or sweep folders.")],
) -> None:
    """Where each run stands, one line each, from its status.json: the phase and mission,
    missions done, the epoch, the minutes left; "stopped" for a run whose process is gone or
    whose heartbeat (rewritten every 30 s while it runs) is over 5 minutes old, however it
    was stopped, with the command that resumes it. A sweep folder: each of its trials.

    Example: semial status runs/a runs/study
    """
    from semial.campaign.tracking import read_status, status_line

    for folder in folders:
        trials = sorted(p.parent for p in folder.glob("*/config.toml"))
        if not (folder / "config.toml").is_file() and not trials:
            raise typer.BadParameter(f"{folder} is no run folder (no config.toml) or sweep folder")
        for run in [folder] if (folder / "config.toml").is_file() else trials:
            state = read_status(run)
            line = f"{run}: {status_line(state)}"
            if state is not None and state.get("phase") == "stopped":
                line += f"; resume: semial campaign --resume --out {run}"
            typer.echo(line)


def upgrade(
    folders: Annotated[
        list[Path], typer.Argument(help="Run folders, sequence folders or sweep folders.")
    ],
) -> None:
    """Bring run and sequence folders an earlier semial wrote up to date, in place, once:
    old re-training keys into the retraining section, the stored device dropped, and
    labelling.self_pseudo = "sparse" where the setting did not exist yet (what such runs
    did). Then they resume, report and show as before. A sweep folder: each of its trials.
    A current folder is left as it is.

    Example: semial upgrade runs/study
    """
    from semial.campaign.run_folder import RunFolder
    from semial.continual.sequence import upgrade_sequence
    from semial.continual.sequence_report import is_sequence_folder

    for folder in folders:
        trials = sorted(p.parent for p in folder.glob("*/config.toml"))
        if not (folder / "config.toml").is_file() and not is_sequence_folder(folder) and trials:
            typer.echo(f"{folder}: a sweep of {len(trials)} trials")
            _upgrade_each(trials, RunFolder.upgrade)
            continue
        upgrade_one = upgrade_sequence if is_sequence_folder(folder) else RunFolder.upgrade
        _upgrade_each([folder], upgrade_one)


def _upgrade_each(folders: list[Path], upgrade_one) -> None:
    for folder in folders:
        changes = upgrade_one(folder)
        if not changes:
            typer.echo(f"{folder}: current, left as it is")
            continue
        typer.echo(f"{folder}: upgraded")
        for change in changes:
            typer.echo(f"  {change}")
