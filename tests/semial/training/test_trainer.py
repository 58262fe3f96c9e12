"""Tests of semial.training.trainer: loss, batch mixing, schedule, early stopping, seeding."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from semial.metrics import mean_iou
from semial.model.erfnet import ERFNetConfig
from semial.training.dataset import IGNORE_INDEX, SOURCE_HUMAN, SOURCE_PSEUDO, LabelledSet, Sample
from semial.training.trainer import (
    EarlyStopping,
    MixedBatchSampler,
    TrainConfig,
    evaluate,
    evaluation_batches,
    train,
    weighted_cross_entropy,
)
from tests.fixtures import halves as _halves

torch.set_num_threads(1)
NET = ERFNetConfig(num_classes=2, width=0.5)
FAST = TrainConfig(
    epochs=6, steps_per_epoch=2, lr=1e-3, max_lr=1e-2, final_lr=1e-4, patience=6, seed=0
)


def test_weighted_cross_entropy_by_hand():
    # pixel A: logits (0, 0), label 0, human -> CE ln 2
    # pixel B: logits (0, ln 3) -> p = (1/4, 3/4), label 0, pseudo -> CE ln 4
    # pixel C: ignored. Weights human 1, pseudo 3 -> (ln 2 + 3 ln 4) / 4 = 7 ln 2 / 4
    logits = torch.tensor([[0.0, 0.0], [0.0, math.log(3)], [5.0, 0.0]]).T.reshape(1, 2, 1, 3)
    labels = torch.tensor([[[0, 0, IGNORE_INDEX]]])
    source = torch.tensor([[[SOURCE_HUMAN, SOURCE_PSEUDO, 0]]], dtype=torch.uint8)
    loss = weighted_cross_entropy(logits, labels, source, 1.0, 3.0)
    assert loss.item() == pytest.approx(7 * math.log(2) / 4)


def test_batches_mix_sources_at_the_ratio():
    sampler = MixedBatchSampler(
        np.array([0, 1, 2]), np.array([10, 11, 12, 13, 14]), 8, 6, np.random.default_rng(0)
    )
    first = sampler.next()
    assert sorted(first[:6]) == [0, 0, 1, 1, 2, 2]  # 3 humans, each twice per batch of 6
    assert set(first[6:]) <= {10, 11, 12, 13, 14} and len(set(first[6:])) == 2
    # one pass over the pseudo pool before any repeats: batches 1-2 give 4 distinct, then 1 left
    second = sampler.next()
    assert len(set(first[6:]) | set(second[6:])) == 4


def test_an_empty_pool_is_filled_from_the_other():
    only_human = MixedBatchSampler(np.arange(8), np.array([]), 8, 6, np.random.default_rng(0))
    assert sorted(only_human.next()) == list(range(8))
    only_pseudo = MixedBatchSampler(np.array([]), np.arange(4), 8, 6, np.random.default_rng(0))
    assert sorted(only_pseudo.next()) == [0, 0, 1, 1, 2, 2, 3, 3]


def test_early_stopping_by_hand():
    stop = EarlyStopping(patience=2)
    assert [stop.update(v) for v in (0.5, 0.6, 0.55)] == [True, True, False]
    assert not stop.stop
    assert not stop.update(float("nan"))
    assert stop.stop and stop.best == 0.6 and stop.best_index == 1


def test_config_validation():
    with pytest.raises(ValueError, match="human_per_batch"):
        TrainConfig(batch_size=4, human_per_batch=6)
    with pytest.raises(ValueError, match="lr <= max_lr"):
        TrainConfig(lr=0.1, max_lr=0.01)
    with pytest.raises(ValueError, match="schedule must be one_cycle or plateau"):
        TrainConfig(schedule="cosine")
    with pytest.raises(ValueError, match="0 < plateau_factor < 1"):
        TrainConfig(plateau_factor=1.0)


def test_learns_a_simple_task():
    model = NET.build(seed=0)
    data = LabelledSet(_halves(6, 0) + _halves(2, 1, SOURCE_PSEUDO))
    val = LabelledSet(_halves(4, 2))
    cfg = TrainConfig(
        epochs=8, steps_per_epoch=3, lr=2e-3, max_lr=1e-2, final_lr=1e-3, augment=False
    )
    result = train(model, data, val, cfg, progress=False)
    first, last = result.history[0].train_loss, result.history[-1].train_loss
    assert last < 0.6 * first
    # a constant prediction scores about 0.24 on this validation set
    assert result.best_val_miou > 0.4
    assert not model.training


def test_early_stopping_restores_the_best_weights():
    model = NET.build(seed=0)
    data = LabelledSet(_halves(6, 0) + _halves(2, 1, SOURCE_PSEUDO))
    val = LabelledSet(_halves(4, 2))
    cfg = TrainConfig(
        epochs=10,
        steps_per_epoch=3,
        lr=5e-3,
        max_lr=2e-2,
        final_lr=1e-3,
        patience=2,
        warmup_without_stopping=False,
    )
    result = train(model, data, val, cfg, progress=False)
    vals = [h.val_miou for h in result.history]
    assert result.stopped_early and result.epochs_run == result.best_epoch + 3
    assert result.best_val_miou == max(vals) > vals[-1]
    # the weights the model holds are the best epoch's: re-scoring gives its mIoU
    assert mean_iou(evaluate(model, val)) == pytest.approx(result.best_val_miou)


def test_schedule_steps_and_weight_decay():
    model = NET.build(seed=0)
    data = LabelledSet(_halves(5, 0))
    cfg = TrainConfig(epochs=2, steps_per_epoch=3, lr=1e-4, max_lr=1e-3, final_lr=1e-6)
    result = train(model, data, None, cfg, progress=False)
    # the one-cycle schedule is planned for exactly the steps that run
    assert result.total_steps == result.steps == len(result.lrs) == 6
    assert result.lrs[0] == pytest.approx(1e-4)
    assert max(result.lrs) == pytest.approx(1e-3, rel=0.05)
    assert result.lrs[-1] == pytest.approx(1e-6)
    # (1 - p) / (2 N) with p = 0.5 and N = 5 images
    assert result.weight_decay == pytest.approx(0.05)
    assert result.epochs_run == 2 and math.isnan(result.best_val_miou)
    assert result.to_dict()["history"][1]["epoch"] == 1


def test_default_steps_per_epoch_cover_the_set():
    cfg = TrainConfig(epochs=1, lr=1e-4, max_lr=1e-3, final_lr=1e-6)
    result = train(NET.build(), LabelledSet(_halves(9, 0)), None, cfg, progress=True)
    assert result.steps == 2  # ceil(9 / 8); also runs the progress bar


def test_same_seed_same_weights():
    data = LabelledSet(_halves(4, 0) + _halves(2, 1, SOURCE_PSEUDO))
    cfg = TrainConfig(epochs=1, steps_per_epoch=2, lr=1e-4, max_lr=1e-3, final_lr=1e-6, seed=4)
    torch.manual_seed(0)
    expected = torch.rand(2)
    torch.manual_seed(0)
    models = [NET.build(seed=0) for _ in range(3)]
    train(models[0], data, None, cfg, progress=False)
    train(models[1], data, None, cfg, progress=False)
    train(models[2], data, None, TrainConfig(**{**cfg.to_dict(), "seed": 5}), progress=False)
    assert torch.equal(torch.rand(2), expected)  # global RNG untouched
    a, b, c = (m.state_dict() for m in models)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["head.weight"], c["head.weight"])


def test_clear_errors():
    empty = LabelledSet(
        [Sample.from_labels(np.zeros((8, 8, 3), np.uint8), np.full((8, 8), IGNORE_INDEX))]
    )
    with pytest.raises(ValueError, match="no labelled pixel"):
        train(NET.build(), empty, None, FAST, progress=False)
    depth_net = ERFNetConfig(num_classes=2, in_channels=4, width=0.5).build()
    with pytest.raises(ValueError, match="lack depth"):
        train(depth_net, LabelledSet(_halves(2, 0)), None, FAST, progress=False)
    with pytest.raises(ValueError, match="validation set has no labelled pixel"):
        train(NET.build(), LabelledSet(_halves(2, 0)), empty, FAST, progress=False)


class _Stop(Exception):
    """Raised by a hook once it has seen where the batch is (meta tensors hold no data)."""


def _stop_on_meta(model, seen):
    def hook(module, args):
        seen.append(args[0].device)
        if args[0].device.type == "meta":
            raise _Stop

    return model.register_forward_pre_hook(hook)


def test_training_and_evaluation_run_where_the_model_is():
    model = NET.build(seed=0)
    data = LabelledSet(_halves(3, 0))
    cfg = TrainConfig(epochs=1, steps_per_epoch=1, lr=1e-4, max_lr=1e-3, final_lr=1e-6)
    seen = []
    handle = _stop_on_meta(model, seen)
    try:
        train(model, data, data, cfg, progress=False)
        assert set(seen) == {torch.device("cpu")}  # one step and one validation pass
        model.to("meta")
        with pytest.raises(_Stop):
            train(model, data, None, cfg, progress=False)
        assert seen[-1].type == "meta"
        with pytest.raises(_Stop):
            evaluate(model, data)
        assert seen[-1].type == "meta"
    finally:
        handle.remove()


def test_autocast_off_by_default_and_bf16_training_is_finite():
    assert TrainConfig().autocast is None
    data = LabelledSet(_halves(4, 0))
    dtypes = []
    model = NET.build(seed=0)
    handle = model.head.register_forward_hook(lambda m, a, out: dtypes.append(out.dtype))
    cfg = TrainConfig(
        epochs=2, steps_per_epoch=2, lr=1e-3, max_lr=1e-2, final_lr=1e-4, autocast="bfloat16"
    )
    result = train(model, data, data, cfg, progress=False)
    handle.remove()
    assert set(dtypes) == {torch.bfloat16}  # training steps and validation passes
    assert all(np.isfinite(h.train_loss) for h in result.history)
    assert 0 <= result.best_val_miou <= 1
    assert all(p.dtype == torch.float32 and torch.isfinite(p).all() for p in model.parameters())
    with pytest.raises(ValueError, match="autocast must be None"):
        TrainConfig(autocast="bf16")


# the first float16 steps overflow at GradScaler's initial scale and are skipped, as meant
@pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler.step\\(\\)` before")
def test_float16_training_scales_gradients():
    data = LabelledSet(_halves(2, 0))
    cfg = TrainConfig(
        epochs=1, steps_per_epoch=2, lr=1e-4, max_lr=1e-3, final_lr=1e-6, autocast="float16"
    )
    scales = []
    original = torch.amp.GradScaler.update

    def update(self, *args):
        scales.append(self.get_scale())
        original(self, *args)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(torch.amp.GradScaler, "update", update)
        result = train(NET.build(seed=0), data, None, cfg, progress=False)
    assert len(scales) == 2 and scales[0] == 2.0**16  # GradScaler's initial scale
    assert np.isfinite(result.history[0].train_loss)


def test_a_non_finite_loss_is_an_error():
    model = NET.build(seed=0)
    with torch.no_grad():
        model.head.bias.fill_(float("nan"))
    with pytest.raises(FloatingPointError, match="loss became nan at step 0; lower max_lr"):
        train(model, LabelledSet(_halves(2, 0)), None, FAST, progress=False)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU; none is visible here")
def test_training_on_cuda_is_seeded():
    data = LabelledSet(_halves(4, 0) + _halves(2, 1, SOURCE_PSEUDO))
    cfg = TrainConfig(epochs=1, steps_per_epoch=2, lr=1e-4, max_lr=1e-3, final_lr=1e-6, seed=4)
    models = [NET.build(seed=0, device="cuda") for _ in range(2)]
    for m in models:
        train(m, data, data, cfg, progress=False)
        assert next(m.parameters()).is_cuda
    a, b = (m.state_dict() for m in models)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_no_early_stop_during_the_warm_up():
    # A validation set of one class the model never gets wrong or right differently: the
    # mIoU never improves after the first epoch, so patience 1 would stop at epoch 2.
    data = LabelledSet(_halves(4, 0))
    val = LabelledSet(_halves(2, 3))
    base = TrainConfig(
        epochs=10, steps_per_epoch=1, lr=1e-6, max_lr=2e-6, final_lr=1e-6, patience=1, seed=0
    )
    kept = train(NET.build(seed=0), data, val, base, progress=False)
    free = train(
        NET.build(seed=0),
        data,
        val,
        TrainConfig(**{**base.to_dict(), "warmup_without_stopping": False}),
        progress=False,
    )
    warmup = math.ceil(base.pct_start * base.epochs)  # 3 epochs of warm-up
    assert free.epochs_run < warmup
    assert kept.epochs_run == warmup + base.patience  # patience counted from the peak on


def test_plateau_schedule_drops_the_rate_at_each_plateau_and_stops_after_the_last():
    # As above, the validation mIoU never improves after the first epoch: each plateau
    # lasts ``patience`` epochs after the warm-up, then the rate drops tenfold; the third
    # plateau (after plateau_drops = 2 drops) ends the run, far within its budget.
    data = LabelledSet(_halves(4, 0))
    val = LabelledSet(_halves(2, 3))
    cfg = TrainConfig(
        schedule="plateau",
        epochs=30,
        steps_per_epoch=1,
        lr=1e-6,
        max_lr=2e-6,
        warmup_steps=2,
        patience=2,
        plateau_drops=2,
        seed=0,
    )
    result = train(NET.build(seed=0), data, val, cfg, progress=False)
    assert result.stopped_early and result.steps == 8 and result.total_steps == 30
    expected = [1e-6, 1.5e-6, 2e-6, 2e-6, 2e-7, 2e-7, 2e-8, 2e-8]
    assert list(result.lrs) == pytest.approx(expected, rel=1e-9)
    assert [h.lr for h in result.history] == pytest.approx(expected, rel=1e-9)


def _scripted_validation(monkeypatch, scores):
    """Make the trainer's validation return ``scores`` one after another."""
    from semial.training import trainer

    values = iter(scores)
    monkeypatch.setattr(trainer, "mean_iou", lambda conf: next(values))


