"""The cache listing and its clearing, on a cache of its own: a scene built from a recipe and
pre-trained models (pre-training faked), what each entry says it is, and that nothing but
entries is ever removed."""

import fcntl

import pytest
import torch

import semial.pretrain as pretrain_module
from semial.cache import cache_entries, clear_cache
from semial.pretrain import PretrainConfig, pretrained_checkpoint
from sim3d.recipes import resolve_scene
from tests.fixtures import make_scene

TINY = '[town]\nsize_m = 100\ngsd = 1.0\nseed = 5\nstyle = "target"\n'


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """A cache folder with one built scene, a cpu model pre-trained (faked) at 1 and at 2
    threads, and a folder of someone else's; returns its path."""
    root = tmp_path / "cache"
    monkeypatch.setenv("SEMIAL_CACHE", str(root))

    def fake(preset, scene, **kwargs):
        model = preset.build(scene.classes.num_classes, seed=0)
        return model, {"scene": scene.name, "epochs_run": 1, "best_val_miou": 0.25}

    monkeypatch.setattr(pretrain_module, "pretrain", fake)
    (tmp_path / "tiny.toml").write_text(TINY)
    resolve_scene(tmp_path / "tiny.toml")
    source = make_scene(h=80, w=80).save(tmp_path / "source")
    config = PretrainConfig(scene=str(source), crop_size=32, num_train=2, num_val=1)
    threads = torch.get_num_threads()
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            pretrained_checkpoint("cpu", config, 48, 90.0, progress=False)
    finally:
        torch.set_num_threads(threads)
    (root / "gate-progress").mkdir()
    (root / "gate-progress" / "row.json").write_text("{}")  # not semial's: never touched
    return root


def test_the_cache_lists_each_scene_and_model_with_what_it_is(cache):
    entries = cache_entries()
    assert [e.kind for e in entries] == ["scene", "model", "model"]
    scene = entries[0]
    assert scene.path.parent == cache / "scenes" and scene.path.name.startswith("tiny-")
    assert scene.about == "recipe tiny: 100 x 100 px at 1 m/px (100 x 100 m), target style"
    assert scene.size_bytes == sum(p.stat().st_size for p in scene.path.iterdir())
    # one model per thread count: the key holds it (the weights differ with it)
    models = sorted(e.about for e in entries[1:])
    assert models == [
        f"cpu model pre-trained on tiny: 48 px camera, 32 px crops, 90.0 deg, float32, {n} "
        "threads on cpu, val mIoU 0.250"
        for n in (1, 2)
    ]
    assert all(e.size_bytes == e.path.stat().st_size > 0 for e in entries[1:])


def test_a_damaged_model_says_so(cache):
    model = next((cache / "models").glob("pretrained-*.pt"))
    model.write_bytes(model.read_bytes()[:100])
    about = [e.about for e in cache_entries() if e.path == model]
    assert about[0].startswith("damaged: ") and str(model) in about[0]


def test_clearing_removes_the_entries_and_nothing_else(cache):
    entries = cache_entries()
    lock = entries[1].path.with_name(entries[1].path.name + ".lock")
    with open(lock, "a") as held:  # another process is building this entry right now
        fcntl.flock(held, fcntl.LOCK_EX)
        removed, skipped = clear_cache(entries)
    assert skipped == [entries[1]] and removed == [entries[0], entries[2]]
    assert cache_entries() == [entries[1]]
    assert (cache / "gate-progress" / "row.json").read_text() == "{}"
    assert lock.is_file()  # the locks stay: a process may be waiting on one
    clear_cache(cache_entries())
    assert cache_entries() == [] and (cache / "gate-progress" / "row.json").is_file()


def test_an_empty_or_missing_cache_lists_nothing(tmp_path):
    assert cache_entries(tmp_path / "nowhere") == []
