"""Arrays of a run on disk: a damaged file is named, whatever the damage."""

import numpy as np

from semial.storage.arrays import DamagedFileError, read_arrays


def test_a_flipped_bit_in_saved_arrays_is_named_never_a_traceback(tmp_path):
    """zipfile, zlib and numpy's header parser raise many types for one flipped bit
    (zlib.error, TokenError, NotImplementedError were found): all are the file's error."""
    good = tmp_path / "good.npz"
    np.savez_compressed(good, labels=np.arange(600, dtype=np.uint8).reshape(20, 30))
    data = good.read_bytes()
    for k in range(len(data)):
        bad = bytearray(data)
        bad[k] ^= 1 << (k % 8)
        path = tmp_path / "bad.npz"
        path.write_bytes(bytes(bad))
        try:
            read_arrays(path)
        except DamagedFileError as err:
            assert str(path) in str(err)
