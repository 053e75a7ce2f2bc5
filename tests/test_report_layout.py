"""The report package's own layout (read from its source by tests/test_architecture.py's import
graph): the kernel imports no section, and one module imports the code generator.  No cycle and
no private name across modules are checked there for the whole package."""

from __future__ import annotations

from test_architecture import GRAPH, MODULES

#: the kernel the sections build on: it must not know any section
KERNEL = ("document", "runs", "output", "cache", "render", "figures", "figcheck", "numbers", "timings", "claims",
          "summary")
REPORT = "traydesign.report"


def _report_graph() -> dict[str, set[str]]:
    """Report module (short name) -> the report modules it imports."""
    short = {m: m[len(REPORT) + 1:] for m in MODULES if m.startswith(REPORT + ".")}
    return {short[m]: {short[t] for t in GRAPH[m] if t in short} for m in short}


def test_the_kernel_imports_no_section():
    graph = _report_graph()
    assert set(KERNEL) <= set(graph)
    assert {m: sorted(graph[m] - set(KERNEL)) for m in KERNEL if graph[m] - set(KERNEL)} == {}


def test_one_module_imports_the_code_generator():
    doors = sorted(m for m in MODULES if m.startswith(REPORT + ".")
                   for t in GRAPH[m] if t == "traydesign.codegen" or t.startswith("traydesign.codegen."))
    assert sorted(set(doors)) == [f"{REPORT}.codegen_run"]
