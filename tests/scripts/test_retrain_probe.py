"""Tests of scripts/retrain_probe.py on a smoke campaign: the run's own budget reproduces
the run's mIoU; another budget is tried as asked; a semi run is refused."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from semial.campaign import campaign_preset, run_campaign, with_overrides

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = str(ROOT / "scripts" / "retrain_probe.py")
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    config = with_overrides(
        campaign_preset("smoke"),
        {"planner": "coverage", "missions": 1, "threads": 1, "labelling": {"strategy": "full"}},
    )
    out = tmp_path_factory.mktemp("runs") / "full"
    run_campaign(config, out, progress=False)
    return out, config


def test_the_runs_budget_reproduces_its_miou_and_others_are_tried(full_run, tmp_path):
    run, config = full_run
    out = tmp_path / "probe.jsonl"
    budgets = [str(config.retraining.steps), "10"]
    cmd = [sys.executable, SCRIPT, str(run), "0", *budgets, "--out", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, env=ENV, timeout=600)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    state = json.loads((run / "state.json").read_text())["missions"][0]
    assert [r["budget"] for r in rows] == [config.retraining.steps, 10]
    assert rows[0]["miou"] == pytest.approx(state["miou"], abs=1e-4)
    assert rows[0]["steps"] == state["train_steps"]
    assert rows[0]["images"] == state["train_images"] > 0
    assert rows[1]["steps"] <= 10 and 0 <= rows[1]["miou"] <= 1


def test_a_semi_run_is_refused(full_run, tmp_path):
    run, _ = full_run
    semi = tmp_path / "semi"
    semi.mkdir()
    text = (run / "config.toml").read_text().replace('strategy = "full"', 'strategy = "semi"')
    (semi / "config.toml").write_text(text)
    result = subprocess.run(
        [sys.executable, SCRIPT, str(semi), "0", "10"], capture_output=True, text=True, env=ENV
    )
    assert result.returncode != 0 and "a full-strategy run is needed" in result.stderr


def test_other_training_seeds_and_pooled_runs(full_run, tmp_path):
    run, config = full_run
    other = tmp_path / "frontier"
    run_campaign(with_overrides(config, {"planner": "frontier"}), other, progress=False)
    out = tmp_path / "probe.jsonl"
    cmd = [sys.executable, SCRIPT, str(run), "0", "10", "--out", str(out)]
    seeds = ["--train-seed", "1", "--train-seed", "2"]
    subprocess.run([*cmd, *seeds], check=True, capture_output=True, env=ENV, timeout=600)
    subprocess.run([*cmd, "--pool", str(other)], check=True, capture_output=True, env=ENV)
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    own = json.loads((run / "state.json").read_text())["missions"][0]["train_images"]
    theirs = json.loads((other / "state.json").read_text())["missions"][0]["train_images"]
    assert [(r["train_seed"], r["images"], r["pooled"]) for r in rows] == [
        (1, own, []),
        (2, own, []),
        (config.seed * 1000, own + theirs, ["frontier"]),
    ]


def test_a_run_of_another_world_is_not_pooled(full_run, tmp_path):
    run, _ = full_run
    other = tmp_path / "seed7"
    other.mkdir()
    text = (run / "config.toml").read_text().replace("seed = 0", "seed = 7")
    assert text != (run / "config.toml").read_text()
    (other / "config.toml").write_text(text)
    result = subprocess.run(
        [sys.executable, SCRIPT, str(run), "0", "10", "--pool", str(other)],
        capture_output=True,
        text=True,
        env=ENV,
    )
    assert result.returncode != 0 and "another world" in result.stderr
