"""Tests of semial.training.progress: a training cut off goes on from its progress file and
ends with the weights of the uninterrupted training; a foreign or damaged file is never
resumed from."""

import math
from dataclasses import replace

import pytest
import torch

from semial.model.erfnet import ERFNetConfig
from semial.training.dataset import SOURCE_PSEUDO, LabelledSet
from semial.training.progress import fingerprint, load_progress
from semial.training.trainer import TrainConfig, train
from tests.fixtures import halves as _halves

torch.set_num_threads(1)
NET = ERFNetConfig(num_classes=2, width=0.5)


class Killed(Exception):
    """Stands for the process dying in the middle of a training."""


DATA = LabelledSet(_halves(5, 0) + _halves(3, 1, SOURCE_PSEUDO))
VAL = LabelledSet(_halves(3, 2))
# patience 2 and a tiny rate: the plateau schedule drops its rate twice within 20 epochs,
# so a cut after epoch 5 falls between the drops and the resumed call must keep them. When
# the second drop comes depends on the CPU's float kernels (epoch 15 with AVX-512, before
# 14 without): 20 epochs leave room for both; the first 14 do not depend on the total.
PLATEAU = TrainConfig(
    schedule="plateau",
    epochs=20,
    steps_per_epoch=2,
    lr=1e-4,
    max_lr=2e-3,
    warmup_steps=2,
    patience=2,
    plateau_drops=2,
    batch_size=4,
    human_per_batch=3,
    seed=3,
)
ONE_CYCLE = TrainConfig(
    epochs=8,
    steps_per_epoch=2,
    lr=1e-4,
    max_lr=5e-3,
    final_lr=1e-5,
    batch_size=4,
    human_per_batch=3,
    seed=1,
)


def _kill_at(epoch):
    def on_epoch(record, total):
        if record.epoch == epoch:
            raise Killed

    return on_epoch


def _weights(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


@pytest.mark.parametrize(
    "config",
    [PLATEAU, replace(PLATEAU, keep="last_plateau"), ONE_CYCLE],
    ids=["plateau", "plateau_last", "one_cycle"],
)
def test_a_training_cut_off_goes_on_to_the_uninterrupted_weights(tmp_path, config):
    whole = NET.build(seed=0)
    expected = train(whole, DATA, VAL, config, progress=False)
    assert expected.resumed_steps == 0

    path = tmp_path / "progress.pt"
    model = NET.build(seed=0)
    with pytest.raises(Killed):  # the file is written after every epoch (save_every_s=0)
        train(
            model,
            DATA,
            VAL,
            config,
            progress=False,
            on_epoch=_kill_at(5),
            progress_file=path,
            save_every_s=0,
        )
    assert path.exists()
    seen = []
    fresh = NET.build(seed=0)  # a new process: the pre-trained weights again
    result = train(
        fresh,
        DATA,
        VAL,
        config,
        progress=False,
        progress_file=path,
        save_every_s=0,
        on_epoch=lambda record, total: seen.append(record.epoch),
    )
    assert result.resumed_steps == 5 * config.steps_per_epoch and result.resumed_seconds > 0
    assert seen[0] == 5 and seen[-1] == expected.epochs_run - 1  # only the epochs left
    assert (result.steps, result.epochs_run, result.best_epoch) == (
        expected.steps,
        expected.epochs_run,
        expected.best_epoch,
    )
    assert result.lrs == expected.lrs
    for a, b in zip(result.history, expected.history, strict=True):
        assert (a.epoch, a.train_loss, a.lr) == (b.epoch, b.train_loss, b.lr)
        assert a.val_miou == b.val_miou or (math.isnan(a.val_miou) and math.isnan(b.val_miou))
    a, b = _weights(fresh), _weights(whole)
    assert all(torch.equal(a[k], b[k]) for k in a)  # byte for byte
    assert not path.exists()  # removed once training ended


def test_the_plateau_case_cuts_between_its_two_drops():
    result = train(NET.build(seed=0), DATA, VAL, PLATEAU, progress=False)
    cut = 5 * PLATEAU.steps_per_epoch
    assert max(result.lrs[:cut]) == pytest.approx(PLATEAU.max_lr)
    assert result.lrs[cut - 1] == pytest.approx(PLATEAU.max_lr / 10)  # one drop before the cut
    assert min(result.lrs[cut:]) == pytest.approx(PLATEAU.max_lr / 100)  # the other after
    assert max(result.lrs[cut:]) == pytest.approx(PLATEAU.max_lr / 10)


def test_a_file_of_another_training_is_not_resumed_from(tmp_path):
    path = tmp_path / "progress.pt"
    other = TrainConfig(**{**ONE_CYCLE.to_dict(), "seed": 2})
    with pytest.raises(Killed):
        train(
            NET.build(seed=0),
            DATA,
            VAL,
            other,
            progress=False,
            on_epoch=_kill_at(3),
            progress_file=path,
            save_every_s=0,
        )
    expected = NET.build(seed=0)
    train(expected, DATA, VAL, ONE_CYCLE, progress=False)
    model = NET.build(seed=0)
    result = train(model, DATA, VAL, ONE_CYCLE, progress=False, progress_file=path)
    assert result.resumed_steps == 0
    a, b = _weights(model), _weights(expected)
    assert all(torch.equal(a[k], b[k]) for k in a)
    # what decides the result is in the fingerprint: data, start, config
    base = fingerprint(NET.build(seed=0), DATA, VAL, ONE_CYCLE.to_dict())
    assert base == fingerprint(NET.build(seed=0), DATA, VAL, ONE_CYCLE.to_dict())
    assert base != fingerprint(NET.build(seed=1), DATA, VAL, ONE_CYCLE.to_dict())
    assert base != fingerprint(
        NET.build(seed=0), LabelledSet(list(DATA)[1:]), VAL, ONE_CYCLE.to_dict()
    )
    assert base != fingerprint(NET.build(seed=0), DATA, None, ONE_CYCLE.to_dict())
    assert base != fingerprint(NET.build(seed=0), DATA, VAL, other.to_dict())


def test_a_damaged_file_costs_the_progress_only(tmp_path):
    path = tmp_path / "progress.pt"
    path.write_bytes(b"not a torch file")
    expected = NET.build(seed=0)
    train(expected, DATA, VAL, ONE_CYCLE, progress=False)
    model = NET.build(seed=0)
    with pytest.warns(UserWarning, match="unreadable"):
        result = train(model, DATA, VAL, ONE_CYCLE, progress=False, progress_file=path)
    assert result.resumed_steps == 0 and not path.exists()
    a, b = _weights(model), _weights(expected)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert load_progress(tmp_path / "absent.pt", "key", torch.device("cpu")) is None


def test_without_a_due_save_no_file_is_written(tmp_path):
    path = tmp_path / "progress.pt"
    with pytest.raises(Killed):  # a 5-minute interval never comes in a second of training
        train(
            NET.build(seed=0),
            DATA,
            VAL,
            ONE_CYCLE,
            progress=False,
            on_epoch=_kill_at(3),
            progress_file=path,
        )
    assert not path.exists() and not list(tmp_path.iterdir())
