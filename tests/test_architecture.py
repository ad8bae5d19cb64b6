"""The layers the import graph must show, and house rules every library module keeps.

Layers (the data flow): the core -- ``gbe_filters`` without its ``drivers``
and ``replay`` subpackages -- imports neither; ``gbe_filters.drivers``
(``drivers/``) imports only the core; ``gbe_filters.replay`` (``replay/``)
may import both.  Parsed from the source with :mod:`ast`, so a lazy import
inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"gbe_filters": "gbe_filters", "drivers": "gbe_filters.drivers", "replay": "gbe_filters.replay"}


def modules() -> list[tuple[str, Path]]:
    out = []
    for folder, pkg in FOLDERS.items():
        for p in sorted((ROOT / folder).rglob("*.py")):
            rel = p.relative_to(ROOT / folder).with_suffix("")
            parts = [x for x in rel.parts if x != "__init__"]
            out.append((".".join([pkg, *parts]), p))
    return out


def layer(module: str) -> str:
    if module == "gbe_filters.drivers" or module.startswith("gbe_filters.drivers."):
        return "drivers"
    if module == "gbe_filters.replay" or module.startswith("gbe_filters.replay."):
        return "replay"
    if module == "gbe_filters" or module.startswith("gbe_filters."):
        return "core"
    return "external"


def imported(module: str, path: Path, tree: ast.Module | None = None) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in a file (or its parsed ``tree``), relative ones resolved."""
    tree = tree or ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((node.lineno, name))
            out += [
                (node.lineno, f"{name}.{a.name}")
                for a in node.names
                if layer(f"{name}.{a.name}") != "core" and layer(name) == "core" and name == "gbe_filters"
            ]
    return out


ALLOWED = {
    "core": {"core", "external"},
    "drivers": {"core", "drivers", "external"},
    "replay": {"core", "drivers", "replay", "external"},
}


def test_there_are_modules_in_every_layer():
    layers = {layer(m) for m, _ in modules()}
    assert layers == {"core", "drivers", "replay"}
    assert len(modules()) > 60


@pytest.mark.parametrize("module, path", modules(), ids=[m for m, _ in modules()])
def test_imports_follow_the_layers(module, path):
    own = layer(module)
    bad = [(line, name) for line, name in imported(module, path) if layer(name) not in ALLOWED[own]]
    assert not bad, f"{module} ({own}) imports {bad}"


def test_the_layering_check_sees_a_violation(tmp_path):
    """The check is not vacuous: a core module importing a driver is caught, relative or absolute."""
    fake = tmp_path / "x.py"
    fake.write_text("from ..drivers import segmenter\nimport gbe_filters.replay.cli\n")
    names = [n for _, n in imported("gbe_filters.router.x", fake)]
    assert "gbe_filters.drivers" in names and "gbe_filters.replay.cli" in names
    assert {layer(n) for n in names} == {"drivers", "replay"}


def library_modules() -> list[tuple[str, Path]]:
    """Every module but the command-line ones (replay/cli.py, replay/cmd_*.py, __main__)."""
    return [
        (m, p) for m, p in modules() if not (p.name.startswith("cmd_") or p.name in ("cli.py", "__main__.py"))
    ]


def calls(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name):
                out.append((node.lineno, f.id))
            elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
                out.append((node.lineno, f"{f.value.id}.{f.attr}"))
    return out


@pytest.mark.parametrize("module, path", library_modules(), ids=[m for m, _ in library_modules()])
def test_library_modules_neither_print_nor_switch_the_plot_backend(module, path):
    found = [(line, c) for line, c in calls(path) if c in ("print", "matplotlib.use")]
    assert not found, f"{module} calls {found} (log with logging.getLogger(__name__); build a Figure)"
    pyplot = [n for _, n in imported(module, path) if n.startswith("matplotlib.pyplot")]
    assert not pyplot, f"{module} imports pyplot (use matplotlib.figure.Figure)"


def test_every_exception_class_is_defined_in_the_error_module():
    """Public exception classes live in gbe_filters.errors (private control-flow ones may stay local)."""
    defined = {}
    for module, path in modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.ClassDef)
                and not node.name.startswith("_")
                and any(
                    isinstance(b, ast.Name) and (b.id.endswith("Error") or b.id.endswith("Exception"))
                    for b in node.bases
                )
            ):
                defined[node.name] = module
    assert defined, "no exception classes found at all"
    outside = {k: v for k, v in defined.items() if v != "gbe_filters.errors"}
    assert not outside, f"exception classes outside gbe_filters.errors: {outside}"
    from gbe_filters import errors

    for name in defined:
        assert issubclass(getattr(errors, name), errors.GbeError), name


def private_imports(path: Path) -> list[tuple[int, str]]:
    """(line, name) of every ``_private`` name a file imports from one of our modules."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("gbe_filters")):
            out += [
                (node.lineno, a.name)
                for a in node.names
                if a.name.startswith("_") and a.name != "__version__"
            ]
    return out


@pytest.mark.parametrize("module, path", modules(), ids=[m for m, _ in modules()])
def test_no_private_name_is_used_outside_its_module(module, path):
    """A name with a leading underscore is its module's own: other modules use a public one."""
    assert not private_imports(path), f"{module} imports private names: {private_imports(path)}"


def test_the_private_import_check_sees_one(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from .square_root import _cholesky_lower\nfrom numpy import _core\n")
    assert private_imports(bad) == [(1, "_cholesky_lower")]


def runtime_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> our modules it imports at run time (function-local imports count; ``if TYPE_CHECKING:`` not)."""
    graph = {}
    for m, p in mods.items():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in ast.walk(tree):  # drop the type-only blocks before resolving the imports
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                node.body = []
        deps = set()
        for _, name in imported(m, p, tree):
            while name and name not in mods:
                name = name.rpartition(".")[0]
            if name and name != m and not m.startswith(name + "."):  # a package's own __init__: not an edge
                deps.add(name)
        graph[m] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles_not_even_through_function_local_imports():
    """A cycle broken only by importing inside a function is still a cycle: there is none."""
    assert cycles(runtime_graph(dict(modules()))) == []


def test_the_cycle_check_sees_one():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
