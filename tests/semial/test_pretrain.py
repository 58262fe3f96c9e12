"""Pre-training: random poses, the crop camera, and the content-keyed, locked checkpoint
cache (the trainer replaced by a quick fake: what is tested is which settings build anew)."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import semial.pretrain as pretrain_module
from semial.model import load_checkpoint
from semial.pretrain import (
    CODE_VERSION,
    PretrainConfig,
    crop_intrinsics,
    pretrained_checkpoint,
    random_poses,
)
from sim3d.camera import Intrinsics
from sim3d.files import OutputError
from sim3d.scene import Scene, SceneError
from tests.fixtures import make_scene

ROOT = Path(__file__).resolve().parents[2]


def tower_scene() -> Scene:
    """40 x 40 m of flat ground with a 20 m tower over x, y in [15, 25] m."""
    s = make_scene(h=80, w=80, gsd=0.5)
    dsm = np.zeros_like(s.dsm)
    dsm[30:50, 30:50] = 20.0
    return Scene(s.rgb, dsm, s.labels, s.gsd, name="tower")


def test_random_poses_keep_their_bounds_and_clearance():
    scene = tower_scene()
    poses = random_poses(scene, 400, (14.0, 16.0), np.random.default_rng(0))
    assert poses.shape == (400, 4, 4)
    x, y, z = poses[:, :3, 3].T
    assert x.min() >= 5 and x.max() <= 35 and y.min() >= 5 and y.max() <= 35  # 5 m margin
    ground = scene.height_at(x, y)
    over_tower = ground == 20.0
    assert 20 < over_tower.sum() < 150  # the tower covers 1/9 of the sampled area
    np.testing.assert_allclose(z[over_tower], 25.0)  # lifted to 5 m above the roof
    assert np.all((z[~over_tower] >= 14.0) & (z[~over_tower] <= 16.0))
    np.testing.assert_allclose(poses[:, :3, 2], np.tile([0, 0, -1.0], (400, 1)), atol=1e-12)
    yaw = np.degrees(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    assert yaw.max() - yaw.min() > 300  # yaws spread over the whole circle
    again = random_poses(scene, 400, (14.0, 16.0), np.random.default_rng(0))
    np.testing.assert_array_equal(poses, again)
    with pytest.raises(SceneError, match="scene 'tiny' of 15 x 10 m is too small for random"):
        random_poses(make_scene(), 3, (14.0, 16.0), np.random.default_rng(0))  # 15 x 10 m


def test_crop_intrinsics_keep_the_metres_per_pixel():
    crop = crop_intrinsics(200, 90.0, 100)
    full = Intrinsics.from_fov(200, 200, 90.0)
    assert (crop.width, crop.height) == (100, 100)
    assert crop.fx == pytest.approx(full.fx) == pytest.approx(100.0)  # same focal length
    assert crop.cx == 50.0 and crop.cy == 50.0
    # a half-size crop of a 90 degree view sees 2 atan(1/2) = 53.13 degrees
    assert np.degrees(2 * np.arctan(50 / crop.fx)) == pytest.approx(53.1301, abs=1e-4)
    same = crop_intrinsics(64, 70.0, 64)
    assert same.fx == pytest.approx(Intrinsics.from_fov(64, 64, 70.0).fx)


# --- the cache ----------------------------------------------------------------------------
@pytest.fixture
def trainings(monkeypatch, tmp_path):
    """A fresh cache; pre-training replaced by a fake that records its scene and returns
    an untrained network at once."""
    monkeypatch.setenv("SEMIAL_CACHE", str(tmp_path / "cache"))
    calls = []

    def fake(preset, scene, **kwargs):
        calls.append((scene.name, kwargs["crop_size"], kwargs["epochs"]))
        model = preset.build(scene.classes.num_classes, seed=0)
        return model, {"scene": scene.name, "epochs_run": 0, "best_val_miou": 0.0}

    monkeypatch.setattr(pretrain_module, "pretrain", fake)
    return calls


def config_on(folder, **kw) -> PretrainConfig:
    return PretrainConfig(scene=str(folder), crop_size=32, num_train=2, num_val=1, **kw)


def test_the_cache_key_follows_the_scene_content_and_the_code(tmp_path, trainings, monkeypatch):
    scene = tower_scene()
    first = pretrained_checkpoint(
        "cpu", config_on(scene.save(tmp_path / "a")), 48, 90.0, progress=False
    )
    assert first.parent == tmp_path / "cache" / "models" and first.name.startswith(
        "pretrained-cpu-"
    )
    assert trainings == [("tower", 32, 50)]
    meta = load_checkpoint(first).metadata["settings"]
    assert meta["scene_hash"] == scene.content_hash() and meta["code_version"] == CODE_VERSION
    assert (meta["image_size"], meta["crop_size"], meta["fov_deg"]) == (48, 32, 90.0)

    # the same content under another folder and name: the cached model, nothing trained
    renamed = Scene(scene.rgb, scene.dsm, scene.labels, scene.gsd, name="elsewhere")
    again = pretrained_checkpoint(
        "cpu", config_on(renamed.save(tmp_path / "b")), 48, 90.0, progress=False
    )
    assert again == first and len(trainings) == 1

    # one changed height: another model
    dsm = scene.dsm.copy()
    dsm[0, 0] = 0.5
    changed = Scene(scene.rgb, dsm, scene.labels, scene.gsd, name="tower")
    other = pretrained_checkpoint(
        "cpu", config_on(changed.save(tmp_path / "c")), 48, 90.0, progress=False
    )
    assert other != first and len(trainings) == 2

    # other settings: another model (the crop is capped at the mission image's size)
    cfg = config_on(tmp_path / "a")
    assert (
        pretrained_checkpoint("cpu", config_on(tmp_path / "a", epochs=3), 48, 90.0, progress=False)
        != first
    )
    assert pretrained_checkpoint("cpu", cfg, 48, 60.0, progress=False) != first
    pretrained_checkpoint("cpu", cfg, 24, 90.0, progress=False)
    assert trainings[2:] == [("tower", 32, 3), ("tower", 32, 50), ("tower", 24, 50)]

    # upgraded pre-training code: never the old model
    monkeypatch.setattr(pretrain_module, "CODE_VERSION", CODE_VERSION + 1)
    assert pretrained_checkpoint("cpu", cfg, 48, 90.0, progress=False) != first
    assert len(trainings) == 6


def test_a_damaged_cache_entry_is_built_again(tmp_path, trainings):
    cfg = config_on(tower_scene().save(tmp_path / "a"))
    path = pretrained_checkpoint("cpu", cfg, 48, 90.0, progress=False)
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])  # truncated by a crash
    assert pretrained_checkpoint("cpu", cfg, 48, 90.0, progress=False) == path
    assert len(trainings) == 2 and path.read_bytes() == good  # the same model, built again
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0xFF  # a bad disk: torch alone would load other weights
    path.write_bytes(bytes(flipped))
    assert pretrained_checkpoint("cpu", cfg, 48, 90.0, progress=False) == path
    assert len(trainings) == 3 and path.read_bytes() == good


def test_an_explicit_output_file_is_written_and_replaced_only_with_force(tmp_path, trainings):
    cfg = config_on(tower_scene().save(tmp_path / "a"))
    out = tmp_path / "mine.pt"
    assert pretrained_checkpoint("cpu", cfg, 48, 90.0, out=out, progress=False) == out
    assert load_checkpoint(out).metadata["pretrain"]["scene"] == "tower"
    with pytest.raises(OutputError, match="mine.pt exists; pass --force"):
        pretrained_checkpoint("cpu", cfg, 48, 90.0, out=out, progress=False)
    pretrained_checkpoint("cpu", cfg, 48, 90.0, out=out, force=True, progress=False)
    assert len(trainings) == 2  # an explicit file is trained every time, never from cache
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "mine.pt"]  # no lock file left


CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    import semial.pretrain as p

    log, go = Path(sys.argv[2]), Path(sys.argv[3])

    def slow_fake(preset, scene, **kwargs):
        with log.open("a") as f:
            f.write("build\\n")
        deadline = time.time() + 60
        while not go.exists() and time.time() < deadline:  # hold the lock until told
            time.sleep(0.05)
        return preset.build(scene.classes.num_classes, seed=0), {"epochs_run": 0}

    p.pretrain = slow_fake
    cfg = p.PretrainConfig(scene=sys.argv[1], crop_size=32, num_train=2, num_val=1)
    print("asking", flush=True)
    print(p.pretrained_checkpoint("cpu", cfg, 48, 90.0, progress=False), flush=True)
    """
)


