"""Deployment sequences: each deployment a campaign on its world that starts from the one
before, the accuracy matrix scored after each, and a sequence killed between deployments
resumes to the uninterrupted sequence's numbers."""

import json
from dataclasses import replace

import numpy as np
import pytest
import tomli_w

from semial.campaign import campaign_preset, with_overrides
from semial.config_io import ConfigError
from semial.continual.sequence import (
    Deployment,
    SequenceConfig,
    deployment_config,
    run_sequence,
)


def two_worlds() -> SequenceConfig:
    smoke = with_overrides(campaign_preset("smoke"), {"missions": 1, "threads": 1})
    return SequenceConfig(
        deployments=(Deployment("smoke"), Deployment("smoke-source")), campaign=smoke
    )


def test_a_deployment_is_the_campaign_on_its_world_from_the_model_before(tmp_path):
    seq = two_worlds()
    first = deployment_config(seq, 0)
    assert (first.scene, first.evaluation.scene, first.pretrain.weights) == ("smoke", None, None)
    start = tmp_path / "deployment_00" / "checkpoints" / "mission_00.pt"
    second = deployment_config(seq, 1, start)
    assert second.scene == "smoke-source" and second.pretrain.weights == str(start)
    # everything else is the sequence's campaign
    assert second.labelling == seq.campaign.labelling and second.seed == seq.campaign.seed
    named = SequenceConfig(deployments=(Deployment("smoke", "smoke-source"),))
    assert deployment_config(named, 0).evaluation.scene == "smoke-source"
    assert SequenceConfig.from_dict(seq.to_dict()) == seq
    # without a memory nothing is kept or replayed; with one, the last training set is kept
    # and the buffer before a deployment joins its re-trainings
    assert not second.retraining.keep_training_set and second.retraining.replay is None
    kept = replace(seq, memory="reservoir", buffer_size=8)
    buffer = tmp_path / "memory_00.npz"
    second = deployment_config(kept, 1, start, buffer)
    assert second.retraining.keep_training_set and second.retraining.replay == str(buffer)
    assert deployment_config(kept, 0).retraining.replay is None


def test_bad_sequences_are_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ConfigError, match="deployments"):
        SequenceConfig.from_dict({"deployments": []})
    with pytest.raises(ConfigError, match="unknown memory 'lifelong'; choose one of none"):
        SequenceConfig.from_dict({"deployments": [{"scene": "smoke"}], "memory": "lifelong"})
    bad = SequenceConfig(deployments=(Deployment("smoke"), Deployment("nowhere")))
    with pytest.raises(Exception, match="no scene recipe 'nowhere'"):
        run_sequence(bad, tmp_path / "seq", progress=False)
    assert not (tmp_path / "seq").exists()
    with pytest.raises(ConfigError, match="holds no sequence"):
        run_sequence(None, tmp_path / "seq", resume=True, progress=False)


def test_a_sequence_folder_keeps_its_scene_folders_absolute(tmp_path, monkeypatch):
    from semial.continual.sequence import _open, stored_sequence
    from tests.fixtures import make_scene

    make_scene(h=300, w=300).save(tmp_path / "scenes_out" / "synth")
    monkeypatch.chdir(tmp_path)
    given = replace(two_worlds(), deployments=(Deployment("scenes_out/synth", "smoke"),))
    _open(given, tmp_path / "seq", resume=False, force=False)
    stored = stored_sequence(tmp_path / "seq")
    assert stored.deployments == (Deployment(str(tmp_path / "scenes_out" / "synth"), "smoke"),)
    assert _open(given, tmp_path / "seq", resume=True, force=False) == stored  # as given: same


def test_a_sequence_another_process_runs_is_not_replaced(tmp_path):
    from sim3d.files import FolderInUseError, FolderLock

    root = tmp_path / "seq"
    root.mkdir()
    (root / "sequence.toml").write_text(tomli_w.dumps(two_worlds().to_dict()))
    (root / "transfer.json").write_text("{}")
    with FolderLock(root, kind="sequence folder"):  # as the running process holds it
        for kw in ({"force": True}, {"resume": True}):
            with pytest.raises(FolderInUseError, match="in use"):
                run_sequence(two_worlds(), root, progress=False, **kw)
    assert sorted(p.name for p in root.iterdir()) == ["sequence.toml", "transfer.json"]


@pytest.mark.slow
def test_a_sequence_scores_every_world_and_resumes_between_deployments(tmp_path, monkeypatch):
    import semial.campaign.campaign as campaign_module

    whole = run_sequence(two_worlds(), tmp_path / "whole", progress=False)
    assert whole.scores.shape == (3, 2)
    assert np.all((whole.scores > 0) & (whole.scores < 1))
    data = json.loads((tmp_path / "whole" / "transfer.json").read_text())
    assert data["worlds"] == ["smoke", "smoke-source"]
    assert [r["model"] for r in data["rows"]] == ["pre-trained", "deployment 0", "deployment 1"]
    # the matrix's diagonal is each deployment's own final test mIoU (same images, seed)
    for i in range(2):
        folder = tmp_path / "whole" / f"deployment_{i:02d}"
        last = json.loads((folder / "state.json").read_text())["missions"][-1]
        assert whole.scores[i + 1, i] == pytest.approx(last["miou"], abs=5e-6)  # rounded there
        assert data["rows"][i + 1]["human_images"] == last["human_images"] > 0
        assert data["rows"][i + 1]["wall_time_s"] > 0
    stored = (tmp_path / "whole" / "deployment_01" / "config.toml").read_text()
    assert "deployment_00/checkpoints/mission_00.pt" in stored  # carried from the one before
    m = whole.measures
    assert m.forgetting == pytest.approx((whole.scores[1, 0] - whole.scores[2, 0],))

    # killed after the first deployment: the resume runs the second and ends the same
    real = campaign_module.run_campaign

    def killed_at_the_second(config, out, **kw):
        if str(out).endswith("deployment_01"):
            raise KeyboardInterrupt
        return real(config, out, **kw)

    monkeypatch.setattr(campaign_module, "run_campaign", killed_at_the_second)
    with pytest.raises(KeyboardInterrupt):
        run_sequence(two_worlds(), tmp_path / "killed", progress=False)
    monkeypatch.setattr(campaign_module, "run_campaign", real)
    with pytest.raises(ConfigError, match="options differ"):
        other = SequenceConfig(deployments=(Deployment("smoke"),), campaign=two_worlds().campaign)
        run_sequence(other, tmp_path / "killed", resume=True, progress=False)
    resumed = run_sequence(None, tmp_path / "killed", resume=True, progress=False)
    np.testing.assert_array_equal(resumed.scores, whole.scores)


