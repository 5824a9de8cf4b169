"""The package's module graph, parsed from the sources, and the layer rules it must keep.

Every import counts: at module level, inside functions, and under ``if TYPE_CHECKING:`` (a
type-only import never runs, but it still ties the two modules together for a reader and a
type checker, and it is where circles hide). The layers, bottom to top:

* the flat core ``uuv_dash.*`` (``registry`` at its very bottom, importing nothing);
* ``uuv_dash.studies`` (batch work) and ``uuv_dash.paper`` (the paper's reproduction) above it;
* ``uuv_dash.dashboard``;
* the entry points ``uuv_dash.cli`` and ``uuv_dash.__main__``, which start every command.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "uuv_dash"
ENTRY_POINTS = {"uuv_dash.cli", "uuv_dash.__main__"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in PACKAGE.rglob("*.py")}


def imports_of(name: str, modules: dict[str, Path] = MODULES) -> set[str]:
    """The package modules that module ``name`` imports, anywhere in its source."""
    tree = ast.parse(modules[name].read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:  # ``from pkg import module`` or ``from module import x``
                sub = f"{node.module}.{alias.name}"
                found.add(sub if sub in modules else node.module)
    return {m for m in found if m in modules and m not in (name, "uuv_dash")}


GRAPH = {name: imports_of(name) for name in MODULES}


def layer(name: str) -> str:
    if name in ENTRY_POINTS:
        return "entry"
    for sub in ("studies", "paper", "dashboard"):
        if name == f"uuv_dash.{sub}" or name.startswith(f"uuv_dash.{sub}."):
            return sub
    return "core"


FORBIDDEN = {
    "core": {"studies", "paper", "dashboard", "entry"},
    "studies": {"paper", "dashboard", "entry"},
    "paper": {"dashboard", "entry"},
    "dashboard": {"entry"},
    "entry": set(),
}
"""Layer -> the layers it must not import."""


def upward_imports(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    return sorted((a, b) for a, deps in graph.items() for b in deps
                  if layer(b) in FORBIDDEN[layer(a)])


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
    assert "uuv_dash.registry" in GRAPH["uuv_dash.config.schema"]
    assert "uuv_dash.config.schema" in GRAPH["uuv_dash.config"]
    assert "uuv_dash.paper.report" in GRAPH["uuv_dash.paper.reproduce"]  # inside a function
    assert "uuv_dash.dashboard.app" in GRAPH["uuv_dash.cli"]  # likewise
    assert "uuv_dash.dashboard.files" in GRAPH["uuv_dash.dashboard.panels"]
    assert "uuv_dash.config" in GRAPH["uuv_dash.controllers"]  # under TYPE_CHECKING
    assert {"uuv_dash.studies.sweep", "uuv_dash.studies.tune",
            "uuv_dash.paper.calibrate"} <= GRAPH["uuv_dash.cli"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]


def test_the_module_graph_has_no_cycle() -> None:
    assert find_cycle(GRAPH) is None


def test_no_layer_imports_one_above_it() -> None:
    """The core imports nothing of studies, paper or dashboard; studies nothing of paper or
    dashboard; paper nothing of the dashboard; only the entry points import the entry points."""
    assert upward_imports(GRAPH) == []
    assert {layer(n) for n in MODULES} == set(FORBIDDEN)  # every layer has modules


def test_an_upward_import_is_found() -> None:
    graph = {"uuv_dash.sim": {"uuv_dash.studies.batch"}, "uuv_dash.studies.batch": set(),
             "uuv_dash.studies.tune": {"uuv_dash.paper.runs"}, "uuv_dash.paper.runs": set(),
             "uuv_dash.paper.report": {"uuv_dash.studies.batch"}}
    assert upward_imports(graph) == [("uuv_dash.sim", "uuv_dash.studies.batch"),
                                     ("uuv_dash.studies.tune", "uuv_dash.paper.runs")]


def test_cycles_through_function_level_and_type_only_imports_are_found(tmp_path: Path) -> None:
    pkg = tmp_path / "uuv_dash"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from uuv_dash.b import f\n")
    (pkg / "b.py").write_text("def f():\n    from uuv_dash import a\n")
    (pkg / "c.py").write_text("from uuv_dash.d import D\n")
    (pkg / "d.py").write_text("from typing import TYPE_CHECKING\n"
                              "if TYPE_CHECKING:\n    from uuv_dash.c import C\n")
    modules = {f"uuv_dash.{m}": pkg / f"{m}.py" for m in "abcd"}
    graph = {n: imports_of(n, modules) for n in modules}
    assert find_cycle(graph) == ["uuv_dash.a", "uuv_dash.b", "uuv_dash.a"]
    del graph["uuv_dash.a"], graph["uuv_dash.b"]
    assert find_cycle(graph) == ["uuv_dash.c", "uuv_dash.d", "uuv_dash.c"]


def test_the_registry_and_the_config_sit_at_the_bottom() -> None:
    assert GRAPH["uuv_dash.registry"] == set()  # config reads its names
    assert GRAPH["uuv_dash.vehicles"] == set()  # config reads its vehicle data and checks
    config = {n for n in MODULES if n == "uuv_dash.config" or n.startswith("uuv_dash.config.")}
    # the config package reads only itself, the registry, the vehicle data and, to check a
    # recorded reference's file when the config is made, the trajectory readers, which read no
    # config
    for name in config:
        assert GRAPH[name] <= config | {"uuv_dash.registry", "uuv_dash.trajectory",
                                        "uuv_dash.vehicles"}, name
    readers = {"uuv_dash.trajectory", "uuv_dash.recording", "uuv_dash.recording.reader",
               "uuv_dash.recording.state"}
    reached, todo = set(), ["uuv_dash.trajectory"]
    while todo:
        name = todo.pop()
        if name not in reached:
            reached.add(name)
            todo.extend(GRAPH[name])
    assert reached <= readers, reached - readers
    assert GRAPH["uuv_dash.config.fields"] == set()


def graph_text(graph: dict[str, set[str]] = GRAPH) -> str:
    """The graph, one line per module with what it imports of the package (prefix dropped),
    by layer: the listing docs/architecture.md shows (``python tests/test_import_graph.py``)."""
    order = list(FORBIDDEN)

    def short(name: str) -> str:
        return name.removeprefix("uuv_dash.") if name != "uuv_dash" else name

    lines = []
    for name in sorted(graph, key=lambda n: (order.index(layer(n)), n)):
        deps = ", ".join(sorted(short(d) for d in graph[name]))
        lines.append(f"{short(name):<22} {deps or '-'}")
    return "\n".join(lines)


if __name__ == "__main__":
    print(graph_text())
