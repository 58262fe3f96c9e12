"""A deployment sequence: one robot flown over one world after another, the model carried
from each deployment to the next, scored after each on every world of the sequence (issue
31; the measures are in :mod:`semial.continual.transfer`).

Each deployment is an ordinary campaign (the sequence's ``campaign`` config, with the
deployment's scene and test scene) in its own run folder ``OUT/deployment_NN``; from the
second on, it starts from the previous deployment's final model (``pretrain.weights``), and
``retraining.start = "pretrained"`` re-trains from that start after each mission. What it
keeps of earlier worlds is the sequence's ``memory`` (:mod:`semial.continual.memory`): after
each deployment the memory is offered the deployment's last training set, and its buffer
(``OUT/memory_NN.npz``) joins every re-training of the next deployment
(``retraining.replay``); ``none`` keeps nothing (fine-tuning on the new world only).

::

    OUT/sequence.toml          the sequence's config (what decides its results; scene
                               folders and files as absolute paths)
    OUT/deployment_00/ ...     one run folder per deployment (resumable as any run)
    OUT/memory_NN.npz          the replay buffer after deployment NN (not for ``none``)
    OUT/transfer.json          the accuracy matrix, row by row as the models are scored,
                               with each deployment's human labels and its memory's size

A killed sequence resumes where it stopped (``resume``): finished deployments are skipped,
the unfinished one resumes at its last completed mission, rows already scored are kept.
One process writes a sequence folder at a time (it is locked while the sequence runs).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import Field, field_validator
from pydantic.dataclasses import dataclass as config_dataclass

from semial.campaign.config import CampaignConfig, campaign_preset, with_overrides
from semial.campaign.upgrade import check_current, upgrade_config
from semial.config_io import STRICT, ConfigError, from_plain, load_toml, to_plain, write_toml_atomic
from semial.continual.memory import MEMORIES, memory_for
from semial.continual.transfer import TransferMeasures, transfer_measures
from semial.training import LabelledSet
from sim3d.files import FolderLock, check_output_folder, write_atomic

__all__ = [
    "Deployment",
    "SequenceConfig",
    "SequenceResult",
    "deployment_config",
    "parse_sequence",
    "run_sequence",
    "stored_sequence",
    "upgrade_sequence",
]

MARKER = "sequence.toml"


@config_dataclass(frozen=True, config=STRICT)
class Deployment:
    """One world of a sequence."""

    scene: Annotated[str, Field(min_length=1)]
    """Scene folder or recipe name flown in this deployment."""
    test_scene: str | None = None
    """Where the deployment's world is scored: a scene of its own (e.g. ``study-test``), or
    None: a held-out area of ``scene`` (``evaluation.test_side``, ``test_fraction`` or
    ``test_rect``)."""


@config_dataclass(frozen=True, config=STRICT)
class SequenceConfig:
    """Everything that decides a sequence's results."""

    deployments: Annotated[tuple[Deployment, ...], Field(min_length=1)]
    """The worlds in the order they are flown."""
    campaign: CampaignConfig = field(default_factory=lambda: campaign_preset("quick"))
    """The campaign of every deployment (planner, strategy, missions, model...); its
    ``scene`` and ``evaluation.scene`` are replaced by each deployment's."""
    memory: str = "none"
    """What is kept of earlier worlds: ``none``, ``full``, ``reservoir`` or ``uncertain``
    (:data:`semial.continual.memory.MEMORIES`, or your own as ``module:Class``)."""
    buffer_size: Annotated[int, Field(ge=1)] = 64
    """Images a bounded memory (``reservoir``, ``uncertain``) keeps."""

    @field_validator("memory")
    @classmethod
    def _known_memory(cls, value: str) -> str:
        MEMORIES.get(value)  # refused here, with the known names, when it is unknown
        return value

    def to_dict(self) -> dict:
        return to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> SequenceConfig:
        """The config of plain data (a ``sequence.toml``); ``campaign`` is read as a
        campaign config file is."""
        if not isinstance(data, dict):
            raise ConfigError(f"a sequence config must be a table, got {data!r}")
        campaign = data.get("campaign", campaign_preset("quick").to_dict())
        if not isinstance(campaign, dict):
            raise ConfigError(f"campaign: must be a table of config keys, got {campaign!r}")
        full = CampaignConfig.from_dict(campaign).to_dict()
        return from_plain(cls, {**data, "campaign": full})