@pytest.mark.parametrize("keep", ["best", "last_plateau"])
def test_keep_chooses_among_the_whole_run_or_the_last_plateau(monkeypatch, keep):
    # A lucky validation at the peak rate (0.9, epoch 1) beats every one after the drop
    # (epochs 4-5); patience 2 drops the rate after epoch 3 and stops after epoch 5.
    scores = [0.3, 0.9, 0.5, 0.4, 0.6, 0.7]
    data = LabelledSet(_halves(4, 0))
    val = LabelledSet(_halves(2, 1))
    cfg = TrainConfig(
        schedule="plateau",
        epochs=20,
        steps_per_epoch=1,
        lr=1e-3,
        max_lr=1e-2,
        warmup_steps=0,
        patience=2,
        plateau_drops=1,
        keep=keep,
        seed=0,
    )
    _scripted_validation(monkeypatch, scores)
    model = NET.build(seed=0)
    result = train(model, data, val, cfg, progress=False)
    assert result.epochs_run == 6 and [h.val_miou for h in result.history] == scores
    assert result.history[4].lr == pytest.approx(1e-3)  # the drop came after epoch 3
    assert result.run_best_epoch == 1
    if keep == "best":
        assert (result.best_epoch, result.best_val_miou) == (1, 0.9)
        assert result.run_best_state is None
        return
    assert (result.best_epoch, result.best_val_miou) == (5, 0.7)
    # the same run under keep="best" kept what run_best_state holds, and other weights
    _scripted_validation(monkeypatch, scores)
    other = NET.build(seed=0)
    train(other, data, val, replace(cfg, keep="best"), progress=False)
    held, kept, best = result.run_best_state, model.state_dict(), other.state_dict()
    assert all(torch.equal(held[k], best[k]) for k in best)
    assert not all(torch.equal(kept[k], best[k]) for k in best)
    assert "run_best_state" not in result.to_dict()


