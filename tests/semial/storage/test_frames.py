"""The frame store: numbering, capture order, round trip, damaged files, dropping missions."""

import numpy as np
import pytest

from semial.storage.frames import FrameStore, FrameStoreError
from sim3d.camera import camera_pose
from sim3d.errors import UserError


def frame(value: int, h: int = 4, w: int = 5):
    """Arrays of one frame whose contents all derive from ``value``."""
    rgb = np.full((h, w, 3), value, np.uint8)
    depth = np.full((h, w), float(value), np.float32)
    depth[0, 0] = np.nan  # an invalid pixel survives the round trip
    labels = np.full((h, w), value % 6, np.uint8)
    labels[-1, -1] = 255
    pred = np.full((h, w), (value + 1) % 6, np.uint8)
    pose = camera_pose(float(value), 2.0, 30.0)
    return rgb, depth, labels, pred, pose


def test_frames_are_numbered_per_mission_and_read_back_exactly(tmp_path):
    store = FrameStore(tmp_path / "frames")
    assert store.keys() == []
    keys = [
        store.add(0, "waypoint", *frame(1)),
        store.add(0, "stream", *frame(2)),
        store.add(1, "waypoint", *frame(3)),
        store.add(0, "waypoint", *frame(4)),
    ]
    assert keys == ["mission_00/0000", "mission_00/0001", "mission_01/0000", "mission_00/0002"]
    assert (tmp_path / "frames" / "mission_01" / "0000.npz").is_file()
    # capture order within a mission, missions in order
    assert store.keys() == [
        "mission_00/0000",
        "mission_00/0001",
        "mission_00/0002",
        "mission_01/0000",
    ]
    assert store.keys(mission=1) == ["mission_01/0000"]
    assert store.keys(kind="stream") == ["mission_00/0001"]
    assert store.keys(mission=0, kind="waypoint") == ["mission_00/0000", "mission_00/0002"]

    f = store.load("mission_00/0002")
    assert (f.key, f.mission, f.kind) == ("mission_00/0002", 0, "waypoint")
    rgb, depth, labels, pred, pose = frame(4)
    np.testing.assert_array_equal(f.rgb, rgb)
    np.testing.assert_array_equal(f.depth, depth)  # NaN where invalid, equal elsewhere
    np.testing.assert_array_equal(f.labels, labels)
    np.testing.assert_array_equal(f.pred, pred)
    np.testing.assert_array_equal(f.pose, pose)
    assert f.rgb.dtype == np.uint8 and f.depth.dtype == np.float32
    assert store.load("mission_01/0000").mission == 1


def test_missions_sort_by_number(tmp_path):
    store = FrameStore(tmp_path)
    for m in (10, 2):
        store.add(m, "waypoint", *frame(m))
    assert store.keys() == ["mission_02/0000", "mission_10/0000"]


def test_bad_kind_missing_and_damaged_frames(tmp_path):
    store = FrameStore(tmp_path)
    with pytest.raises(ValueError, match="frame kind must be one of"):
        store.add(0, "sideways", *frame(1))
    assert not (tmp_path / "mission_00").exists()  # refused before anything is written
    with pytest.raises(FrameStoreError, match=f"no stored frame mission_00/0007 in {tmp_path}"):
        store.load("mission_00/0007")
    key = store.add(0, "waypoint", *frame(1))
    path = tmp_path / "mission_00" / "0000.npz"
    path.write_bytes(path.read_bytes()[:40])  # cut off, as by a full disk
    with pytest.raises(FrameStoreError, match=f"stored frame {path} is damaged.*--force"):
        store.load(key)
    np.savez(path, rgb=np.zeros((2, 2, 3), np.uint8))  # a valid npz that lacks arrays
    with pytest.raises(FrameStoreError, match=f"stored frame {path} is damaged"):
        store.load(key)
    assert issubclass(FrameStoreError, UserError)


def test_drop_missions_from_removes_later_missions_and_cut_off_writes(tmp_path):
    store = FrameStore(tmp_path)
    for m in range(3):
        store.add(m, "waypoint", *frame(m))
        store.add(m, "stream", *frame(m + 10))
    (tmp_path / "mission_00" / ".0002.npz.abc.tmp").write_bytes(b"half")
    (tmp_path / "notes.txt").write_text("not a mission")
    store.drop_missions_from(1)
    assert store.keys() == ["mission_00/0000", "mission_00/0001"]
    assert sorted(p.name for p in (tmp_path / "mission_00").iterdir()) == ["0000.npz", "0001.npz"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mission_00", "notes.txt"]
    # the next frame of mission 1 starts again at 0000
    assert store.add(1, "waypoint", *frame(5)) == "mission_01/0000"
