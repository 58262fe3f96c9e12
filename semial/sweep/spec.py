"""Sweep specs: a small TOML file that names a grid of campaigns.

::

    preset = "quick"                 # the base campaign preset
    device = "auto"                  # where the trials run (auto, cpu, cuda, cuda:N)
    cpus_per_trial = 1               # CPUs (= torch threads) each trial declares and uses
    gpus_per_trial = 0.0             # GPUs each trial declares (fractions share one GPU)

    [set]                            # fixed overrides of every trial (any config key)
    missions = 4
    mission.budget_s = 300

    [grid]                           # every combination of these values is one trial
    planner = ["coverage", "frontier"]
    "labelling.strategy" = ["full", "semi"]
    seed = [0, 1, 2]

    [[variants]]                     # optional: named override sets, crossed with the grid
    name = "lawnmower"
    planner = "coverage"

Grid keys are config keys as ``--set`` spells them. A trial is named by its values in grid
order (variant name first), e.g. ``coverage-full-seed0``, and is one ordinary run folder
``OUT/<name>``. Trials run in the order of the grid's combinations, each with every
variant, so that a sweep cut short has all variants at its first seeds.

Everything is checked when the spec is read: a missing preset, unknown spec keys, empty
grids, a key both fixed and on the grid (the grid would win silently), variant names that
could not name a folder, every trial's whole config and that its scenes exist (an unknown
planner or scene folder is refused here, before Ray starts or any folder is touched).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from semial.campaign.config import (
    CampaignConfig,
    absolute_paths,
    campaign_preset,
    merge_overrides,
    with_overrides,
)
from semial.config_io import ConfigError, flatten, load_toml
from semial.model.device import DEVICE_CHOICES, is_device_spec

__all__ = ["SweepSpec", "Trial", "load_spec", "parse_spec"]

_TOP_KEYS = ("preset", "device", "cpus_per_trial", "gpus_per_trial", "set", "grid", "variants")


@dataclass(frozen=True)
class Trial:
    """One campaign of a sweep: its folder name and its whole config."""

    name: str
    config: CampaignConfig


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep: the trials and what each declares it needs."""

    trials: tuple[Trial, ...]
    cpus_per_trial: int
    gpus_per_trial: float
    device: str
    """Where every trial runs (``semial sweep --device`` sets it); not part of the trials'
    configs, so a sweep may move to another machine and resume."""
    data: dict
    """The spec as read (plain data), saved beside the trials as ``sweep.toml``."""


def _nested(key: str, value: Any) -> dict:
    """'mission.budget_s', 300 -> {'mission': {'budget_s': 300}}."""
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(f"sweep grid key {key!r} is not a config key like mission.budget_s")
    out: dict = {parts[-1]: value}
    for part in reversed(parts[:-1]):
        out = {part: out}
    return out


def _label(key: str, value: Any) -> str:
    """The piece of a trial name for one grid value: strings as they are, other values
    after the key's last part (seed0, budget_s600)."""
    text = value if isinstance(value, str) else f"{key.split('.')[-1]}{value}"
    # Never a path piece: no separators, no leading dot (no hidden folder, no "..").
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(text)).lstrip("._").rstrip("_") or "x"


