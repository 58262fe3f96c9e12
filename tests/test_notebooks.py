"""Every notebook runs top to bottom (they use small settings) and is stored without outputs."""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

pytestmark = pytest.mark.slow  # every notebook executed: the full tier

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
DATA = Path(os.environ.get("SEMIAL_SHARED_DATA", ROOT.parent / "shared" / "data"))
"""The real data sets 05_own_data reads (../shared/data/README.md)."""


def test_there_are_five_notebooks():
    assert [p.stem for p in NOTEBOOKS] == [
        "01_scenes_and_rendering",
        "02_voxel_mapping",
        "03_planners",
        "04_campaign",
        "05_own_data",
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stripped_and_runs(path, tmp_path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), "strip outputs"
    monkeypatch.setenv("MPLBACKEND", "Agg")
    if path.stem == "05_own_data":
        if not (DATA / "swisstopo-lausanne" / "lidar.laz").is_file():
            pytest.skip(f"real data sets absent at {DATA}; set SEMIAL_SHARED_DATA")
        monkeypatch.setenv("SEMIAL_SHARED_DATA", str(DATA.resolve()))
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
