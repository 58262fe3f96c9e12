"""semial works as an installed package, outside the checkout.

The wheel is built from a copy of the build inputs, installed into a fresh virtual environment
and run from a folder outside the checkout. No network: the wheel is installed without its
dependencies, then the environment running these tests lends its site-packages through a
``.pth`` file. (``venv --system-site-packages`` would not do: made from a virtual environment,
it inherits the base interpreter's site-packages, not the virtual environment's.) Lines of a
``.pth`` file only extend ``sys.path``; the ``.pth`` files inside the lent folder, among them
the editable install's hook to the checkout, are not run, so the checkout stays invisible.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import site
import subprocess
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from semial.campaign.config import PRESETS
from semial.labelling.selection import scaled_alpha

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
BUILD_INPUTS = ("pyproject.toml", "README.md", "LICENSE", "sim3d", "semial", "scenes")
"""What the build reads; a clone holds more, but nothing else goes into the wheel."""
VERSION = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]


@dataclass(frozen=True)
class Installed:
    wheel: Path
    venv: Path
    site_packages: Path
    outside: Path  # the working folder of every command: not in the checkout
    env: dict[str, str]


def _run(args: list[str | Path], *, cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(
        [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, f"{args} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def _lent_site_dirs() -> list[str]:
    """The site-packages folders of the interpreter running the tests (its dependencies)."""
    dirs = site.getsitepackages()
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    return [d for d in dirs if Path(d).is_dir()]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    root = tmp_path_factory.mktemp("packaging")
    assert REPO not in root.parents, "the temporary folder must lie outside the checkout"
    src, dist, venv, outside = root / "src", root / "dist", root / "venv", root / "outside"
    src.mkdir()
    for name in BUILD_INPUTS:
        if (REPO / name).is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
            shutil.copytree(REPO / name, src / name, symlinks=True, ignore=ignore)
        else:
            shutil.copy2(REPO / name, src / name)
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "PYTHONHOME", "SEMIAL_SCENES", "VIRTUAL_ENV")
    }
    env.update(
        SEMIAL_CACHE=str(root / "cache"),
        OPENBLAS_NUM_THREADS="1",
        OMP_NUM_THREADS="1",
        PIP_DISABLE_PIP_VERSION_CHECK="1",
    )
    pip = [sys.executable, "-m", "pip"]
    _run(
        [*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index", "-w", dist, src],
        cwd=root,
        env=env,
    )
    (wheel,) = dist.glob("semial-*.whl")

    # A bare environment; this pip installs into it, so it never sees the editable semial.
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=root, env=env)
    python = venv / "bin" / "python"
    _run(
        [*pip, "--python", python, "install", "-q", "--no-deps", "--no-index", wheel],
        cwd=root,
        env=env,
    )
    purelib = _run(
        [python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], cwd=root, env=env
    ).strip()
    site_packages = Path(purelib)
    (site_packages / "lent-dependencies.pth").write_text("\n".join(_lent_site_dirs()) + "\n")
    outside.mkdir()
    return Installed(wheel, venv, site_packages, outside, env)


def _package_files(folder: Path, pattern: str) -> set[str]:
    """Files matching ``pattern`` under ``folder``, following links as setuptools does."""
    found = set()
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=True):
        dirnames[:] = [d for d in dirnames if d != "__pycache__"]
        for name in filenames:
            path = Path(dirpath, name)
            if path.match(pattern):
                found.add(path.relative_to(REPO).as_posix())
    return found


def test_wheel_holds_the_modules_the_recipes_and_the_licence(installed):
    with zipfile.ZipFile(installed.wheel) as zf:
        names = set(zf.namelist())
        metadata = zf.read(f"semial-{VERSION}.dist-info/METADATA").decode()
    info = f"semial-{VERSION}.dist-info/"
    package_files = {n for n in names if not n.startswith(info)}
    modules = _package_files(REPO / "sim3d", "*.py") | _package_files(REPO / "semial", "*.py")
    data = _package_files(REPO / "sim3d", "*.toml") | _package_files(REPO / "semial", "*.toml")
    # Exactly the checkout's modules and recipes: nothing missing, no tests or notebooks.
    assert package_files == modules | data
    recipes = {f"sim3d/scenes/{p.name}" for p in (REPO / "scenes").glob("*.toml")}
    assert {"sim3d/scenes/default.toml", "sim3d/scenes/smoke.toml"} <= recipes <= names
    assert f"{info}licenses/LICENSE" in names
    assert "License-Expression: BSD-3-Clause" in metadata
    assert "Provides-Extra: notebooks" in metadata


def test_version_comes_from_the_installed_metadata(installed):
    out = _run(
        [installed.venv / "bin" / "semial", "--version"], cwd=installed.outside, env=installed.env
    )
    assert out == f"semial {VERSION}\n"


def test_the_installed_copy_is_imported_not_the_checkout(installed):
    code = (
        "import json, sys, semial, sim3d.recipes as r; from semial.provenance import provenance;"
        "print(json.dumps({'semial': semial.__file__, 'recipes': str(r.SCENES_DIR),"
        " 'available': r.available_recipes(), 'path': sys.path, 'provenance': provenance()}))"
    )
    got = json.loads(
        _run(
            [installed.venv / "bin" / "python", "-c", code],
            cwd=installed.outside,
            env=installed.env,
        )
    )
    assert got["semial"] == str(installed.site_packages / "semial" / "__init__.py")
    assert got["recipes"] == str(installed.site_packages / "sim3d" / "scenes")
    assert got["available"] == sorted(p.stem for p in (REPO / "scenes").glob("*.toml"))
    assert str(REPO) not in got["path"]
    prov = got["provenance"]
    assert (prov["semial"], prov["git_commit"], prov["git_dirty"]) == (VERSION, None, None)
    import numpy

    assert prov["dependencies"]["numpy"] == numpy.__version__


def test_every_dependency_is_satisfied_by_the_lent_environment(installed):
    out = _run(
        [installed.venv / "bin" / "python", "-m", "pip", "check"],
        cwd=installed.outside,
        env=installed.env,
    )
    assert out.strip() == "No broken requirements found."


def test_one_mission_smoke_campaign_from_the_installed_package(installed):
    run = installed.outside / "runs" / "smoke"
    _run(
        [
            installed.venv / "bin" / "semial",
            "campaign",
            "--preset",
            "smoke",
            "--set",
            "missions=1",
            "--out",
            "runs/smoke",
        ],
        cwd=installed.outside,
        env=installed.env,
    )
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1
    (row,) = rows
    print("installed smoke run:", row)  # shown with -s; the hand-back note quotes it
    assert (row["mission"], row["planner"], row["strategy"], row["seed"]) == (
        "0",
        "frontier",
        "semi",
        "0",
    )
    # The smoke preset: human_alpha pixels per 400 x 400 image, scaled to its 96 x 96 images
    # (1000 -> 58 per human-labelled image), a 90 s flight budget.
    smoke = PRESETS["smoke"]
    per_image = scaled_alpha(smoke.labelling.human_alpha, smoke.mission.image_size**2)
    assert per_image == 58
    assert int(row["human_images"]) >= 1
    assert int(row["human_pixels"]) == per_image * int(row["human_images"])
    assert 0.0 < float(row["flight_time_s"]) <= 90.0
    assert 0.0 <= float(row["miou"]) <= 1.0 and 0.0 <= float(row["accuracy"]) <= 1.0
    # The scene and the pre-trained model were built into $SEMIAL_CACHE, not ~/.cache.
    cache = Path(installed.env["SEMIAL_CACHE"])
    assert any((cache / "scenes").glob("smoke-*/scene.toml"))