@dataclass(frozen=True)
class SequenceResult:
    root: Path
    scores: np.ndarray
    """The accuracy matrix (T + 1, T) of test mIoU: row 0 the model before the first
    deployment, row i + 1 after deployment i; column j world j."""
    measures: TransferMeasures


def parse_sequence(data: dict, where: str = "sequence file") -> SequenceConfig:
    """A sequence from a sequence file's data: ``preset`` (the campaign preset of every
    deployment, default ``quick``), ``[set]`` (overrides of it, any config key, dotted or
    nested), ``[[deployments]]`` (``scene``, optional ``test_scene``), ``memory`` and
    ``buffer_size``."""
    from semial.campaign.config import merge_overrides

    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {data!r}")
    keys = ("preset", "set", "deployments", "memory", "buffer_size")
    unknown = sorted(set(data) - set(keys))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} in {where}; the keys that exist are: "
            f"{', '.join(keys)}"
        )
    preset = data.get("preset", "quick")
    if not isinstance(preset, str):
        raise ConfigError(f"{where}: preset must be a preset name, got {preset!r}")
    fixed = data.get("set", {})
    if not isinstance(fixed, dict):
        raise ConfigError(f"{where}: [set] must be a table of config keys")
    overrides: dict = {}
    for key, value in fixed.items():  # dotted keys as a sweep's [set] has them
        nested: dict = {key.split(".")[-1]: value}
        for part in reversed(key.split(".")[:-1]):
            nested = {part: nested}
        overrides = merge_overrides(overrides, nested)
    campaign = with_overrides(campaign_preset(preset), overrides)
    deployments = data.get("deployments")
    if not isinstance(deployments, list) or not deployments:
        raise ConfigError(f"{where}: name the worlds as [[deployments]] tables (scene = ...)")
    rest = {k: data[k] for k in ("memory", "buffer_size") if k in data}
    return from_plain(
        SequenceConfig, {"deployments": deployments, "campaign": campaign.to_dict(), **rest}
    )


def deployment_config(
    sequence: SequenceConfig,
    index: int,
    start: Path | None = None,
    replay: Path | None = None,
) -> CampaignConfig:
    """The campaign config of deployment ``index``: the sequence's campaign on its world,
    started from checkpoint ``start`` (the previous deployment's final model; None: the
    campaign's own pre-training), replaying buffer ``replay`` (None: nothing)."""
    d = sequence.deployments[index]
    overrides: dict = {"scene": d.scene, "evaluation": {"scene": d.test_scene or "none"}}
    if start is not None:
        overrides["pretrain"] = {"weights": str(start)}
    if sequence.memory != "none":
        overrides["retraining"] = {"keep_training_set": True}
        if replay is not None:
            overrides["retraining"]["replay"] = str(replay)
    return with_overrides(sequence.campaign, overrides)


def _remember(sequence: SequenceConfig, root: Path, index: int, folder: Path) -> Path:
    """The buffer after deployment ``index`` (``OUT/memory_NN.npz``, written once): the one
    before it, offered the deployment's last training set."""
    from semial.campaign.run_folder import RunFolder
    from semial.campaign.seeds import MEMORY_STREAM, seed_stream
    from semial.storage.arrays import read_arrays
    from semial.storage.buffers import load_buffer, save_buffer
    from semial.training import Sample

    path = root / f"memory_{index:02d}.npz"
    if path.is_file():
        return path
    memory = memory_for(sequence.memory, sequence.buffer_size)
    if index > 0:
        memory.buffer, memory.seen, memory.scores = load_buffer(
            root / f"memory_{index - 1:02d}.npz"
        )
    last = sequence.campaign.missions - 1
    kept = read_arrays(RunFolder.file_path(folder, "training", last, ".npz"))
    new = LabelledSet(
        Sample(*arrays) for arrays in zip(kept["rgb"], kept["labels"], kept["source"], strict=True)
    )
    scores = _uncertainty(folder, new) if memory.needs_scores else None
    memory.update(new, seed_stream(sequence.campaign.seed, MEMORY_STREAM, index), scores)
    save_buffer(path, memory.buffer, memory.scores, memory.seen)
    return path


def _folder(root: Path, index: int) -> Path:
    return root / f"deployment_{index:02d}"


