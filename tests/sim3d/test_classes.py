"""Class tables and class files: own classes with their label ids."""

import json

import numpy as np
import pytest

from sim3d.classes import (
    DEFAULT_CLASSES,
    IGNORE,
    POTSDAM,
    class_file_from_dict,
    read_class_file,
)

OWN_TOML = """
ignore = 0
ignore_colour = [10, 10, 10]

[[classes]]
name = "ground"
id = 1
colour = [128, 128, 128]
town = ["impervious", "low_vegetation"]

[[classes]]
name = "building"
id = 2
colour = [200, 0, 0]
town = ["building"]

[[classes]]
name = "vegetation"
id = 7
colour = [0, 160, 0]
town = ["tree"]
"""


def test_default_classes_are_potsdam_with_ids_in_its_order():
    assert DEFAULT_CLASSES.table == POTSDAM
    assert DEFAULT_CLASSES.ids == (0, 1, 2, 3, 4, 5) and DEFAULT_CLASSES.ignore == IGNORE
    assert DEFAULT_CLASSES.is_identity
    ids = np.array([[0, 5, 255]], np.uint8)
    np.testing.assert_array_equal(DEFAULT_CLASSES.decode(ids), ids)


def test_toml_and_json_class_files_read_alike(tmp_path):
    (tmp_path / "own.toml").write_text(OWN_TOML)
    own = read_class_file(tmp_path / "own.toml")
    (tmp_path / "own.json").write_text(json.dumps(own.to_dict()))
    assert read_class_file(tmp_path / "own.json") == own
    assert own.table.names == ("ground", "building", "vegetation")
    assert own.table.colours == ((128, 128, 128), (200, 0, 0), (0, 160, 0))
    assert own.ids == (1, 2, 7) and own.ignore == 0 and own.ignore_colour == (10, 10, 10)
    assert not own.is_identity


def test_label_ids_decode_to_table_rows(tmp_path):
    (tmp_path / "own.toml").write_text(OWN_TOML)
    own = read_class_file(tmp_path / "own.toml")
    ids = np.array([[1, 2, 7], [0, 9, 7]], np.uint16)
    out = own.decode(ids, nodata=9)
    np.testing.assert_array_equal(out, [[0, 1, 2], [IGNORE, IGNORE, 2]])
    assert out.dtype == np.uint8
    with pytest.raises(ValueError, match=r"holds ids 3 \(1 px\), 300 \(2 px\) outside the table"):
        own.decode(np.array([3, 300, 300, 1]))


def test_town_classes_map_to_own_classes(tmp_path):
    (tmp_path / "own.toml").write_text(OWN_TOML)
    own = read_class_file(tmp_path / "own.toml")
    town = np.array([[0, 1, 2, 3, 4, 5, 255]], np.uint8)  # Potsdam ids
    np.testing.assert_array_equal(own.from_town(town), [[0, 1, 0, 2, IGNORE, IGNORE, IGNORE]])


@pytest.mark.parametrize(
    "data, message",
    [
        ({"classes": []}, "'classes' must be a non-empty list"),
        ({"classes": [{"name": "a", "id": 1}]}, r"classes\[0\]: missing \['colour'\]"),
        ({"classes": [{"name": "a", "id": 255, "colour": [1, 2, 3]}]}, r"id must be .* 0..254"),
        ({"classes": [{"name": "a", "id": 1, "colour": [1, 2]}]}, r"colour must be \[r, g, b\]"),
        (
            {"ignore": 1, "classes": [{"name": "a", "id": 1, "colour": [1, 2, 3]}]},
            "ignore id 1 is also the id of a class",
        ),
        (
            {"classes": [{"name": "a", "id": 1, "colour": [0, 0, 0]}]},
            "ignore_colour .* is also a class's colour",
        ),
        (
            {"classes": [{"name": "a", "id": 1, "colour": [1, 2, 3], "town": ["road"]}]},
            r"town must list classes of a generated town",
        ),
        (
            {
                "classes": [
                    {"name": "a", "id": 1, "colour": [1, 2, 3]},
                    {"name": "a", "id": 2, "colour": [4, 5, 6]},
                ]
            },
            "class names must differ; repeated: a",
        ),
        ({"classes": [{"name": "a", "id": 1, "colour": [1, 2, 3]}], "k": 1}, "unknown keys"),
    ],
)
def test_bad_class_files_are_refused_naming_the_key(data, message):
    with pytest.raises(ValueError, match=message):
        class_file_from_dict(data, "own.toml")


def test_unreadable_class_file(tmp_path):
    (tmp_path / "bad.toml").write_text("[[classes]\n")
    with pytest.raises(ValueError, match="bad.toml is not valid TOML"):
        read_class_file(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="cannot read the class file"):
        read_class_file(tmp_path / "missing.toml")
