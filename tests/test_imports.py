"""The import graph of app/, pipelines/ and robots/, read from the source (nothing is imported).

Module-level imports form no cycle; pipelines/ and robots/ never import app/; pipelines/ never
imports robots/ (a robot's joint names reach the pose model as data), so robots/ can build on
pipelines.common without a knot.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "pipelines", "robots")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = p
    return out


def _graph(*, top_level_only: bool) -> dict[str, set[str]]:
    mods = _modules()

    def resolve(target: str) -> str | None:
        while target and target not in mods:
            target = target.rpartition(".")[0]
        return target or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        tree = ast.parse(p.read_text(encoding="utf-8"))
        for node in tree.body if top_level_only else ast.walk(tree):
            targets: list[str | None] = []
            if isinstance(node, ast.Import):
                targets = [resolve(a.name) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [resolve(f"{node.module}.{a.name}") or resolve(node.module) for a in node.names]
            edges[m].update(t for t in targets if t is not None and t != m)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on_stack.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_module_level_imports_form_no_cycle() -> None:
    assert _cycles(_graph(top_level_only=True)) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_layers() -> None:
    edges = _graph(top_level_only=False)
    upward = sorted(
        (m, t) for m, ts in edges.items() for t in ts if not m.startswith("app") and t.startswith("app")
    )
    assert upward == [], "pipelines/ and robots/ import app/"
    into_robots = sorted(
        (m, t) for m, ts in edges.items() for t in ts if m.startswith("pipelines") and t.startswith("robots")
    )
    assert into_robots == [], "pipelines/ imports robots/"
    robots_needs = {
        t for m, ts in edges.items() if m.startswith("robots") for t in ts if t.startswith("pipelines")
    }
    assert robots_needs <= {"pipelines.common.errors", "pipelines.common.registry"}, robots_needs