def test_keep_last_plateau_is_the_run_best_when_the_plateau_holds_it(monkeypatch):
    scores = [0.3, 0.5, 0.4, 0.45, 0.8, 0.6, 0.7]  # the best (0.8) after the drop
    _scripted_validation(monkeypatch, scores)
    cfg = TrainConfig(
        schedule="plateau",
        epochs=20,
        steps_per_epoch=1,
        warmup_steps=0,
        patience=2,
        plateau_drops=1,
        keep="last_plateau",
        seed=0,
    )
    result = train(
        NET.build(seed=0),
        LabelledSet(_halves(4, 0)),
        LabelledSet(_halves(2, 1)),
        cfg,
        progress=False,
    )
    assert result.epochs_run == 7
    assert (result.best_epoch, result.run_best_epoch, result.best_val_miou) == (4, 4, 0.8)
    assert result.run_best_state is None  # kept: nothing else to hold


def test_keep_must_be_a_known_rule():
    with pytest.raises(ValueError, match="keep must be best or last_plateau"):
        TrainConfig(keep="latest")


def test_plateau_schedule_learns_and_stops_at_its_budget_at_the_latest():
    model = NET.build(seed=0)
    data = LabelledSet(_halves(6, 0) + _halves(2, 1, SOURCE_PSEUDO))
    val = LabelledSet(_halves(4, 2))
    cfg = TrainConfig(
        schedule="plateau",
        epochs=8,
        steps_per_epoch=3,
        lr=2e-3,
        max_lr=1e-2,
        warmup_steps=3,
        patience=8,
        augment=False,
    )
    result = train(model, data, val, cfg, progress=False)
    assert result.steps == result.total_steps == 24 and not result.stopped_early
    assert max(result.lrs) == pytest.approx(1e-2) and result.best_val_miou > 0.4


