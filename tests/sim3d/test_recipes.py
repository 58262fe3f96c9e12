"""Scene recipes: lookup by name or file, refusal of damaged recipes, the content-keyed cache."""

import numpy as np
import pytest

import sim3d.recipes as recipes
import sim3d.town
from sim3d.recipes import (
    SCENES_DIR,
    available_recipes,
    cache_dir,
    check_scene,
    load_recipe,
    resolve_scene,
)
from sim3d.scene import Scene, SceneError
from tests.fixtures import make_scene

TINY = """description = "{description}"

[town]
size_m = 100
gsd = 1.0
seed = {seed}
style = "target"
"""


def tiny_recipe(folder, name="tiny", seed=5, description="a tiny town"):
    path = folder / f"{name}.toml"
    path.write_text(TINY.format(seed=seed, description=description))
    return path


@pytest.fixture
def builds(monkeypatch, tmp_path):
    """A fresh cache in tmp_path; returns the list of recipe names built (not loaded)."""
    monkeypatch.setenv("SEMIAL_CACHE", str(tmp_path / "cache"))
    built = []
    real = recipes.build_recipe

    def counting(recipe):
        built.append(recipe["name"])
        return real(recipe)

    monkeypatch.setattr(recipes, "build_recipe", counting)
    return built


def test_recipes_by_name_and_by_file(tmp_path):
    assert {"default", "smoke", "smoke-source", "source"} <= set(available_recipes())
    smoke = load_recipe("smoke")
    assert smoke["name"] == "smoke"
    assert smoke["town"] == {"size_m": 120, "gsd": 0.4, "seed": 3, "style": "target"}
    assert (SCENES_DIR / "smoke.toml").is_file()

    mine = load_recipe(tiny_recipe(tmp_path, "mytown"))
    assert mine["name"] == "mytown"  # named after the file
    assert mine["description"] == "a tiny town" and mine["town"]["seed"] == 5
    (tmp_path / "named.toml").write_text('name = "other"\n[town]\nseed = 1\n')
    assert load_recipe(tmp_path / "named.toml")["name"] == "other"  # a name given wins


