"""Folders an earlier semial wrote: refused with the command that upgrades them, upgraded
once in place, and then read as the configs they ran with."""

from dataclasses import replace

import pytest

from semial.campaign import CampaignConfig, RunFolder, RunFolderError, campaign_preset
from semial.campaign.config import with_overrides
from semial.campaign.upgrade import check_current, upgrade_config
from semial.config_io import ConfigError, load_toml, write_toml_atomic


def old_config() -> tuple[dict, CampaignConfig]:
    """The study preset as a config.toml of before the retraining section, the device key
    and labelling.self_pseudo; and the config that run had."""
    study = campaign_preset("study")
    then = replace(
        study,
        retraining=replace(study.retraining, validate_every_passes=0.0, budget_passes=0.0),
        labelling=replace(study.labelling, self_pseudo="sparse"),
    )
    flat = then.to_dict()
    section = flat.pop("retraining")
    flat.update(
        retrain=section["start"],
        retrain_steps=section["steps"],
        retrain_schedule=section["schedule"],
        validate_every=section["validate_every"],
        patience=section["patience"],
        class_weighting=section["class_weighting"],
        retrain_frozen_blocks=section["frozen_blocks"],
        device="cuda",
    )
    moved = {
        "start", "steps", "schedule", "validate_every", "patience", "class_weighting",
        "frozen_blocks",
    }  # fmt: skip
    flat["retraining"] = {k: v for k, v in section.items() if k not in moved}
    del flat["labelling"]["self_pseudo"]
    return flat, then


def test_an_old_config_is_upgraded_to_what_it_ran_with():
    flat, then = old_config()
    data, changes = upgrade_config(flat)
    assert CampaignConfig.from_dict(data) == then
    assert "device = 'cuda' dropped (the session's choice now)" in changes
    assert 'labelling.self_pseudo = "sparse" (what self drew then)' in changes
    assert "retrain_steps -> retraining.steps" in changes and len(changes) == 9
    assert upgrade_config(data) == (data, [])  # once is enough
    flat["retraining"]["steps"] = 10
    with pytest.raises(ConfigError, match="retrain_steps: given also as retraining.steps"):
        upgrade_config(flat)


def test_an_old_run_folder_is_refused_until_upgraded(tmp_path):
    flat, then = old_config()
    run = tmp_path / "run"
    run.mkdir()
    write_toml_atomic(run / "config.toml", flat)
    with pytest.raises(RunFolderError, match=f"run `semial upgrade {run}` once"):
        RunFolder.stored_config(run)
    changes = RunFolder.upgrade(run)
    assert len(changes) == 9 and RunFolder.stored_config(run) == then
    assert RunFolder.upgrade(run) == []  # a current folder is left as it is
    assert "self_pseudo" in load_toml(run / "config.toml")["labelling"]


def test_a_current_config_passes_and_old_override_names_are_refused(tmp_path):
    check_current(campaign_preset("smoke").to_dict(), tmp_path / "config.toml", tmp_path)
    study = campaign_preset("study")
    with pytest.raises(ConfigError, match="retrain_steps: an earlier semial's name; it is "):
        with_overrides(study, {"retrain_steps": 1000})
    with pytest.raises(ConfigError, match="device: where a run goes is not a config key"):
        with_overrides(study, {"device": "cpu"})


def test_semial_upgrade_takes_a_sweep_folder_and_says_what_changed(tmp_path):
    from tests.semial.cli.runner import semial_cli

    flat, then = old_config()
    sweep = tmp_path / "sweep"
    for trial in ("a", "b"):
        (sweep / trial).mkdir(parents=True)
        write_toml_atomic(sweep / trial / "config.toml", flat)
    (sweep / "sweep.toml").write_text('preset = "study"\n')
    result = semial_cli("upgrade", sweep)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0] == f"{sweep}: a sweep of 2 trials"
    assert lines[1] == f"{sweep / 'a'}: upgraded" and "  retrain_steps -> retraining.steps" in lines
    assert RunFolder.stored_config(sweep / "b") == then
    again = semial_cli("upgrade", sweep / "a").output.strip()
    assert again == f"{sweep / 'a'}: current, left as it is"