def test_class_weights_favour_rare_classes_with_a_mean_pixel_weight_of_one():
    from semial.training.trainer import class_weights

    labels = np.zeros((10, 10), np.uint8)
    labels[:1, :4] = 1  # 4 % class 1, 96 % class 0, class 2 absent
    labels[9, 9] = IGNORE_INDEX
    data = LabelledSet([Sample.from_labels(np.zeros((10, 10, 3), np.uint8), labels)])
    assert class_weights(data, 3, "none") is None
    w = class_weights(data, 3, "inverse_sqrt")
    freq = np.array([95, 4, 0]) / 99
    assert w[1] / w[0] == pytest.approx(np.sqrt(95 / 4), rel=1e-5)
    assert float((w * freq).sum()) == pytest.approx(1.0, rel=1e-5)
    # The loss weighs each pixel by its class: a wrong class-1 pixel costs w[1] / w[0] more.
    logits = torch.zeros(1, 3, 1, 2)
    y = torch.tensor([[[0, 1]]])
    src = torch.full((1, 1, 2), SOURCE_HUMAN, dtype=torch.uint8)
    loss = weighted_cross_entropy(logits, y, src, 1.0, 1.0, torch.tensor(w))
    assert loss.item() == pytest.approx(np.log(3.0), rel=1e-5)  # uniform logits: CE log 3