def _missions_done(folder: Path) -> int:
    state = folder / "state.json"
    if not state.is_file():
        return 0
    return len(json.loads(state.read_text()).get("missions", []))


def _read_rows(root: Path) -> list[dict]:
    path = root / "transfer.json"
    return json.loads(path.read_text())["rows"] if path.is_file() else []


def stored_sequence(root: Path) -> SequenceConfig:
    """The config of the sequence folder ``root``; one an earlier semial wrote is refused
    with the command that upgrades it (:mod:`semial.campaign.upgrade`)."""
    data = load_toml(root / MARKER)
    if isinstance(data, dict) and isinstance(data.get("campaign"), dict):
        check_current(data["campaign"], root / MARKER, root)
    return SequenceConfig.from_dict(data)


def upgrade_sequence(root: Path) -> list[str]:
    """Bring a sequence folder an earlier semial wrote up to date in place: the campaign
    table of its ``sequence.toml`` and every deployment's run folder; returns what changed,
    one line each."""
    from semial.campaign.run_folder import RunFolder

    path = root / MARKER
    data = load_toml(path)
    campaign, changes = upgrade_config(data.get("campaign", {}))
    changes = [f"{MARKER}: campaign.{c}" for c in changes]
    if changes:
        SequenceConfig.from_dict({**data, "campaign": campaign})  # must read back
        write_toml_atomic(path, {**data, "campaign": campaign})
    for folder in sorted(root.glob("deployment_*")):
        if (folder / "config.toml").is_file():
            changes += [f"{folder.name}: {c}" for c in RunFolder.upgrade(folder)]
    return changes


def _write_rows(root: Path, rows: list[dict], worlds: list[str]) -> None:
    write_atomic(root / "transfer.json", json.dumps({"worlds": worlds, "rows": rows}, indent=1))


def _open(config: SequenceConfig | None, root: Path, resume: bool, force: bool) -> SequenceConfig:
    """Check the folder and the config before anything runs; returns the config to run."""
    marker = root / MARKER
    if resume:
        if not marker.is_file():
            raise ConfigError(f"{root} holds no sequence ({MARKER}); start it without --resume")
        stored = stored_sequence(root)
        if config is not None and _absolute(config).to_dict() != _absolute(stored).to_dict():
            raise ConfigError(
                f"the options differ from the sequence's {MARKER} in {root}; resume without "
                "changing them (or start a new sequence folder)"
            )
        return stored
    if config is None:
        raise ConfigError("a new sequence needs a config")
    if check_output_folder(root, marker=MARKER, kind="sequence folder", force=force):
        import os
        import shutil

        # Never under a sequence another process is running: refused while it holds it.
        aside = root.with_name(f".{root.name}.old")
        with FolderLock(root, kind="sequence folder"):
            shutil.rmtree(aside, ignore_errors=True)
            os.replace(root, aside)
        shutil.rmtree(aside)
    root.mkdir(parents=True, exist_ok=True)
    config = _absolute(config)
    write_toml_atomic(marker, config.to_dict())
    return config


def _absolute(config: SequenceConfig) -> SequenceConfig:
    """``config`` with its scene folders, recipe files and files as absolute paths (relative
    ones against the working folder; recipe names stay names), as a sequence folder keeps
    them: it then resumes and reports from any folder."""
    from dataclasses import replace

    from semial.campaign.config import absolute_paths
    from sim3d.recipes import absolute_spec

    deployments = tuple(
        replace(
            d,
            scene=absolute_spec(d.scene),
            test_scene=None if d.test_scene is None else absolute_spec(d.test_scene),
        )
        for d in config.deployments
    )
    return replace(config, deployments=deployments, campaign=absolute_paths(config.campaign))


