"""The entry point: user errors are one line with exit code 2, --debug shows their
traceback, and a bug always keeps its traceback."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import sim3d.scene
from sim3d.scene import SceneError
from tests.semial.cli.runner import assert_user_error, semial_cli

ROOT = Path(__file__).resolve().parents[3]


def test_a_user_error_is_one_line_and_exit_code_2(tmp_path):
    result = semial_cli("scene", "info", tmp_path / "missing")
    line = assert_user_error(result, f"{tmp_path / 'missing'} is not a scene folder")
    assert "semial scene build town --out DIR" in line  # and what to do
    assert result.stdout == ""


def test_scene_info_takes_a_recipe_name_as_campaign_does():
    result = semial_cli("scene", "info", "smoke")
    assert result.exit_code == 0, result.output
    assert result.stdout.startswith("scene smoke: ")


def test_debug_shows_the_traceback_of_a_user_error(tmp_path):
    result = semial_cli("--debug", "scene", "info", tmp_path / "missing")
    assert result.exit_code == 1 and isinstance(result.exception, SceneError)
    assert "error:" not in result.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "semial", "--debug", "scene", "info", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 1
    assert proc.stderr.startswith("Traceback (most recent call last):")
    assert "sim3d.scene.SceneError: " in proc.stderr and "in load" in proc.stderr


def test_a_bug_keeps_its_traceback(tmp_path, monkeypatch):
    def broken(folder):
        raise RuntimeError("a bug, not the user's fault")

    monkeypatch.setattr(sim3d.scene.Scene, "load", broken)
    result = semial_cli("scene", "info", tmp_path)
    assert result.exit_code == 1 and isinstance(result.exception, RuntimeError)
    assert "error:" not in result.stderr


def test_a_bug_in_a_real_process_prints_its_traceback(tmp_path):
    script = textwrap.dedent(
        f"""
        import sys
        import semial.cli, sim3d.scene

        def broken(folder):
            raise RuntimeError("a bug, not the user's fault")

        sim3d.scene.Scene.load = broken
        sys.argv = ["semial", "scene", "info", {str(tmp_path)!r}]
        semial.cli.main()
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 1
    assert proc.stderr.startswith("Traceback (most recent call last):")
    assert proc.stderr.rstrip().endswith("RuntimeError: a bug, not the user's fault")
    assert "in broken" in proc.stderr and "error:" not in proc.stderr


def test_version_and_help():
    result = semial_cli("--version")
    assert result.exit_code == 0 and result.stdout.startswith("semial ")
    result = semial_cli("--help")
    assert result.exit_code == 0
    for command in ("demo", "pretrain", "campaign", "report", "viz", "scene"):
        assert command in result.stdout


@pytest.mark.parametrize(
    "command",
    [
        "demo", "pretrain", "campaign", "report", "viz", "sweep", "sequence", "list", "upgrade",
        "status", "cache", "scene build town", "scene info", "scene render", "scene import potsdam",
        "scene import rasters", "scene import pointcloud",
    ],
)  # fmt: skip
def test_every_command_shows_an_example(command):
    result = semial_cli(*command.split(), "--help")
    assert result.exit_code == 0, result.output
    assert f"Example: semial {command.split()[0]}" in result.stdout
