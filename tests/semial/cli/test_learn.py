"""``semial pretrain``, ``report`` and ``viz`` on tiny inputs: what they write, and bad
input as one line with exit code 2 before any work. (``campaign`` is run end to end in
tests/semial/campaign/test_campaign.py and fuzzed in test_campaign_fuzz.py.)"""

import shutil

import numpy as np
import pytest

from semial.campaign import RunFolder, campaign_preset, with_overrides
from semial.model import load_checkpoint
from sim3d.scene import Scene
from tests.fixtures import decode_commands, make_scene
from tests.semial.cli.runner import assert_user_error, semial_cli


# --- pretrain -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A 60 x 60 m scene folder to pre-train on (validation poses in its eastern 15 m)."""
    return make_scene(h=120, w=120, gsd=0.5).save(tmp_path_factory.mktemp("source") / "scene")


TINY = ("--image-size", 32, "--crop-size", 16, "--num-train", 4, "--epochs", 1, "--gap-images", 2)


def test_pretrain_writes_a_checkpoint_and_measures_the_gap(source, tmp_path):
    out = tmp_path / "model.pt"
    result = semial_cli("pretrain", "--out", out, "--scene", source, *TINY)
    assert result.exit_code == 0, result.output
    # (the training bar, transient, leaves an empty line in a pipe)
    wrote, gap = [line for line in result.stdout.splitlines() if line]
    assert wrote.startswith(f"wrote {out}: 1 epochs, val mIoU ")
    assert gap.startswith("domain gap: mIoU ") and gap.endswith(
        "target-style images of the same layout"
    )
    ckpt = load_checkpoint(out)
    report, settings = ckpt.metadata["pretrain"], ckpt.metadata["settings"]
    assert (report["num_train"], report["image_size"], report["crop_size"]) == (4, 32, 16)
    assert report["epochs_run"] == 1 and f"{report['best_val_miou']:.3f}" in wrote
    assert settings["scene_hash"] == Scene.load(source).content_hash()
    assert settings["pretrain"]["num_val"] == 16  # unset options take PretrainConfig's defaults
    assert tuple(ckpt.class_names) == tuple(Scene.load(source).classes.names)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pt"]

    before = out.read_bytes()
    assert_user_error(
        semial_cli("pretrain", "--out", out, "--scene", source, *TINY),
        "model.pt exists; pass --force",
    )
    assert out.read_bytes() == before


def test_pretrain_refuses_bad_input_before_training(source, tmp_path):
    out = tmp_path / "model.pt"
    cases = [
        (("--preset", "gpu"), "unknown model preset 'gpu'; choose cpu, paper"),
        (("--epochs", 0), "pretrain.epochs: input should be greater than or equal to 1, got 0"),
        (("--crop-size", 8), "pretrain.crop_size: input should be greater than or equal to 16"),
        (("--scene", "nowhere"), "no scene recipe 'nowhere'"),
        (("--scene", tmp_path), "is a folder but not a scene folder"),
    ]

    for options, message in cases:
        assert_user_error(
            semial_cli("pretrain", "--out", out, "--scene", source, *TINY, *options), message
        )
    assert_user_error(
        semial_cli("pretrain", "--out", tmp_path / "model.ckpt", *TINY), "should end in .pt"
    )
    assert list(tmp_path.iterdir()) == []


def test_pretrain_on_a_scene_too_small_for_its_validation_strip(tmp_path):
    small = make_scene(h=80, w=80, gsd=0.5).save(tmp_path / "small")  # 40 m: a 10 m strip
    result = semial_cli("pretrain", "--out", tmp_path / "model.pt", "--scene", small, *TINY)
    assert result.exit_code == 2 and "Traceback" not in result.output
    last = result.stderr.strip().splitlines()[-1]  # after the note that pre-training starts
    assert last == (
        "error: scene 'tiny-test' of 10 x 40 m is too small for random poses 5 m inside its "
        "edges; use a larger scene"
    )
    assert not (tmp_path / "model.pt").exists()


# --- report and viz -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A smoke-config run folder with one committed mission and its flown path."""
    root = tmp_path_factory.mktemp("runs") / "run"
    run = RunFolder.open(
        root, with_overrides(campaign_preset("smoke"), {"threads": 1}), False, False
    )
    path = np.array([[10.0, 10.0, 25.0], [40.0, 10.0, 25.0], [40.0, 40.0, 25.0]])
    run.save_arrays("paths", 0, path=path, waypoints=path[[0, 2]])
    row = dict(mission=0, planner="frontier", strategy="semi", seed=0, human_images=5)
    row.update(human_pixels=1500, pseudo_pixels=300, train_images=4, train_steps=40)
    row.update(human_clicks=0, human_seconds=150.0)
    run.commit_mission(dict(row, miou=0.25, accuracy=0.5, ece=0.125, flight_time_s=88.0))
    run.close()
    return root


