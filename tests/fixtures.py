"""Small hand-made scenes shared by tests (import as ``tests.fixtures``)."""

import base64
import re

import numpy as np
import umsgpack

from sim3d.classes import IGNORE
from sim3d.scene import Scene


def make_scene(h=20, w=30, gsd=0.5) -> Scene:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 0] = np.arange(w, dtype=np.uint8)[None]
    dsm = np.zeros((h, w), np.float32)
    dsm[5:10, 5:10] = 12.0
    labels = np.zeros((h, w), np.uint8)
    labels[5:10, 5:10] = 1
    labels[0, 0] = IGNORE
    return Scene(rgb, dsm, labels, gsd, name="tiny")


def decode_commands(html: str) -> dict[str, dict]:
    """The meshcat commands inlined in an exported page, by (command type, path)."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
    return {(c["type"], c["path"]): c for c in cmds}
