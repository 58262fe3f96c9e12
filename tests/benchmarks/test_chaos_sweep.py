"""Tests of benchmarks/chaos_sweep.py's progress, kept between runs of the script: the
counts and the seeded draws come back as they were, and a work folder of other settings
is refused in one line before anything runs."""

import argparse
import importlib.util
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("chaos_sweep", ROOT / "benchmarks" / "chaos_sweep.py")
chaos_sweep = importlib.util.module_from_spec(spec)
spec.loader.exec_module(chaos_sweep)


def make_chaos(tmp_path: Path):
    args = argparse.Namespace(work=tmp_path, trials=2, missions=1, seed=3, kills=5, node_kills=0)
    return chaos_sweep.Chaos(args, {}, tmp_path / "reference", 42.0)


def test_progress_comes_back_with_its_counts_and_the_next_draws(tmp_path):
    chaos = make_chaos(tmp_path)
    chaos.rng.random()  # draws made in the rounds so far
    chaos.kills = Counter({("driver", "training"): 2, ("worker", "flying"): 1, ("node", "x"): 1})
    chaos.lost, chaos.differing, chaos.trials_checked, chaos.strays = 0, 1, 16, 0
    chaos.left, chaos.problems = ["round_01/a/.b.tmp"], ["something"]
    chaos.rounds, chaos.node_rounds = 2, 1
    run = {
        "setup": {"trials": 2, "missions": 1, "seed": 3},
        "same": True,
        "window_s": 42.0,
        "sessions": ["/tmp/ray/session_x"],
    }
    progress = tmp_path / chaos_sweep.PROGRESS
    chaos_sweep.save_progress(progress, run, chaos)
    kept = json.loads(progress.read_text())
    assert {key: kept[key] for key in run} == run

    again = make_chaos(tmp_path)
    again.restore(kept["chaos"])
    assert again.kills == chaos.kills and again.total() == 3 and again.node_kills() == 1
    assert (again.rounds, again.node_rounds) == (2, 1)
    assert (again.differing, again.trials_checked) == (1, 16)
    assert again.left == chaos.left and again.problems == chaos.problems
    assert [again.rng.random() for _ in range(3)] == [chaos.rng.random() for _ in range(3)]


def test_a_work_folder_of_other_settings_is_refused_in_one_line(tmp_path):
    chaos = make_chaos(tmp_path)
    run = {
        "setup": {"trials": 2, "missions": 1, "seed": 3},
        "same": True,
        "window_s": 42.0,
        "sessions": [],
    }
    chaos_sweep.save_progress(tmp_path / chaos_sweep.PROGRESS, run, chaos)
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "chaos_sweep.py"),
            "--work",
            str(tmp_path),
            "--trials",
            "4",
            "--missions",
            "1",
            "--seed",
            "3",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"{tmp_path} holds a chaos run of {{'trials': 2, 'missions': 1, 'seed': 3}}, not "
        "{'trials': 4, 'missions': 1, 'seed': 3}: rerun with those settings to go on, "
        "or give another --work"
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == [chaos_sweep.PROGRESS]


def test_a_round_cut_short_goes_with_the_ray_instance_its_driver_left(tmp_path, monkeypatch):
    # The script stopped mid-round: its driver's Ray session folder is ended as the next
    # driver of that folder would end it, then the round's folder goes; a rerun starts it anew.
    from semial.sweep.runner import SESSION_FILE

    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "raytmp"))
    session = tmp_path / "raytmp" / "ray" / "session_2026-12-24_07-00-00_000001_4242"
    (session / "logs").mkdir(parents=True)
    other = session.with_name("session_2026-12-24_07-00-01_000002_4243")  # someone else's
    other.mkdir()
    cut = tmp_path / "round_03"
    (cut / "frontier-seed0").mkdir(parents=True)
    (cut / SESSION_FILE).write_text(str(session))
    chaos_sweep.drop_cut_round(cut)
    assert not cut.exists() and not session.exists() and other.exists()
    chaos_sweep.drop_cut_round(cut)  # nothing there: nothing happens