def test_report_writes_the_table_and_figures(run, tmp_path):
    out = tmp_path / "report"
    result = semial_cli("report", run, "--out", out)
    assert result.exit_code == 0, result.output
    assert result.stdout == f"wrote {out / 'report.md'}\n"
    text = (out / "report.md").read_text()
    assert "| frontier / semi | 0 | 1 | 5.0 | 1500 | 0 | 150 | 0.250 | 0.500 | 0.125 |" in text
    assert sorted(p.name for p in out.iterdir()) == [
        "curves_vs_images.png",
        "curves_vs_missions.png",
        "curves_vs_pixels.png",
        "curves_vs_seconds.png",
        "paths_run.png",
        "report.md",
    ]
    assert_user_error(
        semial_cli("report", run, "--out", out), "already holds a report folder; pass --force"
    )
    assert semial_cli("report", run, "--out", out, "--force").exit_code == 0


def test_report_refuses_what_it_cannot_read_or_must_not_replace(run, tmp_path):
    assert_user_error(
        semial_cli("report", tmp_path, "--out", tmp_path / "r"),
        "is not a run folder (no config.toml)",
    )
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.md").write_text("mine")
    assert_user_error(
        semial_cli("report", run, "--out", tmp_path / "mine", "--force"), "not a report folder"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_viz_writes_one_page_of_the_run(run, tmp_path):
    html = tmp_path / "run.html"
    result = semial_cli("viz", run, "--html", html)
    assert result.exit_code == 0, result.output
    # the file it wrote, and no address of meshcat's server, which ends with the command
    assert result.stdout.startswith(f"wrote {html} (") and result.stdout.endswith(" MB)\n")
    assert len(result.stdout.splitlines()) == 1 and "http" not in result.output
    paths = {path for _, path in decode_commands(html.read_text())}
    assert {"/sim3d/missions/mission_00", "/sim3d/frustums/mission_00/001"} <= paths
    assert "/sim3d/map" not in paths  # this run saved no map
    assert_user_error(semial_cli("viz", run, "--html", html), "run.html exists; pass --force")
    assert semial_cli("viz", run, "--html", html, "--force").exit_code == 0


def test_viz_refuses_bad_input(run, tmp_path):
    assert_user_error(
        semial_cli("viz", run, "--html", tmp_path / "a.html", "--mode", "rainbow"),
        "unknown map colouring 'rainbow'; choose one of class",
    )
    assert_user_error(semial_cli("viz", run, "--html", tmp_path / "a.png"), "should end in .html")
    assert_user_error(
        semial_cli("viz", tmp_path, "--html", tmp_path / "a.html"), "not a run folder"
    )
    empty = tmp_path / "empty"
    RunFolder.open(empty, campaign_preset("smoke"), False, False).close()
    assert_user_error(
        semial_cli("viz", empty, "--html", tmp_path / "a.html"), "has no finished mission yet"
    )
    assert not (tmp_path / "a.html").exists()


def test_report_and_viz_read_a_run_folder_from_anywhere_and_after_a_move(tmp_path, monkeypatch):
    """A run started in one folder on a scene folder given there as a relative path: report
    and viz from another folder, and after the run folder moved; once the scene is gone,
    one line naming it and the mend."""
    start, elsewhere = tmp_path / "start", tmp_path / "elsewhere"
    make_scene(h=200, w=200).save(start / "scenes_out" / "synth")
    elsewhere.mkdir()
    monkeypatch.chdir(start)
    config = with_overrides(campaign_preset("smoke"), {"scene": "scenes_out/synth"})
    with RunFolder.open("runs/a", config, False, False) as run:
        path = np.array([[10.0, 10.0, 25.0], [40.0, 10.0, 25.0], [40.0, 40.0, 25.0]])
        run.save_arrays("paths", 0, path=path, waypoints=path[[0, 2]])
        row = dict(mission=0, planner="frontier", strategy="semi", seed=0, human_images=5)
        row.update(human_pixels=1500, pseudo_pixels=300, train_images=4, train_steps=40)
        row.update(miou=0.25, accuracy=0.5, ece=0.125, flight_time_s=88.0)
        run.commit_mission(row)
    monkeypatch.chdir(elsewhere)
    for folder in (start / "runs" / "a", tmp_path / "moved"):
        if not folder.exists():
            shutil.move(start / "runs" / "a", folder)
        result = semial_cli("report", folder, "--out", f"report-{folder.name}")
        assert result.exit_code == 0, result.output
        assert (elsewhere / f"report-{folder.name}" / f"paths_{folder.name}.png").is_file()
        result = semial_cli("viz", folder, "--html", f"viz-{folder.name}.html")
        assert result.exit_code == 0, result.output
    shutil.rmtree(start / "scenes_out")
    synth, where = start / "scenes_out" / "synth", tmp_path / "moved" / "config.toml"
    for args in (("report", where.parent, "--out", "r"), ("viz", where.parent, "--html", "a.html")):
        line = assert_user_error(semial_cli(*args), f"scene {synth} is not there")
        assert line.endswith(f"back at that path, or set scene in {where} to where it is now")
    assert not (elsewhere / "r").exists() and not (elsewhere / "a.html").exists()


@pytest.mark.parametrize("damaged", ["paths/mission_00.npz", "state.json"])
def test_report_and_viz_name_a_truncated_file_and_write_nothing(run, tmp_path, damaged):
    """A machine crash can leave any file short: both commands name it in one line."""
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    path = copy / damaged
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    html, out = tmp_path / "a.html", tmp_path / "report"
    assert_user_error(semial_cli("viz", copy, "--html", html), str(path), "damaged")
    assert_user_error(semial_cli("report", copy, "--out", out), str(path), "damaged")
    assert not html.exists() and not out.exists()


@pytest.mark.slow
def test_a_path_that_is_not_utf8_is_echoed_not_a_traceback(run, tmp_path):
    import os
    import subprocess
    import sys

    out = os.fsencode(tmp_path) + b"/caf\xe9"  # a Linux file name may be any bytes
    cmd = [sys.executable.encode(), b"-m", b"semial", b"report", os.fsencode(run), b"--out", out]
    env = dict(os.environ, PYTHONIOENCODING="utf-8:strict")
    done = subprocess.run(cmd, env=env, capture_output=True)
    assert done.returncode == 0, done.stderr.decode(errors="replace")
    assert done.stdout.endswith(b"caf\\udce9/report.md\n")
    assert os.path.isfile(out + b"/report.md")


# --- list and print-config ----------------------------------------------------------------
@pytest.mark.parametrize(
    "what, expected",
    [
        ("presets", ["smoke", "quick", "study", "places", "paper"]),
        ("planners", ["coverage", "local", "frontier", "optimisation", "sampling"]),
        ("strategies", ["full", "semi", "self", "clicks"]),
        ("memories", ["none", "full", "reservoir", "uncertain"]),
        ("scenes", ["default", "places", "places-source", "study"]),
    ],
)
def test_list_names_what_exists_with_a_description(what, expected):
    result = semial_cli("list", what)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    for name in expected:
        line = next(line for line in lines if line.split()[:1] == [name])
        assert len(line.split()) > 2, line  # a description follows the name


def test_list_refuses_an_unknown_kind():
    result = semial_cli("list", "robots")
    assert result.exit_code == 2 and "choose presets, planners" in result.output


def test_print_config_shows_the_resolved_config_and_touches_nothing(tmp_path):
    import tomllib

    from semial.campaign import CampaignConfig

    out = tmp_path / "run"
    result = semial_cli(
        "campaign", "--preset", "places", "--planner", "coverage", "--set", "seed=2",
        "--out", out, "--print-config",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    config = CampaignConfig.from_dict(tomllib.loads(result.output))
    assert config == with_overrides(campaign_preset("places"), {"planner": "coverage", "seed": 2})
    assert config.evaluation.layout == "tiled" and config.pretrain.scene == "places-source"
    assert not out.exists()
    assert semial_cli("campaign", "--print-config").exit_code == 0  # no --out needed
    missing = semial_cli("campaign", "--preset", "smoke")
    assert missing.exit_code == 2 and "--out" in missing.output


# --- status -------------------------------------------------------------------------------
def test_status_says_stopped_for_a_run_whose_process_is_gone(run, tmp_path):
    import json
    import socket
    import subprocess
    import sys

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], text=True,
                          capture_output=True, check=True)  # fmt: skip
    sweep = tmp_path / "sweep"
    for name, pid in (("a", int(gone.stdout)), ("b", None)):
        shutil.copytree(run, sweep / name)
        status = {"phase": "training", "mission": 1, "missions_done": 1, "missions_total": 2}
        status.update(since="2026-01-01T10:00:00+00:00", detail="epoch 3", eta_s=120)
        if pid is not None:
            status.update(pid=pid, host=socket.gethostname(), heartbeat=status["since"])
        (sweep / name / "status.json").write_text(json.dumps(status))
    result = semial_cli("status", sweep)
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines() == [
        f"{sweep / 'a'}: stopped, 1/2 missions, its process {gone.stdout.strip()} is no longer "
        f"running (last: training), since 2026-01-01T10:00:00+00:00; resume: semial campaign "
        f"--resume --out {sweep / 'a'}",
        f"{sweep / 'b'}: training (mission 1), 1/2 missions, epoch 3, 2 min left, since "
        "2026-01-01T10:00:00+00:00",  # written by a semial before the heartbeat: as it says
    ]
    assert semial_cli("status", run).stdout.startswith(f"{run}: no status.json yet")
    assert semial_cli("status", tmp_path / "nothing").exit_code == 2