_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""A variant name: it becomes part of a folder name."""


def parse_spec(data: dict, where: str = "sweep spec") -> SweepSpec:
    """Check a spec (plain data, e.g. from TOML) and expand it into trials."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a table, got {data!r}")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(unknown)} in {where}; the keys that exist are: "
            f"{', '.join(_TOP_KEYS)}"
        )
    if "preset" not in data:
        raise ConfigError(
            f'{where} names no preset; start it with e.g. preset = "quick" (the campaign '
            "preset every trial starts from)"
        )
    preset = data["preset"]
    if not isinstance(preset, str):
        raise ConfigError(f"{where}: preset must be a preset name, got {preset!r}")
    base = campaign_preset(preset)
    cpus = data.get("cpus_per_trial", 1)
    gpus = data.get("gpus_per_trial", 0.0)
    if isinstance(cpus, bool) or not isinstance(cpus, int) or cpus < 1:
        raise ConfigError(f"{where}: cpus_per_trial must be an integer >= 1, got {cpus!r}")
    if isinstance(gpus, bool) or not isinstance(gpus, int | float) or not 0 <= gpus <= 64:
        raise ConfigError(f"{where}: gpus_per_trial must be a number >= 0, got {gpus!r}")
    device = data.get("device", "auto")
    if not isinstance(device, str) or not is_device_spec(device):
        raise ConfigError(f"{where}: device: choose {DEVICE_CHOICES}, got {device!r}")
    fixed = data.get("set", {})
    grid = data.get("grid", {})
    variants = data.get("variants", [{}])
    if not isinstance(fixed, dict) or not isinstance(grid, dict):
        raise ConfigError(f"{where}: [set] and [grid] must be tables")
    if not isinstance(variants, list) or not variants:
        raise ConfigError(f"{where}: [[variants]] must be a non-empty list of tables")
    axes = []
    for key, values in flatten(grid).items():
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"{where}: grid.{key} must be a non-empty list of values, got {values!r}"
            )
        axes.append([(key, v) for v in values])
    if "threads" in flatten(fixed) or "threads" in flatten(grid):
        raise ConfigError(f"{where}: set cpus_per_trial instead of threads (they are the same)")
    _refuse_overlap(where, "[set]", fixed, grid)

    for variant in variants:
        if not isinstance(variant, dict):
            raise ConfigError(f"{where}: each [[variants]] entry must be a table")
        name = variant.get("name")
        if len(variants) > 1 and not isinstance(name, str):
            raise ConfigError(f"{where}: with several [[variants]], each needs a name")
        if "name" in variant and not (isinstance(name, str) and _NAME.fullmatch(name)):
            raise ConfigError(
                f"{where}: variant name {name!r} must be letters, digits, '.', '_' or '-', "
                "starting with a letter or digit (it names the trials' folders)"
            )
        _refuse_overlap(where, f"variant {name or ''}".strip(), variant, grid)
    # Grid combinations outer, variants inner: a sweep cut short has every variant at its
    # first seeds rather than some variants at every seed.
    trials: list[Trial] = []
    names: set[str] = set()
    for combo in itertools.product(*axes):
        for variant in variants:
            variant = dict(variant)
            vname = variant.pop("name", None)
            overrides = merge_overrides(fixed, variant)
            for key, value in combo:
                overrides = merge_overrides(overrides, _nested(key, value))
            overrides = merge_overrides(overrides, {"threads": cpus})
            parts = ([_label("variant", vname)] if vname else []) + [_label(k, v) for k, v in combo]
            name = "-".join(parts) or "trial"
            try:
                # Absolute paths: trials may run in other working folders (Ray workers) or
                # on other machines (with shared storage).
                config = absolute_paths(with_overrides(base, overrides))
            except ConfigError as err:
                raise ConfigError(f"{where}, trial {name}: {err}") from None
            _check_scenes(f"{where}, trial {name}", config)
            if name in names:
                raise ConfigError(f"{where}: two trials are both named {name!r}; rename a variant")
            names.add(name)
            trials.append(Trial(name, config))
    return SweepSpec(tuple(trials), cpus, float(gpus), device, data)


def _refuse_overlap(where: str, table: str, fixed: dict, grid: dict) -> None:
    """A key set in ``table`` and also a grid axis would be silently overridden: refuse."""
    both = sorted((set(flatten(fixed)) - {"name"}) & set(flatten(grid)))
    if both:
        raise ConfigError(
            f"{where}: {', '.join(both)} is set both in {table} and in [grid], and the grid "
            "would win; keep it in one place"
        )


def _check_scenes(where: str, config: CampaignConfig) -> None:
    """Every scene a trial names exists (a folder or recipe) and has the flown scene's
    classes, checked before Ray starts."""
    from semial.campaign.config import check_classes
    from sim3d.errors import UserError
    from sim3d.recipes import check_scene

    for key, spec in (
        ("scene", config.scene),
        ("pretrain.scene", config.pretrain.scene),
        ("evaluation.scene", config.evaluation.scene),
    ):
        if spec is not None:
            try:
                check_scene(spec)
            except UserError as err:
                raise ConfigError(f"{where}: {key}: {err}") from None
    try:
        check_classes(config)  # a model and test scene of the flown scene's classes
    except UserError as err:
        raise ConfigError(f"{where}: {err}") from None


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check the sweep spec TOML file at ``path``."""
    return parse_spec(load_toml(path), f"sweep spec {path}")
