"""The package's imports point one way (docs/architecture.md draws the layers).

Every import of the package and of the study modules is read from the source (``ast``, so an
import inside a function counts as much as one at the top): no module may be part of an import
cycle, and a module may import only from its own layer or from layers below it.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the layers, lowest first (docs/architecture.md's table); a module imports from its own layer and
#: the layers before it only.  ``traydesign`` is the package's ``__init__`` (its version).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", ("traydesign", "params", "limits", "io", "conventions", "threads")),
    ("models", ("models",)),
    ("contact", ("contact",)),
    ("controllers", ("controllers",)),
    ("engines", ("engine", "sim", "sim_mujoco", "slosh")),
    ("planners", ("planner",)),
    ("scoreboard", ("scoreboard",)),
    ("code generation", ("codegen",)),
    ("waiter", ("waiter",)),
    ("studies", ("study", "parallel", "uncertainty", "studies")),
    ("report", ("report",)),
    ("command line", ("bench", "cli", "__main__")),
)
RANK = {room: i for i, (_, rooms) in enumerate(LAYERS) for room in rooms}


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for traydesign/ and studies/ (installed as traydesign.studies)."""
    found = {}
    for folder in ("traydesign", "studies"):
        for path in (ROOT / folder).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[0] == "studies":
                parts.insert(0, "traydesign")
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


MODULES = _modules()


def _targets(module: str, path: Path, node: ast.AST, modules: dict[str, Path] = MODULES) -> list[str]:
    """The package modules an import statement names (the deepest module that exists)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        if node.level:
            base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
            base = base[:len(base) - node.level + 1]
            prefix = ".".join(base + ([node.module] if node.module else []))
        else:
            prefix = node.module or ""
        names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in modules else prefix for a in node.names]
    out = []
    for name in names:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        if name in modules and name != module:
            out.append(name)
    return out


def _graph() -> dict[str, set[str]]:
    graph = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[module].update(_targets(module, path, node))
    return graph


GRAPH = _graph()


def room(module: str) -> str:
    """The top-level room of a module: ``traydesign.planner.solve`` -> ``planner``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "traydesign"


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_every_room_has_a_layer():
    assert sorted({room(m) for m in MODULES} - set(RANK)) == []


def test_no_import_cycle():
    assert cycles(GRAPH) == []


def test_imports_point_down_the_layers():
    upward = sorted(f"{a} -> {b}" for a, bs in GRAPH.items() for b in bs
                    if RANK.get(room(b), -1) > RANK.get(room(a), -1))
    assert upward == []


def test_controllers_import_no_planner_engine_or_study():
    banned = {"planner", "fastest", "ocp", "engine", "sim", "sim_mujoco", "scoreboard", "study", "studies"}
    found = sorted(f"{a} -> {b}" for a, bs in GRAPH.items() if room(a) == "controllers"
                   for b in bs if room(b) in banned)
    assert found == []


def test_the_architecture_page_draws_these_layers():
    """docs/architecture.md's layer table lists exactly these layers and rooms, in this order."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    table = text.split("## Layers and the import rule", 1)[1].split("\n## ", 1)[0]
    rows = [line.split("|")[1:3] for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    drawn = [(layer.strip(), tuple(re.findall(r"`([a-z_]+)(?:\.py|/)`", rooms))) for layer, rooms in rows[1:]]
    assert drawn == [(layer, tuple(r for r in rooms if r != "traydesign")) for layer, rooms in LAYERS]


def test_the_readme_states_the_rule():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "params -> models -> contact -> controllers -> engines" in readme
    assert "docs/architecture.md" in readme


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def private_uses(module: str, path: Path, modules: dict[str, Path] = MODULES) -> list[str]:
    """Private names ``module`` takes from another module: ``from x import _name``, and
    ``X._name`` where ``X`` is another package module bound by an import (``from . import figures
    as F``)."""
    tree = ast.parse(path.read_text(), str(path))
    found, aliases = [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for a, target in zip(node.names, [_targets(module, path, ast.ImportFrom(node.module, [a], node.level),
                                                       modules) for a in node.names]):
                if target and target[0].endswith("." + a.name):
                    aliases[a.asname or a.name] = target[0]
                elif target and a.name.startswith("_") and not a.name.startswith("__"):
                    found.append(f"{target[0]}.{a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in modules:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                and node.attr.startswith("_") and not node.attr.startswith("__")):
            found.append(f"{aliases[node.value.id]}.{node.attr}")
    return sorted(set(found))


def test_the_private_name_check_finds_both_forms(tmp_path):
    (tmp_path / "b.py").write_text("def f():\n    from .a import _g\n    from . import a as A\n    return A._h\n")
    mods = {"pkg": tmp_path / "__init__.py", "pkg.a": tmp_path / "a.py", "pkg.b": tmp_path / "b.py"}
    assert private_uses("pkg.b", tmp_path / "b.py", mods) == ["pkg.a._g", "pkg.a._h"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_crosses_modules(module):
    """No module imports another module's private (``_``-prefixed) name or reads one off it."""
    assert private_uses(module, MODULES[module]) == []
