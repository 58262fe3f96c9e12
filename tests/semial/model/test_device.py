"""Tests of semial.model.device: device resolution, host-to-device copies, autocast and the
CUDA determinism switch."""

import contextlib
import os

import numpy as np
import pytest
import torch

import semial.model.device as device_module
from semial.model.device import (
    DeviceError,
    autocast_context,
    autocast_of,
    check_autocast,
    device_info,
    memory_format,
    model_device,
    native_bfloat16,
    reproducible,
    resolve_device,
    resolve_precision,
    to_device,
)
from semial.model.erfnet import ERFNetConfig

needs_cuda = pytest.mark.skipif(
    not torch.cuda.is_available(), reason="needs a CUDA GPU; none is visible here"
)


def _fake_cuda(monkeypatch, built=True, count=1, current=0):
    """Pretend about what CUDA this torch has; only the queries resolve_device makes."""
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: built)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: count)
    monkeypatch.setattr(torch.cuda, "current_device", lambda: current)


def test_cpu_and_auto_without_cuda(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(" CPU ") == torch.device("cpu")
    assert resolve_device(torch.device("cpu")) == torch.device("cpu")
    _fake_cuda(monkeypatch, built=False, count=0)
    assert resolve_device("auto") == torch.device("cpu")
    _fake_cuda(monkeypatch, built=True, count=0)
    assert resolve_device("auto") == torch.device("cpu")


def test_cuda_without_cuda_names_what_is_missing(monkeypatch):
    _fake_cuda(monkeypatch, built=False, count=0)
    with pytest.raises(DeviceError, match="CPU-only build; install the CUDA build of torch"):
        resolve_device("cuda")
    _fake_cuda(monkeypatch, built=True, count=0)
    with pytest.raises(DeviceError, match="sees no GPU: check nvidia-smi"):
        resolve_device("cuda:0")


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_really_missing_here():
    with pytest.raises(DeviceError, match="asks for CUDA"):
        resolve_device("cuda")
    assert resolve_device("auto") == torch.device("cpu")


def test_cuda_indices(monkeypatch):
    _fake_cuda(monkeypatch, count=2, current=1)
    assert resolve_device("auto") == torch.device("cuda", 1)
    assert resolve_device("cuda") == torch.device("cuda", 1)  # with its index, always
    assert resolve_device("cuda:0") == torch.device("cuda", 0)
    assert resolve_device(torch.device("cuda", 1)) == torch.device("cuda", 1)
    with pytest.raises(DeviceError, match=r"GPU 2, but only 2 GPU\(s\).*cuda:0\.\.cuda:1"):
        resolve_device("cuda:2")


@pytest.mark.parametrize("bad", ["gpu", "cuda:x", "cuda0", "", "mps", "meta"])
def test_bad_device_strings_say_what_is_allowed(bad):
    with pytest.raises(DeviceError, match="use auto, cpu, cuda or cuda:N"):
        resolve_device(bad)


def test_a_device_is_a_string_or_torch_device():
    with pytest.raises(DeviceError, match="must be a string"):
        resolve_device(0)


def test_a_bad_device_fails_before_the_network_is_built(monkeypatch):
    built = []
    monkeypatch.setattr("semial.model.erfnet.ERFNet.__init__", lambda *a: built.append(1))
    _fake_cuda(monkeypatch, built=False, count=0)
    with pytest.raises(DeviceError, match="CPU-only build"):
        ERFNetConfig().build(device="cuda")
    assert built == []


def test_to_device_keeps_dtype_and_places():
    a = np.arange(6, dtype=np.uint8).reshape(2, 3)[:, ::-1]  # not contiguous
    t = to_device(a, torch.device("cpu"))
    assert t.dtype == torch.uint8 and t.device.type == "cpu" and not t.is_pinned()
    np.testing.assert_array_equal(t.numpy(), a)
    m = to_device(np.zeros((2, 2), np.float32), torch.device("meta"))
    assert m.device.type == "meta" and m.dtype == torch.float32


def test_model_device():
    assert model_device(ERFNetConfig(width=0.5).build()) == torch.device("cpu")
    with pytest.raises(ValueError, match="no parameters"):
        model_device(torch.nn.ReLU())


def test_autocast_names():
    check_autocast(None)
    check_autocast("bfloat16")
    with pytest.raises(ValueError, match=r"None \(float32\) or one of \['bfloat16', 'float16'\]"):
        check_autocast("fp16")
    assert isinstance(autocast_context(torch.device("cpu"), None), contextlib.nullcontext)
    with autocast_context(torch.device("cpu"), "bfloat16"):
        y = torch.nn.functional.conv2d(torch.rand(1, 1, 4, 4), torch.rand(1, 1, 3, 3))
    assert y.dtype == torch.bfloat16


def test_reproducible_switches_only_for_cuda_and_restores(monkeypatch):
    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    before = torch.are_deterministic_algorithms_enabled()
    with reproducible(torch.device("cpu")):
        assert torch.are_deterministic_algorithms_enabled() == before
    # these are process flags only: no CUDA call is made, so a cuda device object will do
    torch.backends.cudnn.benchmark = True
    try:
        with reproducible(torch.device("cuda", 0)):
            assert torch.are_deterministic_algorithms_enabled()
            assert torch.is_deterministic_algorithms_warn_only_enabled()
            assert not torch.backends.cudnn.benchmark
            assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
        assert torch.are_deterministic_algorithms_enabled() == before
        assert torch.backends.cudnn.benchmark
    finally:
        torch.backends.cudnn.benchmark = False


def test_device_info_is_plain_data():
    info = device_info(torch.device("cpu"))
    assert info["device"] == "cpu" and info["name"] == "cpu"
    assert info["torch"] == torch.__version__ and info["threads"] == torch.get_num_threads()
    assert info["cuda"] == (torch.version.cuda or "")


@needs_cuda
def test_cuda_for_real():
    dev = resolve_device("cuda")
    assert dev.index is not None
    t = to_device(np.arange(4, dtype=np.uint8), dev)
    assert t.device == dev and t.dtype == torch.uint8
    assert t.cpu().tolist() == [0, 1, 2, 3]
    assert device_info(dev)["name"] == torch.cuda.get_device_name(dev)


def test_the_model_stack_imports_nothing_else():
    """semial.model uses no other semial package, and model + training + metrics run where
    only torch, numpy, opencv and rich exist (as scripts/device_check.py needs): of sim3d
    only its stdlib-only file and error helpers."""
    import subprocess
    import sys

    code = (
        "import sys, semial.model; a = sorted(m for m in sys.modules if m.startswith('semial'));"
        "import semial.training, semial.metrics;"
        "s = sorted(m for m in sys.modules if m.startswith('sim3d'));"
        "b = {m.split('.')[0] for m in sys.modules};"
        "print(a); print(s); print(sorted({'open3d', 'ompl', 'meshcat', 'scipy', 'numba'} & b))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    model_modules, sim3d_modules, heavy = out.stdout.splitlines()
    assert all(m == "semial" or m.startswith("semial.model") for m in eval(model_modules))
    assert set(eval(sim3d_modules)) <= {"sim3d", "sim3d.errors", "sim3d.files"}
    assert heavy == "[]"


def test_precision_auto_follows_the_cpus_bfloat16_instructions(monkeypatch):
    cpu = torch.device("cpu")
    for flags, expected in (
        ({"avx512_bf16"}, "bfloat16"),
        ({"amx_bf16"}, "bfloat16"),
        (set(), "float32"),
    ):
        monkeypatch.setattr(device_module, "_cpu_flags", lambda flags=flags: {"sse2", *flags})
        assert native_bfloat16(cpu) == (expected == "bfloat16")
        assert resolve_precision("auto", cpu) == expected
        assert resolve_precision("float32", cpu) == "float32"  # asked for: kept
        assert resolve_precision("bfloat16", cpu) == "bfloat16"
    with pytest.raises(ValueError, match="precision must be one of auto, float32, bfloat16"):
        resolve_precision("fp16", cpu)
    assert autocast_of("float32") is None and autocast_of("bfloat16") == "bfloat16"
    with pytest.raises(ValueError, match="resolve the precision first"):
        autocast_of("auto")


def test_the_cpu_flags_are_read_from_this_machine():
    flags = device_module._cpu_flags()
    if os.path.exists("/proc/cpuinfo"):
        assert flags and all(isinstance(f, str) for f in flags)


def test_memory_format_puts_the_model_in_the_layout_asked_for():
    model = ERFNetConfig(num_classes=3, width=0.5).build()
    params = list(model.parameters())
    assert memory_format(model, True) == torch.channels_last
    assert model.head.weight.is_contiguous(memory_format=torch.channels_last)
    assert memory_format(model, False) == torch.contiguous_format
    assert model.head.weight.is_contiguous()
    assert all(a is b for a, b in zip(params, model.parameters(), strict=True))  # same objects
