"""Plug-ins from outside the package (docs/how-to/extend.md, issue 46): the example package
``tests/plugins/semial-lab`` (a planner, a strategy and a memory, one file each) is
installed with pip into a folder of its own, and with only that folder on PYTHONPATH
semial finds them by their entry points everywhere a name is resolved: the listing, a smoke
campaign killed after its first mission and resumed, the report, a two-trial sweep on Ray,
and a deployment sequence's memory."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

PLUGIN = Path(__file__).resolve().parent / "plugins" / "semial-lab"


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """The environment of a process that has the plug-in package installed."""
    work = tmp_path_factory.mktemp("plugin")
    source = work / "source"
    shutil.copytree(PLUGIN, source)  # pip builds in the source folder: keep the repo clean
    site = work / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index"]
        + ["--no-build-isolation", "--target", str(site), str(source)],
        check=True,
    )
    assert (site / "semial_lab-0.1.0.dist-info" / "entry_points.txt").is_file()
    return dict(os.environ, PYTHONPATH=str(site), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")


def semial(env, *args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "semial", *map(str, args)],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
    )


def test_the_listings_name_the_installed_plug_ins(env):
    planners = semial(env, "list", "planners")
    assert planners.returncode == 0, planners.stderr
    assert "random_waypoints   Random waypoints over the whole area" in planners.stdout
    strategies = semial(env, "list", "strategies").stdout
    assert "random_pixels  sparse human labels at random pixels" in strategies
    memories = semial(env, "list", "memories").stdout
    assert "newest     the newest buffer_size images" in memories


def test_a_campaign_of_plug_ins_resumes_and_reports(env, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "semial", "campaign", "--preset", "smoke", "--planner"]
    cmd += ["random_waypoints", "--strategy", "random_pixels", "--threads", "1", "--quiet"]
    cmd += ["--out", str(out)]
    first = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    state = out / "state.json"
    deadline = time.time() + 600
    while not (state.is_file() and len(json.loads(state.read_text())["missions"]) == 1):
        assert first.poll() is None, first.stderr.read()
        assert time.time() < deadline, "the first mission never finished"
        time.sleep(0.05)
    first.send_signal(signal.SIGKILL)  # a fresh process must find the plug-ins again
    first.wait()
    resumed = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[1].startswith("0,random_waypoints,random_pixels,0,")
    human_pixels = [int(r.split(",")[5]) for r in rows[1:]]
    assert 0 < human_pixels[0] < human_pixels[1]  # the random human pixels were labelled

    # the report runs in another folder, as a reader of a copied run folder would
    report = semial(env, "report", out, "--out", tmp_path / "report", cwd=tmp_path)
    assert report.returncode == 0, report.stderr
    assert "random_waypoints / random_pixels" in (tmp_path / "report" / "report.md").read_text()


def test_a_sweep_of_plug_ins_runs_its_trials_on_ray(env, tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        'preset = "smoke"\ncpus_per_trial = 1\n[set]\nmissions = 1\n'
        '[grid]\nplanner = ["random_waypoints"]\n"labelling.strategy" = ["random_pixels"]\n'
        "seed = [0, 1]\n"
    )
    result = semial(env, "sweep", spec, "--out", tmp_path / "sweep")
    assert result.returncode == 0, result.stderr
    trials = sorted(p.parent.name for p in (tmp_path / "sweep").glob("*/metrics.csv"))
    assert len(trials) == 2, trials
    for trial in trials:
        row = (tmp_path / "sweep" / trial / "metrics.csv").read_text().splitlines()[1]
        assert row.split(",")[1:3] == ["random_waypoints", "random_pixels"]


def test_a_memory_plug_in_is_a_sequence_setting(env):
    code = """
import numpy as np
from semial.continual.memory import memory_for
from semial.continual.sequence import SequenceConfig
from semial.training import LabelledSet, Sample

config = SequenceConfig.from_dict({"memory": "newest", "buffer_size": 2,
    "deployments": [{"scene": "default"}]})
memory = memory_for(config.memory, config.buffer_size)
images = [Sample(np.full((2, 2, 3), i, np.uint8), np.zeros((2, 2), np.uint8),
                 np.ones((2, 2), np.uint8)) for i in range(3)]
memory.update(LabelledSet(images), np.random.default_rng(0))
print(type(memory).__module__, [int(s.rgb[0, 0, 0]) for s in memory.buffer], memory.seen)
"""
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["semial_lab.newest", "[1,", "2]", "3"]