def run_sequence(
    config: SequenceConfig | None,
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    device: str = "auto",
    progress: bool = True,
) -> SequenceResult:
    """Run (or resume: ``config`` None takes the stored one) the sequence into ``out``;
    returns its accuracy matrix and transfer measures (also in ``OUT/transfer.json``)."""
    from semial.campaign.campaign import pretrained_checkpoint, run_campaign
    from semial.campaign.run_folder import RunFolder
    from semial.campaign.world import held_out_images
    from semial.model.device import resolve_device
    from sim3d.recipes import check_scene

    root = Path(out)
    where = resolve_device(device)  # a missing GPU is refused before anything is written
    if resume and force:
        raise ConfigError("--resume and --force contradict each other; pass one")
    worlds = None
    if config is not None:  # every world is checked before any folder is touched
        worlds = [deployment_config(config, i) for i in range(len(config.deployments))]
        for spec in (s for c in worlds for s in (c.scene, c.evaluation.scene)):
            if spec is not None:
                check_scene(spec)
    sequence = _open(config, root, resume, force)  # on resume, equal to config or stored
    worlds = worlds or [deployment_config(sequence, i) for i in range(len(sequence.deployments))]
    names = [d.scene for d in sequence.deployments]
    with FolderLock(root, kind="sequence folder"):
        tests = [held_out_images(c) for c in worlds]
        rows = _read_rows(root)
        start: Path | None = None
        replay: Path | None = None
        replayed = 0  # images of the buffer replayed in deployment i
        for i in range(len(worlds)):
            folder = _folder(root, i)
            cfg = deployment_config(sequence, i, start, replay)
            if _missions_done(folder) < cfg.missions:
                exists = (folder / "config.toml").is_file()
                run_campaign(
                    None if exists else cfg,
                    folder,
                    resume=exists,
                    progress=progress,
                    device=device,
                )
            stored = RunFolder.stored_config(folder)  # threads and precision resolved
            if not rows:  # row 0: the model the first deployment started from
                first = pretrained_checkpoint(stored, where, progress)
                rows.append(_score_row(stored, first, tests, where, "pre-trained", None))
                _write_rows(root, rows, names)
            final = RunFolder.checkpoint_path(folder, cfg.missions - 1)
            remembered = None
            if sequence.memory != "none":
                remembered = _remember(sequence, root, i, folder)
            kept = _images_in(remembered)
            if len(rows) < i + 2:
                state = json.loads((folder / "state.json").read_text())
                row = _score_row(stored, final, tests, where, f"deployment {i}", state)
                row["replayed_images"] = replayed
                row["memory_images"] = kept
                row["memory_bytes"] = remembered.stat().st_size if remembered else 0
                rows.append(row)
                _write_rows(root, rows, names)
            start, replay, replayed = final, remembered, kept
    scores = np.array([r["miou"] for r in rows], dtype=np.float64)
    return SequenceResult(root, scores, transfer_measures(scores))


def _uncertainty(folder: Path, images: LabelledSet) -> np.ndarray:
    """Per image, the mean MC-dropout mutual information (nats) under the final model of the
    deployment in ``folder``, as the campaign predicts (its threads and precision)."""
    from semial.campaign.campaign import image_uncertainty
    from semial.campaign.run_folder import RunFolder
    from semial.mapping.threads import torch_threads
    from semial.model import load_checkpoint

    config = RunFolder.stored_config(folder)
    model = load_checkpoint(RunFolder.checkpoint_path(folder, config.missions - 1)).model
    with torch_threads(config.threads):
        return image_uncertainty(config, model, np.stack([s.rgb for s in images]))


def _images_in(buffer: Path | None) -> int:
    from semial.storage.buffers import load_buffer

    return 0 if buffer is None else len(load_buffer(buffer)[0])


def _score_row(
    config: CampaignConfig,
    checkpoint: Path,
    tests: list[tuple[np.ndarray, np.ndarray]],
    device,
    name: str,
    state: dict | None,
) -> dict:
    """One row of the accuracy matrix: the checkpoint's test scores on every world, with
    the human labels the deployment took (None for the pre-trained model)."""
    from semial.campaign.campaign import evaluate_images
    from semial.mapping.threads import torch_threads
    from semial.model import load_checkpoint

    model = load_checkpoint(checkpoint, device=device).model
    with torch_threads(config.threads):  # as the campaign scores: sums depend on threads
        scores = [evaluate_images(config, rgb, labels, model) for rgb, labels in tests]
    row: dict = {
        "model": name,
        "checkpoint": str(checkpoint),
        "miou": [s["miou"] for s in scores],
        "accuracy": [s["accuracy"] for s in scores],
    }
    if state is not None:
        last = state["missions"][-1]
        row["human_images"] = last["human_images"]
        row["human_pixels"] = last["human_pixels"]
        row["human_seconds"] = last["human_seconds"]
        # the deployment's own wall time (every session's), not deterministic
        row["wall_time_s"] = round(sum(m.get("wall_time_s", 0.0) for m in state["missions"]), 1)
    return row
