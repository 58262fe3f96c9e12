"""Scene recipes: small TOML files in ``scenes/`` that say how to build a scene.

A scene spec given by a user is one of: a scene folder (with scene.toml), a recipe file
(``*.toml`` with a ``[town]`` table), or the name of a recipe in the ``scenes/`` folder
(``default``, ``source``, ``smoke``...). Built recipes are cached as scene folders, keyed by
the recipe's content and the generator's version (``sim3d.town.GENERATOR_VERSION``), so the
same recipe is built once, concurrent processes wait for one build, and an upgraded
generator never serves an old scene.

A recipe may name a class file (``classes = "classes.toml"``, relative to the recipe's
folder; :func:`sim3d.classes.read_class_file`): the town is then labelled in that file's
classes, each taking the town classes of its ``town`` list (the others become ignore), so
that a model pre-trained on it predicts the classes of an own data set imported with the
same file. Its content is part of the cache key.
"""

from __future__ import annotations

import hashlib
import os
import tomllib
from pathlib import Path

from sim3d.classes import POTSDAM, ClassFile, ClassTable, read_class_file
from sim3d.files import locked
from sim3d.scene import Scene, SceneError

__all__ = [
    "SCENES_DIR",
    "absolute_spec",
    "available_recipes",
    "cache_dir",
    "check_scene",
    "load_recipe",
    "recipe_classes",
    "resolve_scene",
    "scene_classes",
    "town_config",
]

SCENES_DIR = Path(os.environ.get("SEMIAL_SCENES", (Path(__file__).parent / "scenes").resolve()))
"""Where recipes named by a bare name are looked up (override with $SEMIAL_SCENES).

The default is the package's own ``sim3d/scenes``: in a checkout a symbolic link to the
repository's top-level ``scenes/`` folder, in an installed wheel a copy of its files.
"""


def cache_dir() -> Path:
    """Folder for built scenes and pre-trained models ($SEMIAL_CACHE, else ~/.cache/semial)."""
    return Path(os.environ.get("SEMIAL_CACHE", Path.home() / ".cache" / "semial"))


def _is_file(path: Path, spec: str | os.PathLike) -> bool:
    """``path.is_file()``; SceneError where the file system cannot even look the scene spec
    up (a name too long, no permission), instead of an OSError traceback."""
    try:
        return path.is_file()
    except OSError as err:
        shown = str(spec) if len(str(spec)) <= 60 else f"{str(spec)[:60]}..."
        raise SceneError(
            f"cannot look up the scene {shown!r} ({err.strerror}); give a scene folder or a "
            "recipe name"
        ) from None


def available_recipes() -> list[str]:
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_recipe(spec: str | os.PathLike) -> dict:
    """A recipe as a dict, from a ``.toml`` path or a recipe name in ``scenes/``."""
    path = Path(spec)
    if path.suffix != ".toml":
        path = SCENES_DIR / f"{spec}.toml"
    if not _is_file(path, spec):
        raise SceneError(
            f"no scene recipe {spec!r}; known recipes: {', '.join(available_recipes()) or 'none'}"
            f" (in {SCENES_DIR}), or pass a scene folder"
        )
    try:
        recipe = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SceneError(f"recipe {path} is not valid TOML: {err}") from None
    if not isinstance(recipe.get("town"), dict):
        raise SceneError(f"recipe {path} has no [town] table; see scenes/default.toml")
    recipe.setdefault("name", path.stem)
    if "classes" in recipe:
        if not isinstance(recipe["classes"], str):
            raise SceneError(f"recipe {path}: classes must name a class file (a path), got "
                             f"{recipe['classes']!r}")  # fmt: skip
        recipe["classes"] = str((path.parent / recipe["classes"]).absolute())
    return recipe


def recipe_classes(recipe: dict) -> ClassFile | None:
    """The class file a loaded recipe names (None: the town's own Potsdam classes);
    SceneError if it cannot be read or names no town class."""
    if "classes" not in recipe:
        return None
    try:
        classes = read_class_file(recipe["classes"])
    except ValueError as err:
        raise SceneError(f"recipe {recipe['name']!r}: {err}") from None
    if not classes.town:
        raise SceneError(
            f"recipe {recipe['name']!r}: the class file {recipe['classes']} gives no class a "
            "town list, so every pixel of the town would be ignore; add town = [...] (the "
            "town's classes each class takes) to its classes"
        )
    return classes