@pytest.mark.slow
def test_a_reservoir_keeps_its_size_and_its_images_join_the_next_deployment(tmp_path):
    plain = run_sequence(two_worlds(), tmp_path / "none", progress=False)
    seq = replace(two_worlds(), memory="reservoir", buffer_size=3)
    kept = run_sequence(seq, tmp_path / "reservoir", progress=False)
    data = json.loads((tmp_path / "reservoir" / "transfer.json").read_text())
    first, second = data["rows"][1], data["rows"][2]
    assert (first["replayed_images"], first["memory_images"]) == (0, 3)
    assert (second["replayed_images"], second["memory_images"]) == (3, 3)
    assert first["memory_bytes"] == (tmp_path / "reservoir" / "memory_00.npz").stat().st_size
    stored = (tmp_path / "reservoir" / "deployment_01" / "config.toml").read_text()
    assert "memory_00.npz" in stored
    # the first deployment replays nothing: its numbers are those without a memory; the
    # second trains on its own images and three of the first world's
    np.testing.assert_array_equal(kept.scores[:2], plain.scores[:2])
    rows = [
        json.loads((tmp_path / name / "deployment_01" / "state.json").read_text())["missions"]
        for name in ("none", "reservoir")
    ]
    assert rows[0][0]["train_images"] == rows[1][0]["train_images"]  # replay not counted
    assert rows[0][0]["human_images"] == rows[1][0]["human_images"]
    assert not np.array_equal(kept.scores[2], plain.scores[2])


@pytest.mark.slow
def test_each_deployment_plans_with_the_carried_models_overview_prior(tmp_path):
    from semial.campaign.campaign import _predictor
    from semial.campaign.knowledge import overview_prior
    from semial.campaign.run_folder import RunFolder
    from semial.campaign.world import TEST_SEED, World
    from semial.model import load_checkpoint

    base = two_worlds()
    know = {"knowledge": {"prior": "overview", "buffer_weight": 0.05}}
    seq = replace(base, campaign=with_overrides(base.campaign, know), memory="reservoir")
    root = tmp_path / "informed"
    run_sequence(seq, root, progress=False)
    second = root / "deployment_01"
    config = RunFolder.stored_config(second)
    assert config.knowledge.buffer_weight == 0.05 and config.retraining.replay
    # deployment 1's prior: deployment 0's final model on deployment 1's world
    world = World(config)
    carried = load_checkpoint(RunFolder.checkpoint_path(root / "deployment_00", 0)).model
    expected = overview_prior(
        world.area,
        world.renderer,
        world.intrinsics,
        config.mission.altitude_m,
        world.ctx.ground_z_m,
        config.knowledge.overview_coarsening,
        lambda rgb: _predictor(config, carried)(rgb, seed=TEST_SEED).mutual_info,
    )
    with np.load(second / "prior.npz") as saved, np.load(root / "deployment_00/prior.npz") as a:
        grid, first = saved["grid"], a["grid"]
    np.testing.assert_allclose(grid, expected.grid, rtol=1e-5, atol=1e-7)
    assert grid.shape != first.shape or not np.allclose(grid, first)  # another world, model


@pytest.mark.slow
def test_the_uncertain_memory_scores_images_by_the_deployments_final_model(tmp_path):
    from semial.campaign.campaign import image_uncertainty
    from semial.campaign.run_folder import RunFolder
    from semial.mapping.threads import torch_threads
    from semial.model import load_checkpoint
    from semial.storage.arrays import read_arrays
    from semial.storage.buffers import load_buffer

    seq = replace(two_worlds(), memory="uncertain", buffer_size=2)
    run_sequence(seq, tmp_path / "seq", progress=False)
    samples, seen, scores = load_buffer(tmp_path / "seq" / "memory_00.npz")
    folder = tmp_path / "seq" / "deployment_00"
    kept = read_arrays(folder / "training" / "mission_00.npz")
    model = load_checkpoint(RunFolder.checkpoint_path(folder, 0)).model
    config = RunFolder.stored_config(folder)
    with torch_threads(config.threads):  # as the sequence scored them
        want = image_uncertainty(config, model, kept["rgb"])
    assert seen == len(kept["rgb"]) and len(samples) == 2
    # the two most uncertain images of the deployment's last training set, in that order
    assert scores == pytest.approx(sorted(want, reverse=True)[:2])
    np.testing.assert_array_equal(samples[0].rgb, kept["rgb"][int(np.argmax(want))])