@pytest.mark.parametrize(
    ("autocast", "channels_last"), [(None, False), (None, True), ("bfloat16", True)]
)
def test_each_precision_and_layout_gives_the_same_weights_run_to_run(autocast, channels_last):
    data = LabelledSet(_halves(4, 0))
    cfg = TrainConfig(
        epochs=2,
        steps_per_epoch=2,
        lr=1e-3,
        max_lr=1e-2,
        final_lr=1e-4,
        autocast=autocast,
        channels_last=channels_last,
    )
    models = [NET.build(seed=0) for _ in range(2)]
    results = [train(m, data, data, cfg, progress=False) for m in models]
    a, b = (m.state_dict() for m in models)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert results[0].history == results[1].history
    layout = torch.channels_last if channels_last else torch.contiguous_format
    assert models[0].head.weight.is_contiguous(memory_format=layout)


def test_channels_last_changes_the_layout_not_the_arithmetic():
    from semial.model.device import memory_format
    from semial.model.erfnet import network_inputs

    data = LabelledSet(_halves(4, 0))
    model = NET.build(seed=0).eval()
    x = network_inputs(np.stack([s.rgb for s in data]))
    with torch.no_grad():
        memory_format(model, False)
        nchw = model(x)
        memory_format(model, True)
        nhwc = model(x.contiguous(memory_format=torch.channels_last))
    torch.testing.assert_close(nhwc, nchw, rtol=1e-4, atol=1e-4)  # other float sums only
    losses = []
    for cl in (False, True):
        cfg = TrainConfig(epochs=1, steps_per_epoch=2, lr=1e-4, max_lr=1e-3, channels_last=cl)
        result = train(NET.build(seed=0), data, None, cfg, progress=False)
        losses.append(result.history[0].train_loss)
    # Two steps of training add up the layouts' rounding differences; on an AVX2 CPU
    # (no AVX-512) the losses differed by 4e-4 relative, on one with AVX-512 by less than 1e-4.
    assert losses[0] == pytest.approx(losses[1], rel=1e-3)


