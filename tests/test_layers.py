"""The packages import one way: each layer only from the layers below it, ``sim3d`` (the
world) never from ``semial`` (the learning loop), and inside each package of the loop each
module only from the modules below it. No import circle anywhere, between any two modules.
Read from the source with ``ast``, every import counted (also those inside functions and
under ``TYPE_CHECKING``: a type hint that points the wrong way is a circle too)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = (
    "sim3d",
    "semial.terminal",
    "semial.registry",
    "semial.config_io",
    "semial.provenance",
    "semial.metrics",
    "semial.model",
    "semial.training",
    "semial.mapping",
    "semial.storage",
    "semial.labelling",
    "semial.planning",
    "semial.pretrain",
    "semial.cache",
    "semial.campaign",
    "semial.analysis",
    "semial.continual",
    "semial.viz",
    "semial.sweep",
    "semial.cli",
    "semial.__main__",
)
"""From the bottom up."""

SUBLAYERS = {
    "semial.storage": ("arrays", "frames", "buffers"),
    "semial.labelling": (
        "config",
        "selection",
        "validation",
        "clicks",
        "strategies",
        "training_set",
        "conformance",
    ),
    "semial.campaign": (
        "seeds",
        "records",
        "upgrade",
        "protocol",
        "config",
        "run_folder",
        "tracking",
        "knowledge",
        "world",
        "mission",
        "campaign",
    ),
    "semial.analysis": ("power", "findings", "seen", "report"),
    "semial.continual": ("memory", "transfer", "sequence", "sequence_report"),
}
"""The modules of the loop's packages, from the bottom up (``__init__`` sits on top)."""


def module_of(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def source_files() -> dict[str, Path]:
    return {
        module_of(path): path
        for package in ("sim3d", "semial")
        for path in (ROOT / package).rglob("*.py")
    }


def imported(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules of this tree that ``module`` imports (a package: its ``__init__``; ``from
    package import name``: the submodule where one is so named)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            ]
        else:
            continue
        for target in targets:
            # the innermost module of this tree that the name lies in
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != module:
                out.add(target)
    return out


def graph() -> dict[str, set[str]]:
    files = source_files()
    known = set(files)
    return {module: imported(module, path, known) for module, path in files.items()}


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "sim3d":
        return "sim3d"
    if parts[0] == "semial" and len(parts) > 1:
        return f"semial.{parts[1]}"
    return None


def test_every_layer_and_sublayer_is_listed():
    modules = set(source_files())
    assert {layer_of(m) for m in modules} - {None} <= set(LAYERS)
    for package, order in SUBLAYERS.items():
        inside = {m.removeprefix(package + ".") for m in modules if m.startswith(package + ".")}
        assert inside == set(order), package


def test_each_layer_imports_only_from_below():
    rank = {name: i for i, name in enumerate(LAYERS)}
    upward = [
        f"{module} imports {other}"
        for module, others in sorted(graph().items())
        for other in sorted(others)
        if layer_of(module) and layer_of(other) and rank[layer_of(other)] > rank[layer_of(module)]
    ]
    assert upward == []


def test_each_module_of_the_loop_imports_only_from_below_in_its_package():
    upward = []
    for module, others in sorted(graph().items()):
        package = layer_of(module)
        if package not in SUBLAYERS or module == package:
            continue
        order = SUBLAYERS[package]
        own = order.index(module.removeprefix(package + "."))
        for other in sorted(others):
            if layer_of(other) == package and (
                other == package or order.index(other.removeprefix(package + ".")) > own
            ):
                upward.append(f"{module} imports {other}")
    assert upward == []


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for other in edges.get(node, ()):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in on_stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for node in sorted(edges):
        if node not in index:
            visit(node)
    return found


def test_circles_are_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_anywhere():
    # a package imports its submodules in __init__; a submodule that imports its own
    # package's __init__ back would be a circle, so those edges count too
    assert circles(graph()) == []
