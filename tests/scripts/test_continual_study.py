"""Tests of scripts/continual_study.py: the pre-registered settings, the verdicts on
hand-made sequence folders, and a tiny study on the smoke worlds that resumes."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from tests.semial.continual.test_sequence_report import make_sequence

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("continual", ROOT / "scripts" / "continual_study.py")
study = importlib.util.module_from_spec(spec)
spec.loader.exec_module(study)


def test_the_settings_are_the_pre_registered_ones():
    assert study.MEMORIES == ("none", "full", "reservoir") and study.BUFFER_SIZE == 48
    assert study.SEEDS == (0, 1, 2) and study.NOISE_MULTIPLE == 2.0
    order = study.plan()
    assert order[:3] == [("none", 0), ("full", 0), ("reservoir", 0)] and len(order) == 9


def test_the_verdicts_follow_the_rules(tmp_path):
    # none forgets world 0 (0.6 -> 0.4); full keeps it (0.6 -> 0.58); the reservoir half
    folders = []
    for seed in (0, 1):
        for memory, final in (("none", 0.40), ("full", 0.58), ("reservoir", 0.50)):
            scores = [[0.2, 0.1], [0.6, 0.2], [final + 0.01 * seed, 0.7]]
            folders.append(make_sequence(tmp_path / f"{memory}-{seed}", seed, scores, memory))
    lines = study.verdicts(folders)
    assert lines[1].startswith("1. forgetting measured: yes (BWT of none -0.195 ± 0.007")
    assert lines[2].startswith("2. full replay reduces forgetting: yes (BWT gain +0.180")
    assert lines[3].startswith("3. the reservoir keeps full replay's benefit: yes (BWT gain +0.100")
    assert lines[4].startswith("4. full costs the new world: no (diagonal +0.000")
    # without the none runs there is nothing to compare against
    assert study.verdicts(folders[1:3])[1] == "No finished `none` sequence: no verdict yet."


@pytest.mark.slow
def test_a_tiny_study_runs_every_sequence_and_resumes(tmp_path):
    sequence = tmp_path / "smoke.toml"
    sequence.write_text(
        'preset = "smoke"\n[set]\nmissions = 1\n'
        '[[deployments]]\nscene = "smoke"\n[[deployments]]\nscene = "smoke-source"\n'
    )
    argv = [sys.executable, str(ROOT / "scripts" / "continual_study.py"), "--out"]
    argv += [str(tmp_path / "out"), "--sequence", str(sequence), "--seeds", "0"]
    argv += ["--memories", "none", "reservoir"]
    first = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert first.returncode == 0, first.stderr[-3000:]
    assert first.stdout.count("ACC ") == 2
    report = (tmp_path / "out" / "report" / "transfer_report.md").read_text()
    assert "memory none" in report and "memory reservoir 48" in report
    verdicts = (tmp_path / "out" / "report" / "verdicts.md").read_text()
    assert "1. forgetting measured" in verdicts and "2. full replay: not run yet" in verdicts
    again = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert again.returncode == 0 and again.stdout == first.stdout  # read back, not re-run