def test_frozen_blocks_keep_their_pretrained_weights_and_statistics():
    data = LabelledSet(_halves(6, 0))
    model = NET.build(seed=0)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    cfg = TrainConfig(epochs=2, steps_per_epoch=3, lr=1e-3, max_lr=1e-2, frozen_blocks=7)
    train(model, data, data, cfg, progress=False)
    after = model.state_dict()
    frozen = [k for k in after if k.startswith("encoder.") and int(k.split(".")[1]) < 7]
    trained = [k for k in after if k not in frozen and after[k].is_floating_point()]
    assert frozen and all(torch.equal(after[k], before[k]) for k in frozen)  # BN stats too
    assert all(not torch.equal(after[k], before[k]) for k in trained if k.endswith("weight"))
    assert all(p.requires_grad for p in model.parameters())  # restored for the next user
    with pytest.raises(ValueError, match="frozen_blocks must be in 0..16"):
        TrainConfig(frozen_blocks=17)


def test_prepared_validation_batches_score_as_the_set():
    data = LabelledSet(_halves(5, 3))
    model = NET.build(seed=1)
    batches = evaluation_batches(data, torch.device("cpu"), batch_size=2)
    assert [len(labels) for _, labels in batches] == [2, 2, 1]
    np.testing.assert_array_equal(evaluate(model, batches), evaluate(model, data, batch_size=2))


def test_a_schedule_in_passes_gives_a_larger_set_proportionally_more_steps_per_validation():
    # validate every max(20 steps, 2 passes), budget max(2000 steps, 150 passes), batch 8:
    # the patience before a rate drop (5 epochs) is 10 passes above 80 images
    cfg = TrainConfig(epochs=100, steps_per_epoch=20, passes_per_epoch=2.0, budget_passes=150)
    assert cfg.plan(40) == (100, 20)  # 2 passes are 10 steps, under the floor
    assert cfg.plan(80) == (100, 20)
    assert cfg.plan(160) == (75, 40)  # 3000 steps: 150 passes
    assert cfg.plan(320) == (75, 80)  # 6000 steps: 150 passes
    for n in (160, 320):
        epochs, steps = cfg.plan(n)
        assert 5 * steps * 8 / n == pytest.approx(10.0)  # patience 5 = 10 passes
        assert epochs * steps * 8 / n >= 150
    # off (the default): the same epochs whatever the size
    old = TrainConfig(epochs=100, steps_per_epoch=20)
    assert old.plan(40) == old.plan(320) == (100, 20)
    with pytest.raises(ValueError, match="passes_per_epoch"):
        TrainConfig(passes_per_epoch=-1.0)


def test_training_runs_the_planned_epochs_of_a_schedule_in_passes():
    # 12 images, batch 4, an epoch of at least 2 passes = 6 steps; budget 4 passes = 12
    # steps = 2 epochs although epochs=1
    cfg = replace(
        FAST,
        epochs=1,
        batch_size=4,
        human_per_batch=4,
        steps_per_epoch=1,
        passes_per_epoch=2.0,
        budget_passes=4.0,
    )
    result = train(NET.build(seed=0), LabelledSet(_halves(12, 0)), None, cfg, progress=False)
    assert result.steps == result.total_steps == 12 and result.epochs_run == 2
