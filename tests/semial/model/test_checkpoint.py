"""Tests of semial.model.checkpoint: round trip, plain-data format, mismatch errors."""

import pytest
import torch

from semial.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from semial.model.erfnet import ERFNetConfig

torch.set_num_threads(1)
CFG = ERFNetConfig(num_classes=6, width=0.5, dropout=0.4)
NAMES = ("impervious", "building", "low_vegetation", "tree", "car", "clutter")


@pytest.fixture
def saved(tmp_path):
    model = CFG.build(seed=3)
    path = save_checkpoint(
        tmp_path / "ckpt" / "model.pt",
        model,
        class_names=NAMES,
        preset="cpu",
        metadata={"mission": 2, "train": {"best_val_miou": 0.61, "lrs": [1e-3, 2e-3]}},
    )
    return path, model


def test_round_trip(saved):
    path, model = saved
    ckpt = load_checkpoint(path, CFG)
    assert ckpt.config == CFG
    assert ckpt.class_names == NAMES and ckpt.preset == "cpu"
    assert ckpt.metadata["train"]["best_val_miou"] == 0.61
    a, b = model.state_dict(), ckpt.model.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not ckpt.model.training
    x = torch.rand(1, 3, 16, 16)
    with torch.inference_mode():
        assert torch.equal(model.eval()(x), ckpt.model(x))
    assert list(path.parent.iterdir()) == [path]  # the temporary file was renamed


def test_file_is_plain_data(saved):
    path, _ = saved
    payload = torch.load(path, weights_only=True)  # no pickled objects
    assert payload["config"] == CFG.to_dict()
    assert payload["format"] == "semial.erfnet" and payload["class_names"] == list(NAMES)


def test_class_count_mismatch_names_both(saved):
    path, _ = saved
    with pytest.raises(CheckpointError, match="checkpoint has 6 classes, the run asks for 5"):
        load_checkpoint(path, num_classes=5)
    with pytest.raises(CheckpointError, match="checkpoint has 6 classes, the run asks for 5"):
        load_checkpoint(path, ERFNetConfig(num_classes=5, width=0.5, dropout=0.4))


def test_architecture_mismatch_lists_every_field(saved):
    path, _ = saved
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path, ERFNetConfig(num_classes=6, width=1.0, in_channels=4, dropout=0.4))
    msg = str(err.value)
    assert "checkpoint has width 0.5, the run asks for 1.0" in msg
    assert "checkpoint has in_channels 3, the run asks for 4" in msg
    assert "replace_head" in msg


def test_fine_tune_on_another_class_set(saved):
    path, _ = saved
    model = load_checkpoint(path).model
    model.replace_head(5)
    assert model.config.num_classes == 5


def test_bad_inputs(tmp_path, saved):
    _, model = saved
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a semial ERFNet checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="store plain data only"):
        save_checkpoint(tmp_path / "m.pt", model, metadata={"config": CFG})
    with pytest.raises(CheckpointError, match="2 class names given for a model with 6"):
        save_checkpoint(tmp_path / "m.pt", model, class_names=("a", "b"))


def test_device_is_checked_before_the_file_is_read(saved, tmp_path):
    from semial.model.device import DeviceError

    path, _ = saved
    auto = next(load_checkpoint(path, device="auto").model.parameters()).device
    assert auto.type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(DeviceError, match="unknown device 'gpu'"):
        load_checkpoint(tmp_path / "missing.pt", device="gpu")  # not "no checkpoint at"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU; none is visible here")
def test_load_onto_cuda_and_save_back(saved, tmp_path):
    path, model = saved
    gpu = load_checkpoint(path, CFG, device="cuda").model
    assert next(gpu.parameters()).is_cuda
    again = load_checkpoint(save_checkpoint(tmp_path / "back.pt", gpu), CFG).model
    a, b = model.state_dict(), again.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_damaged_copies_are_refused_never_read_as_other_weights(saved, tmp_path):
    path, model = saved
    good = path.read_bytes()
    ref = model.state_dict()
    refused = 0
    for k in range(40):  # 8 flipped bytes or a cut, at 20 places over the file each
        bad = bytearray(good)
        at = (k // 2) * len(good) // 20 + 7
        if k % 2:
            bad = bad[:at]
        else:
            bad[at : at + 8] = bytes(b ^ 0xFF for b in bad[at : at + 8])
        (tmp_path / "bad.pt").write_bytes(bytes(bad))
        try:
            got = load_checkpoint(tmp_path / "bad.pt").model.state_dict()
        except CheckpointError as err:
            assert str(tmp_path / "bad.pt") in str(err)
            refused += 1
            continue
        assert all(torch.equal(got[n], ref[n]) for n in ref)  # loaded: the same weights
    assert refused >= 30


def test_a_flipped_weight_byte_is_named_by_the_checksum(saved, tmp_path):
    path, _ = saved
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["encoder.0.conv.weight"].view(-1)[0] += 1.0
    torch.save(payload, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match="do not match the checksum saved with them"):
        load_checkpoint(tmp_path / "edited.pt")
    del payload["sha256"]  # a checkpoint written before checksums: loaded unchecked
    torch.save(payload, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt").config == CFG
