"""The optional extras of pyproject.toml: each part is imported only where it is used, and
its absence is an ImportError that names the extra to install."""

import sys
import tomllib
from pathlib import Path

import pytest
from rich.console import Console

from semial.campaign.tracking import TensorBoardLog
from semial.sweep.runner import _start_ray
from sim3d.lasread import read_las_file
from sim3d.viz import _import_meshcat

REPO = Path(__file__).resolve().parents[1]
EXTRAS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]


def test_all_names_every_optional_part_and_dev_installs_it():
    parts = {"ray", "viz", "las", "tensorboard"}
    assert parts <= EXTRAS.keys()
    assert EXTRAS["all"] == [f"semial[{','.join(sorted(parts, key=list(EXTRAS).index))}]"]
    assert any(r.startswith("semial[all,") for r in EXTRAS["dev"])


@pytest.mark.parametrize(
    ("module", "extra", "call"),
    [
        ("ray", "ray", lambda tmp: _start_ray(None, Console(quiet=True))),
        ("meshcat", "viz", lambda tmp: _import_meshcat()),
        ("laspy", "las", lambda tmp: read_las_file(tmp / "cloud.las")),
        (
            "torch.utils.tensorboard",
            "tensorboard",
            lambda tmp: TensorBoardLog(tmp).on_start(None, None, 0),
        ),
    ],
)
def test_a_missing_extra_is_an_import_error_naming_it(monkeypatch, tmp_path, module, extra, call):
    monkeypatch.setitem(sys.modules, module, None)  # import of it now fails
    with pytest.raises(ImportError, match=rf"pip install 'semial\[{extra}\]'"):
        call(tmp_path)