def town_config(recipe: dict):
    """The :class:`sim3d.town.TownConfig` of a loaded recipe; SceneError if its [town]
    settings are invalid."""
    from sim3d.town import TownConfig

    try:
        return TownConfig(**recipe["town"])
    except (TypeError, ValueError) as err:
        raise SceneError(f"recipe {recipe['name']!r}: {err}") from None


def build_recipe(recipe: dict) -> Scene:
    classes = recipe_classes(recipe)
    scene = town_config(recipe).build()
    return Scene(
        scene.rgb,
        scene.dsm,
        scene.labels if classes is None else classes.from_town(scene.labels),
        scene.gsd,
        scene.classes if classes is None else classes.table,
        recipe["name"],
        dict(scene.meta, recipe=recipe["name"]),
    )


def check_scene(spec: str | os.PathLike) -> None:
    """Cheap check that ``spec`` names a usable scene: a scene folder (its scene.toml
    readable) or a recipe whose town settings are valid; SceneError otherwise. Nothing is
    built."""
    path = Path(spec)
    if _is_file(path / "scene.toml", spec):
        try:
            tomllib.loads((path / "scene.toml").read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise SceneError(
                f"{path / 'scene.toml'} is damaged ({err}); rebuild or re-import the scene"
            ) from None
        return
    if path.is_dir():
        raise SceneError(f"{path} is a folder but not a scene folder (no scene.toml)")
    recipe = load_recipe(spec)
    town_config(recipe)
    recipe_classes(recipe)


def scene_classes(spec: str | os.PathLike) -> ClassTable:
    """The classes of the scene ``spec`` names, read without building or loading it: a
    scene folder's scene.toml, or a recipe's class file (the Potsdam classes without
    one)."""
    path = Path(spec)
    if _is_file(path / "scene.toml", spec):
        try:
            return ClassTable.from_dict(tomllib.loads((path / "scene.toml").read_text())["classes"])
        except (tomllib.TOMLDecodeError, UnicodeError, LookupError, TypeError, ValueError) as err:
            raise SceneError(
                f"{path / 'scene.toml'} is damaged ({type(err).__name__}: {err}); rebuild or "
                "re-import the scene"
            ) from None
    classes = recipe_classes(load_recipe(spec))
    return POTSDAM if classes is None else classes.table


def absolute_spec(spec: str, base: str | os.PathLike | None = None) -> str:
    """``spec`` as it resolves from any working folder: a scene folder or a recipe file
    (relative to ``base``, default the working folder) as an absolute path, so that a run
    that keeps it reads the same scene wherever it is read from; a recipe name (``smoke``,
    ``places``: no folder or ``.toml`` file of that name in ``base``) and anything that is not
    there (its error comes later, naming it as given) as it is. The same order as
    :func:`resolve_scene`: a folder there wins over a recipe of that name."""
    path = Path(spec)
    full = Path(os.path.abspath(Path(base or Path.cwd()) / path))
    try:
        here = full.is_dir() or (path.suffix == ".toml" and full.is_file())
    except OSError:  # a name the file system cannot look up: not a path here
        here = False
    return str(full) if here else spec


def resolve_scene(spec: str | os.PathLike, use_cache: bool = True) -> Scene:
    """Load a scene folder, or build (and cache) a scene from a recipe."""
    path = Path(spec)
    if _is_file(path / "scene.toml", spec):
        return Scene.load(path)
    if path.is_dir():
        raise SceneError(f"{path} is a folder but not a scene folder (no scene.toml)")
    recipe = load_recipe(spec)
    from sim3d.town import GENERATOR_VERSION

    key = repr((sorted(recipe["town"].items()), GENERATOR_VERSION))
    classes = recipe_classes(recipe)
    if classes is not None:  # recipes without one keep the keys they always had
        key = repr((key, sorted(classes.to_dict().items())))
    digest = hashlib.sha1(key.encode()).hexdigest()[:10]
    cached = cache_dir() / "scenes" / f"{recipe['name']}-{digest}"
    if not use_cache:
        return build_recipe(recipe)
    if (cached / "scene.toml").is_file():
        return Scene.load(cached)
    with locked(cached):
        if (cached / "scene.toml").is_file():  # another process built it meanwhile
            return Scene.load(cached)
        scene = build_recipe(recipe)
        scene.save(cached, force=True)
    return scene
