"""Arrays of a run on disk: the ``.npz`` files that maps, paths, labels, histories and
replay buffers are kept in, read whole and with a clear error when a crash left one short."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim3d.errors import UserError

__all__ = ["DamagedFileError", "read_arrays"]


class DamagedFileError(UserError, ValueError):
    """A stored file cannot be read: truncated, or not what its name says."""


def read_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` file ``path``; a damaged or truncated file (a crash can
    leave any file short) is a DamagedFileError naming it."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except Exception as err:  # zipfile, zlib and numpy's header parser raise many types
        raise DamagedFileError(
            f"{path} is damaged ({err}); the run cannot be read from it. Restore the file, "
            "or start over with --force"
        ) from None
