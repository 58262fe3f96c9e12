"""End-to-end campaign tests on the smoke preset (a tiny scene, model and budget)."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from semial.campaign import RunFolderError, campaign_preset, run_campaign, with_overrides
from semial.config_io import ConfigError

PLANNER = "frontier"


def smoke(**overrides):
    return with_overrides(campaign_preset("smoke"), {"planner": PLANNER, **overrides})


def read_rows(run):
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    # One torch thread here and in the subprocesses below: float sums depend on the thread
    # count, and the resume test compares this run with a killed-and-resumed one.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("runs") / "smoke"
    result = run_campaign(smoke(), out, progress=False)
    yield out, result
    torch.set_num_threads(threads)


def test_smoke_campaign_writes_two_plausible_rows(smoke_run):
    out, result = smoke_run
    rows = read_rows(out)
    assert [int(r["mission"]) for r in rows] == [0, 1]
    budget = campaign_preset("smoke").mission.budget_s
    for r in rows:
        assert 0.0 <= float(r["miou"]) <= 1.0
        assert 0.0 <= float(r["accuracy"]) <= 1.0
        assert 0.0 <= float(r["ece"]) <= 1.0
        assert 0 < float(r["flight_time_s"]) <= budget
        assert int(r["human_images"]) > 0 and int(r["human_pixels"]) > 0
        assert r["planner"] == PLANNER and r["strategy"] == "semi"
    # Label cost only grows; sparse labels stay sparse (alpha pixels per image at most).
    assert int(rows[1]["human_images"]) > int(rows[0]["human_images"])
    alpha = campaign_preset("smoke").labelling.human_alpha
    assert int(rows[1]["human_pixels"]) <= alpha * int(rows[1]["human_images"])
    for name in (
        "config.toml",
        "state.json",
        "checkpoints/mission_01.pt",
        "maps/mission_01.npz",
        "paths/mission_01.npz",
        "labels/mission_01.npz",
    ):
        assert (out / name).is_file(), name
    assert len(list((out / "frames" / "mission_00").glob("*.npz"))) >= 2


def test_existing_run_is_not_overwritten_without_force(smoke_run):
    out, _ = smoke_run
    before = (out / "metrics.csv").read_text()
    with pytest.raises(RunFolderError, match="--resume .* --force"):
        run_campaign(smoke(), out, progress=False)
    assert (out / "metrics.csv").read_text() == before


def test_resume_after_sigkill_gives_the_same_metrics(smoke_run, tmp_path):
    out_ref, _ = smoke_run
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "semial",
        "campaign",
        "--preset",
        "smoke",
        "--planner",
        PLANNER,
        "--out",
        str(out),
        "--quiet",
    ]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 600
    state = out / "state.json"
    # Kill in the middle of the second mission, once its first frames are on disk.
    while time.time() < deadline:
        done = json.loads(state.read_text())["missions"] if state.is_file() else []
        if len(done) == 1 and any((out / "frames" / "mission_01").glob("*.npz")):
            break
        if proc.poll() is not None:
            pytest.fail(f"the run ended before it could be killed: {proc.stderr.read()}")
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(read_rows(out)) == 1  # the finished mission survived the kill

    subprocess.run([*cmd, "--resume"], env=env, check=True, capture_output=True)
    ref, got = read_rows(out_ref), read_rows(out)
    assert len(got) == 2
    for a, b in zip(ref, got, strict=True):
        for key in (
            "human_images",
            "human_pixels",
            "pseudo_pixels",
            "miou",
            "accuracy",
            "ece",
            "flight_time_s",
        ):
            assert a[key] == b[key], key


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"planner": "zigzag"}, "unknown planner 'zigzag'"),
        ({"labelling": {"strategy": "lazy"}}, "unknown strategy 'lazy'"),
        ({"mission": {"budget_s": 0}}, "budget_s must be positive"),
        ({"mission": {"budgett_s": 10}}, r"unknown key\(s\) budgett_s .* budget_s"),
    ],
)
def test_bad_configs_are_refused_and_lose_nothing(smoke_run, overrides, match):
    out, _ = smoke_run
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with pytest.raises(ConfigError, match=match):
        run_campaign(with_overrides(campaign_preset("smoke"), overrides), out, force=True)
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_missing_scene_folder_is_a_clear_error(tmp_path):
    from sim3d.scene import SceneError

    with pytest.raises(SceneError, match="no scene recipe"):
        run_campaign(smoke(scene=str(tmp_path / "nowhere")), tmp_path / "run", progress=False)


def test_viz_exports_the_run_and_streams_a_mission(smoke_run, tmp_path):
    import numpy as np

    from semial.campaign.mission import MissionLog
    from semial.mapping import load_map
    from semial.viz import LiveMission, export_run_html
    from tests.fixtures import decode_commands

    out, _ = smoke_run
    html = export_run_html(out, tmp_path / "run.html")
    assert 1e5 < html.stat().st_size < 20e6
    paths = {path for _, path in decode_commands(html.read_text())}
    assert {"/sim3d/missions/mission_00", "/sim3d/missions/mission_01", "/sim3d/map"} <= paths

    live = LiveMission(smoke(), update_map_every=1)
    try:
        assert live.url.startswith("http://127.0.0.1:")
        with np.load(out / "paths" / "mission_00.npz") as data:
            log = MissionLog(waypoints=list(data["waypoints"]), path=[data["path"]])
        live.on_waypoint(0, log, load_map(out / "maps" / "mission_00.npz"))
        paths = {path for _, path in decode_commands(live.viewer.static_html())}
        assert {"/sim3d/missions/00", "/sim3d/camera", "/sim3d/map"} <= paths
    finally:
        live.viewer.close()
