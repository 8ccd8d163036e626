"""The import graph of ``fusion_svc`` has no cycles, between modules nor between top-level parts.

grimp builds the graph from the source, imports inside functions included (a lazy import is still
a dependency). A module named only as a string to ``importlib.import_module`` (``cli.COMMANDS``,
the capture registry, the actuator's backend choice) is a start-up choice, not an import, and is
not in the graph. A cycle is a strongly connected component of more than one node; each failure
prints one cycle of every such component, with the import lines that make it.

The forbidden imports and the layers inside ``central`` are import-linter's contracts
(``[tool.importlinter]`` in pyproject.toml, run by ``make lint``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import grimp
import pytest

ROOT = "fusion_svc"

Edges = dict[str, set[str]]


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(ROOT, cache_dir=None)


def _module_edges(graph: grimp.ImportGraph) -> Edges:
    return {m: set(graph.find_modules_directly_imported_by(m)) for m in graph.modules}


def _part(module: str) -> str:
    """``fusion_svc.central.fusion.ci`` → ``fusion_svc.central``; the root stays itself."""
    return ".".join(module.split(".")[:2])


def _part_edges(graph: grimp.ImportGraph) -> Edges:
    edges: Edges = {_part(m): set() for m in graph.modules}
    for importer, imported in _module_imports(graph):
        if _part(importer) != _part(imported):
            edges[_part(importer)].add(_part(imported))
    return edges


def _module_imports(graph: grimp.ImportGraph) -> list[tuple[str, str]]:
    return sorted((m, i) for m in graph.modules for i in graph.find_modules_directly_imported_by(m))


def _components(edges: Edges) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan's, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(edges):
        if start in index:
            continue
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        work = [(start, iter(sorted(edges[start])))]
        while work:
            node, successors = work[-1]
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(edges.get(nxt, ())))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return sorted(found)


def _one_cycle(edges: Edges, component: list[str]) -> list[str]:
    """The shortest cycle through the component's first node, staying inside the component."""
    inside = set(component)
    first = component[0]
    came_from: dict[str, str] = {}
    queue = deque([first])
    while queue:
        node = queue.popleft()
        for nxt in sorted(edges[node] & inside - {node}):
            if nxt == first:
                path = [node]
                while path[-1] != first:
                    path.append(came_from[path[-1]])
                return [first, *reversed(path[:-1]), first]
            if nxt not in came_from:
                came_from[nxt] = node
                queue.append(nxt)
    raise AssertionError(f"no cycle through {first} in {component}")  # not a component


def _where(
    graph: grimp.ImportGraph, importer: str, imported: str, node: Callable[[str], str]
) -> str:
    """``module (l.N) -> module``: the first import that makes the edge ``importer -> imported``
    of the graph whose nodes are ``node(module)``."""
    a, b = next(
        (a, b) for a, b in _module_imports(graph) if node(a) == importer and node(b) == imported
    )
    line = min(d["line_number"] for d in graph.get_import_details(importer=a, imported=b))
    return f"{a} (l.{line}) -> {b}"


def _report(
    graph: grimp.ImportGraph, edges: Edges, components: list[list[str]], node: Callable[[str], str]
) -> str:
    lines = []
    for component in components:
        cycle = _one_cycle(edges, component)
        lines.append(f"{len(component)} in a cycle: {', '.join(component)}; e.g.")
        lines += [
            f"    {_where(graph, a, b, node)}" for a, b in zip(cycle, cycle[1:], strict=False)
        ]
    return "\n".join(lines)


def test_no_import_cycle_between_modules(graph: grimp.ImportGraph) -> None:
    edges = _module_edges(graph)
    components = _components(edges)
    assert not components, "import cycles between modules:\n" + _report(
        graph, edges, components, lambda m: m
    )


def test_no_import_cycle_between_top_level_parts(graph: grimp.ImportGraph) -> None:
    edges = _part_edges(graph)
    components = _components(edges)
    assert not components, "import cycles between the top-level parts of fusion_svc:\n" + _report(
        graph, edges, components, _part
    )


@pytest.mark.parametrize(
    "edges, expected",
    [
        ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
        ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
        (
            {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"e"}, "e": {"d"}},
            [["a", "b", "c"], ["d", "e"]],
        ),
        ({"a": {"a"}}, []),
        ({"a": {"a", "b"}, "b": {"a"}}, [["a", "b"]]),
    ],
    ids=["chain", "two", "two-components", "self-import", "self-import-in-a-cycle"],
)
def test_components_finds_the_cycles(edges: Edges, expected: list[list[str]]) -> None:
    assert _components(edges) == expected
    for component in expected:
        cycle = _one_cycle(edges, component)
        assert cycle[0] == cycle[-1] == component[0] and set(cycle) == set(component)
        assert all(b in edges[a] for a, b in zip(cycle, cycle[1:], strict=False))
