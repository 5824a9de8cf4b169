"""The package's module graph, parsed from the sources: no cycle, including imports made inside
functions (only ``if TYPE_CHECKING:`` blocks are left out: they never run)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "uuv_dash"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def _runtime_nodes(tree: ast.AST) -> list[ast.AST]:
    """Every node except those under ``if TYPE_CHECKING:``."""
    out: list[ast.AST] = []
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            stack.extend(node.orelse)
            continue
        out.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return out


def imports_of(name: str, modules: dict[str, Path] = MODULES) -> set[str]:
    """The package modules that module ``name`` imports at run time."""
    tree = ast.parse(modules[name].read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in _runtime_nodes(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:  # ``from pkg import module`` or ``from module import x``
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in modules else node.module)
    return {m for m in found if m in modules and m not in (name, "uuv_dash")}


GRAPH = {name: imports_of(name) for name in MODULES}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state:
                cycle = visit(nxt)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            cycle = visit(start)
            if cycle:
                return cycle
    return None


def test_the_parser_sees_the_known_edges() -> None:
    assert "uuv_dash.config" in GRAPH["uuv_dash.mpc"]
    assert "uuv_dash.controllers" in GRAPH["uuv_dash.config.schema"]
    assert "uuv_dash.config.schema" in GRAPH["uuv_dash.config"]
    assert "uuv_dash.paper.report" in GRAPH["uuv_dash.paper.reproduce"]  # inside a function
    assert "uuv_dash.dashboard.app" in GRAPH["uuv_dash.cli"]  # likewise
    assert "uuv_dash.dashboard.files" in GRAPH["uuv_dash.dashboard.panels"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_the_module_graph_has_no_cycle() -> None:
    assert find_cycle(GRAPH) is None


def test_a_cycle_through_a_function_level_import_is_found(tmp_path: Path) -> None:
    pkg = tmp_path / "uuv_dash"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from uuv_dash.b import f\n")
    (pkg / "b.py").write_text("def f():\n    from uuv_dash import a\n")
    modules = {"uuv_dash.a": pkg / "a.py", "uuv_dash.b": pkg / "b.py"}
    graph = {n: imports_of(n, modules) for n in modules}
    assert find_cycle(graph) == ["uuv_dash.a", "uuv_dash.b", "uuv_dash.a"]


def test_the_registry_and_the_config_sit_at_the_bottom() -> None:
    assert GRAPH["uuv_dash.controllers"] == set()  # config reads its names
    config = {n for n in MODULES if n.startswith("uuv_dash.config")}
    for name in config:  # the config package reads only itself and the registry's names
        assert GRAPH[name] <= config | {"uuv_dash.controllers"}, name
    assert GRAPH["uuv_dash.config.fields"] == set()
    core = {n for n in MODULES if not n.startswith("uuv_dash.dashboard")}
    for name in core - {"uuv_dash.cli"}:  # the command line starts the dashboard
        assert not {m for m in GRAPH[name] if m.startswith("uuv_dash.dashboard")}, name
