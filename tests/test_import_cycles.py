"""No import cycle anywhere in `mapdata`: every module's imports (function-level ones too),
parsed with ast, form a graph without cycles."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO_ROOT

PACKAGE = REPO_ROOT / "mapdata"


def module_name(path: Path, root: Path) -> str:
    """The dotted name of the module at `path` under the import root `root`."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path, root: Path, known: set[str]) -> set[str]:
    """The mapdata modules `path` imports anywhere in its body, resolved to known modules
    (`from mapdata.x import y` is mapdata.x.y when that is a module, else mapdata.x)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
                break
    return found


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, for every module of `package`."""
    root = package.parent
    paths = sorted(package.rglob("*.py"))
    known = {module_name(p, root) for p in paths}
    return {module_name(p, root): imported_modules(p, root, known) for p in paths}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of `graph` as [a, b, ..., a], or None; deterministic (sorted walk)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for child in sorted(graph.get(node, ())):
            if state.get(child) == 1:
                return [*path[path.index(child) :], child]
            if child not in state and (cycle := visit(child)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)) is not None:
            return cycle
    return None


def test_mapdata_has_no_import_cycle() -> None:
    graph = import_graph(PACKAGE)
    assert len(graph) > 20 and "mapdata.cli.common" in graph
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_walk_finds_a_function_level_cycle(tmp_path: Path) -> None:
    package = tmp_path / "mapdata"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from mapdata.b import f\n")
    (package / "b.py").write_text("def f():\n    from mapdata import a\n    return a\n")
    (package / "c.py").write_text("from . import a\n")
    graph = import_graph(package)
    assert find_cycle(graph) == ["mapdata.a", "mapdata.b", "mapdata.a"]
    assert graph["mapdata.c"] == {"mapdata.a"}
    assert find_cycle({"x": {"y"}, "y": set()}) is None
