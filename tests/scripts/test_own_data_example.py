"""scripts/own_data_example.py: the own-data example of docs/how-to/own-data.md, written
with rasterio, imports with its own classes and flies a smoke-size campaign."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("own_data", ROOT / "scripts" / "own_data_example.py")
example = importlib.util.module_from_spec(spec)
spec.loader.exec_module(example)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """The example written and imported as the how-to's commands do."""
    from typer.testing import CliRunner

    from semial.cli import app

    root = tmp_path_factory.mktemp("own")
    paths = example.write_example(root / "own-data")
    out = root / "scenes_out" / "own"
    argv = ["scene", "import", "rasters", "--rgb", paths["ortho"], "--dsm", paths["dsm"]]
    argv += ["--labels", paths["labels"], "--classes", paths["classes"], "--name", "own"]
    result = CliRunner().invoke(app, [str(a) for a in [*argv, "--out", out]])
    assert result.exit_code == 0, result.output
    assert "scene own: 120.0 x 120.0 m, 300 x 300 px" in result.output
    assert "warning: DSM" in result.output and "100 of the scene's 90000 cells" in result.output
    return paths, out


def test_the_example_files_are_geotiffs_of_a_survey(imported):
    import rasterio

    paths, _ = imported
    with rasterio.open(paths["ortho"]) as src:
        assert (src.width, src.height, src.count) == (300, 300, 3)
        assert src.compression.name == "jpeg" and src.crs.to_epsg() == 32632
        assert src.transform.a == 0.4 and (src.transform.c, src.transform.f) == (500000, 5200120)
    with rasterio.open(paths["dsm"]) as src:
        assert (src.width, src.height, src.res) == (150, 150, (0.8, 0.8))
        assert src.nodata == -9999.0 and src.compression.name == "deflate"
    with rasterio.open(paths["labels"]) as src:
        assert set(np.unique(src.read(1))) <= {0, 10, 20, 30, 40}


def test_the_example_imports_in_its_own_classes(imported):
    from sim3d.scene import Scene

    _, out = imported
    scene = Scene.load(out)
    assert scene.shape == (300, 300) and scene.gsd == 0.4 and scene.size_m == (120.0, 120.0)
    assert scene.classes.names == ("ground", "building", "vegetation", "other")
    assert scene.meta["crs"] == "EPSG:32632" and scene.meta["origin_crs_m"] == [500000.0, 5200000.0]
    assert scene.meta["dsm_resampled"] == "georeferenced"
    assert scene.meta["dsm_filled_px"] == 100  # the 5 x 5 no-data cells at 0.8 m
    fractions = scene.class_fractions()
    assert all(0.05 < f < 0.6 for f in fractions.values())
    assert scene.height_range[1] > 10  # buildings and trees stand up


@pytest.mark.slow
def test_a_smoke_campaign_flies_the_example(imported, tmp_path):
    from semial.campaign import campaign_preset, run_campaign, with_overrides
    from sim3d.scene import SceneError

    paths, scene = imported
    config = with_overrides(
        campaign_preset("smoke"),
        {"scene": str(scene), "pretrain": {"scene": str(paths["source"])}, "threads": 1},
    )
    result = run_campaign(config, tmp_path / "run", progress=False, tensorboard=False)
    assert [r["mission"] for r in result.rows] == [0, 1]
    assert all(math.isfinite(r["miou"]) and r["human_pixels"] > 0 for r in result.rows)
    header = (tmp_path / "run" / "metrics.csv").read_text().splitlines()[0]
    assert header.endswith("iou_ground,iou_building,iou_vegetation,iou_other")
    # Without the recipe of its classes the campaign is refused before anything is written.
    plain = with_overrides(campaign_preset("smoke"), {"scene": str(scene)})
    with pytest.raises(SceneError, match="the pre-training scene 'smoke-source' impervious"):
        run_campaign(plain, tmp_path / "refused", progress=False)
    assert not (tmp_path / "refused").exists()