def test_two_processes_asking_for_one_missing_model_build_it_once(tmp_path):
    scene = tower_scene().save(tmp_path / "scene")
    log, go = tmp_path / "builds.log", tmp_path / "go"
    env = dict(os.environ, SEMIAL_CACHE=str(tmp_path / "cache"), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", CHILD, str(scene), str(log), str(go)]

    def start():
        return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, text=True)

    first = start()
    deadline = time.time() + 120
    while not log.is_file() and time.time() < deadline:  # the first holds the lock, building
        assert first.poll() is None, "the first process ended early"
        time.sleep(0.05)
    second = start()
    assert second.stdout.readline() == "asking\n"
    time.sleep(1.0)  # the second now waits for the lock
    go.touch()
    out_first, _ = first.communicate(timeout=120)
    out_second, _ = second.communicate(timeout=120)
    assert first.returncode == second.returncode == 0
    assert log.read_text() == "build\n"  # one build, the second process took its result
    path = out_first.split()[-1]
    assert out_second.split()[-1] == path and Path(path).is_file()


def test_given_weights_are_used_instead_of_pre_training(tmp_path):
    from semial.campaign import campaign_preset, with_overrides
    from semial.model import CheckpointError, save_checkpoint
    from semial.training import MODEL_PRESETS

    model = MODEL_PRESETS["cpu"].network.build(seed=3)
    mine = save_checkpoint(tmp_path / "mine.pt", model, preset="cpu")
    config = with_overrides(campaign_preset("smoke"), {"pretrain": {"weights": str(mine)}})
    assert config.pretrain.checkpoint("cpu", 96, 90.0, progress=False) == mine
    # another architecture is named, not used
    with pytest.raises(CheckpointError, match="does not match the run"):
        config.pretrain.checkpoint("paper", 96, 90.0, progress=False)
    missing = with_overrides(config, {"pretrain": {"weights": str(tmp_path / "no.pt")}})
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        missing.pretrain.checkpoint("cpu", 96, 90.0, progress=False)
