import numpy as np
from typer.testing import CliRunner

from semial.cli import app
from tests.fixtures import make_scene

runner = CliRunner()


def test_scene_info_and_render(tmp_path):
    make_scene(h=80, w=80, gsd=0.5).save(tmp_path / "scene")
    result = runner.invoke(app, ["scene", "info", str(tmp_path / "scene")])
    assert result.exit_code == 0, result.output
    assert "40.0 x 40.0 m" in result.output and "building" in result.output

    out = tmp_path / "frame"
    result = runner.invoke(
        app,
        [
            "scene",
            "render",
            str(tmp_path / "scene"),
            "--pose",
            "20,20,25",
            "--out",
            str(out),
            "--width",
            "64",
            "--height",
            "64",
            "--fov",
            "60",
        ],
    )
    assert result.exit_code == 0, result.output
    for name in ("rgb.png", "depth.npy", "depth.png", "labels.png", "pose.txt"):
        assert (out / name).is_file()
    depth = np.load(out / "depth.npy")
    assert depth.shape == (64, 64)
    assert np.nanmin(depth) > 0


def test_render_refuses_bad_pose_text(tmp_path):
    make_scene().save(tmp_path / "scene")
    result = runner.invoke(
        app, ["scene", "render", str(tmp_path / "scene"), "--pose", "1,2", "--out", str(tmp_path)]
    )
    assert result.exit_code != 0
    assert "X,Y,Z" in result.output


def test_missing_scene_folder_is_a_clear_error(tmp_path):
    result = runner.invoke(app, ["scene", "info", str(tmp_path / "missing")])
    assert result.exit_code != 0
    assert "not a scene folder" in str(result.exception)


def test_entry_point_prints_errors_without_traceback(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "semial", "scene", "info", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr


def test_a_path_too_long_for_the_file_system_is_one_line(tmp_path):
    import subprocess
    import sys

    long = tmp_path / ("a" * 300)  # names are at most 255 bytes on Linux file systems
    cmd = [sys.executable, "-m", "semial", "campaign", "--preset", "smoke", "--out", str(long)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "is too long for the file system" in lines[0]