def test_unknown_and_damaged_recipes_are_named(tmp_path):
    with pytest.raises(SceneError, match=r"no scene recipe 'nowhere'; known recipes: .*smoke"):
        load_recipe("nowhere")
    with pytest.raises(SceneError, match="no scene recipe"):
        load_recipe(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[town\nsize_m = 100")
    with pytest.raises(SceneError, match=f"recipe {bad} is not valid TOML"):
        load_recipe(bad)
    bad.write_bytes(b"\xff\xfe not text")
    with pytest.raises(SceneError, match=f"recipe {bad} is not valid TOML"):
        load_recipe(bad)
    for text in ('description = "no town"', "town = 3"):
        bad.write_text(text)
        with pytest.raises(SceneError, match=f"recipe {bad} has no \\[town\\] table"):
            load_recipe(bad)


@pytest.mark.parametrize(
    ("town", "match"),
    [
        ("size_m = 5", "recipe 'bad': size_m must lie in 100..1000 m, got 5"),
        ("colour = 1", "recipe 'bad': .*unexpected keyword argument 'colour'"),
        ('gsd = "fine"', "recipe 'bad': .*"),
        ('style = "baroque"', "recipe 'bad': unknown style 'baroque'"),
        ("seed = 1.5", "recipe 'bad': seed must be an integer >= 0, got 1.5"),
        ("seed = -1", "recipe 'bad': seed must be an integer >= 0, got -1"),
        ("construction_sites = 1.5", "recipe 'bad': construction_sites must be an integer"),
    ],
)
def test_check_scene_refuses_bad_town_settings_before_building(tmp_path, town, match, builds):
    path = tmp_path / "bad.toml"
    path.write_text(f"[town]\n{town}\n")
    with pytest.raises(SceneError, match=match):
        check_scene(path)
    with pytest.raises(SceneError, match=match):
        resolve_scene(path)
    assert not [p for p in (cache_dir() / "scenes").iterdir() if p.is_dir()]  # nothing cached


def test_check_scene_accepts_scene_folders_and_names_damaged_ones(tmp_path):
    folder = make_scene().save(tmp_path / "scene")
    check_scene(folder)
    check_scene("smoke")
    (folder / "scene.toml").write_text("gsd = ")
    with pytest.raises(SceneError, match=f"{folder / 'scene.toml'} is damaged"):
        check_scene(folder)
    (tmp_path / "plain").mkdir()
    with pytest.raises(SceneError, match="plain is a folder but not a scene folder"):
        check_scene(tmp_path / "plain")
    with pytest.raises(SceneError, match="plain is a folder but not a scene folder"):
        resolve_scene(tmp_path / "plain")


def test_a_scene_folder_is_loaded_as_it_is(tmp_path):
    scene = make_scene()
    folder = scene.save(tmp_path / "scene")
    assert resolve_scene(folder).content_hash() == scene.content_hash()


def test_recipes_are_built_once_and_cached_by_content(tmp_path, builds):
    path = tiny_recipe(tmp_path)
    first = resolve_scene(path)
    again = resolve_scene(path)
    assert builds == ["tiny"]
    assert again.content_hash() == first.content_hash()  # the cached copy is the same scene
    assert first.name == "tiny" and first.meta["recipe"] == "tiny" and first.shape == (100, 100)
    (entry,) = (cache_dir() / "scenes").glob("tiny-*[!k]")  # one folder (and its .lock)
    assert Scene.load(entry).content_hash() == first.content_hash()

    # text outside [town] does not decide the scene: the same cache entry
    tiny_recipe(tmp_path, description="renamed in the description")
    resolve_scene(path)
    assert builds == ["tiny"]
    # another town is another entry
    tiny_recipe(tmp_path, seed=6)
    other = resolve_scene(path)
    assert builds == ["tiny", "tiny"]
    assert other.content_hash() != first.content_hash()
    assert len([p for p in (cache_dir() / "scenes").iterdir() if p.is_dir()]) == 2


def test_an_upgraded_generator_never_serves_an_old_scene(tmp_path, builds, monkeypatch):
    path = tiny_recipe(tmp_path)
    resolve_scene(path)
    monkeypatch.setattr(sim3d.town, "GENERATOR_VERSION", sim3d.town.GENERATOR_VERSION + 1)
    resolve_scene(path)
    assert builds == ["tiny", "tiny"]
    resolve_scene(path)
    assert builds == ["tiny", "tiny"]


def test_without_the_cache_nothing_is_written(tmp_path, builds):
    scene = resolve_scene(tiny_recipe(tmp_path), use_cache=False)
    assert builds == ["tiny"] and scene.shape == (100, 100)
    assert not (cache_dir() / "scenes").exists()


def test_a_damaged_cache_entry_is_named(tmp_path, builds):
    path = tiny_recipe(tmp_path)
    resolve_scene(path)
    (entry,) = (p for p in (cache_dir() / "scenes").iterdir() if p.is_dir())
    (entry / "scene.toml").write_text("gsd = [")
    with pytest.raises(SceneError, match=f"{entry / 'scene.toml'} is damaged.*delete"):
        resolve_scene(path)


def test_a_scene_name_the_file_system_cannot_look_up_is_a_scene_error():
    for spec in ("a" * 300, "b" * 300 + ".toml"):
        for look_up in (check_scene, resolve_scene):
            with pytest.raises(SceneError, match=r"cannot look up the scene 'a{60}\.\.\.'|'b{60}"):
                look_up(spec)


OWN = """ignore = 0
[[classes]]
name = "ground"
id = 1
colour = [128, 128, 128]
town = ["impervious", "low_vegetation"]
[[classes]]
name = "roof"
id = 2
colour = [200, 0, 0]
town = ["building"]
"""


def test_a_recipe_with_a_class_file_is_labelled_in_its_classes(tmp_path, builds):
    from sim3d.classes import IGNORE, POTSDAM
    from sim3d.recipes import scene_classes

    plain = resolve_scene(tiny_recipe(tmp_path))
    (tmp_path / "own").mkdir()
    (tmp_path / "own" / "classes.toml").write_text(OWN)
    path = tiny_recipe(tmp_path / "own", name="tiny-own")
    path.write_text(path.read_text().replace("[town]", 'classes = "classes.toml"\n\n[town]'))
    assert scene_classes(path).names == ("ground", "roof")  # read without building
    assert scene_classes(tiny_recipe(tmp_path)) == POTSDAM
    own = resolve_scene(path)
    assert own.classes.names == ("ground", "roof")
    np.testing.assert_array_equal(own.rgb, plain.rgb)  # the same town, other labels
    for k, name in ((0, "impervious"), (0, "low_vegetation"), (1, "building")):
        assert np.all(own.labels[plain.labels == POTSDAM.index(name)] == k)
    others = np.isin(plain.labels, [POTSDAM.index(n) for n in ("tree", "car", "clutter")])
    assert others.any() and np.all(own.labels[others] == IGNORE)
    assert builds == ["tiny", "tiny-own"]  # a cache key of its own
    # The class file's content is in the key: a changed file builds again.
    (tmp_path / "own" / "classes.toml").write_text(OWN.replace('"roof"', '"building"'))
    assert resolve_scene(path).classes.names == ("ground", "building")
    assert builds == ["tiny", "tiny-own", "tiny-own"]


def test_a_recipe_class_file_is_checked_before_building(tmp_path, builds):
    path = tiny_recipe(tmp_path)
    path.write_text(path.read_text().replace("[town]", 'classes = "missing.toml"\n\n[town]'))
    with pytest.raises(SceneError, match="cannot read the class file .*missing.toml"):
        check_scene(path)
    (tmp_path / "missing.toml").write_text(OWN.replace('town = ["building"]\n', "").replace(
        'town = ["impervious", "low_vegetation"]\n', ""))  # fmt: skip
    with pytest.raises(SceneError, match="gives no class a town list"):
        check_scene(path)
    assert builds == []


def test_absolute_spec_makes_folders_and_recipe_files_absolute_and_keeps_names(
    tmp_path, monkeypatch
):
    from sim3d.recipes import absolute_spec

    make_scene().save(tmp_path / "scenes_out" / "synth")
    tiny_recipe(tmp_path, "mytown")
    (tmp_path / "plain").write_text("a file without .toml is no recipe file")
    monkeypatch.chdir(tmp_path)
    assert absolute_spec("scenes_out/synth") == str(tmp_path / "scenes_out" / "synth")
    assert absolute_spec("scenes_out/../scenes_out/synth") == str(tmp_path / "scenes_out/synth")
    assert absolute_spec("mytown.toml") == str(tmp_path / "mytown.toml")
    assert absolute_spec("smoke") == "smoke"  # a recipe name stays a name
    assert absolute_spec("plain") == "plain"  # resolve_scene reads it as a recipe name too
    assert absolute_spec("scenes_out/nothing") == "scenes_out/nothing"  # its error comes later
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    assert absolute_spec("../mytown.toml", base=elsewhere) == str(tmp_path / "mytown.toml")
    assert absolute_spec(str(tmp_path / "scenes_out" / "synth")) == str(
        tmp_path / "scenes_out" / "synth"
    )
    (tmp_path / "smoke").mkdir()  # a folder here wins over the recipe, as in resolve_scene
    assert absolute_spec("smoke") == str(tmp_path / "smoke")
