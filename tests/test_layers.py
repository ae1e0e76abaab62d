"""The layers of docs/architecture.md, read from the sources with ``ast``: no import circle, no upward import.

dsp (kernels) <- hil (physics, the rig description and config) <- drivers and diag side by side <- rt
(the composition root: loop, build, CLIs). Every import counts, at module level or inside a function.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAY_IMPORT = {
    "dsp": {"dsp"},
    "hil": {"dsp", "hil"},
    "drivers": {"dsp", "hil", "drivers"},
    "diag": {"dsp", "hil", "diag"},
    "rt": {"dsp", "hil", "drivers", "diag", "rt"},
}


def module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def graph():
    """{module: {imported project module, ...}} over the five packages."""
    modules = {module_name(p): p for package in MAY_IMPORT for p in (ROOT / package).rglob("*.py")}
    edges = {}
    for name, path in modules.items():
        package_of = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the module's own package
                    anchor = package_of.split(".")[: len(package_of.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                found = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
            else:
                continue
            for target in found:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    targets.add(target)
        edges[name] = targets
    return edges


def test_no_module_imports_a_higher_layer():
    upward = [f"{source} -> {target}" for source, targets in graph().items() for target in sorted(targets)
              if target.split(".")[0] not in MAY_IMPORT[source.split(".")[0]]]
    assert not upward, "imports against the layers: " + ", ".join(upward)


def test_there_is_no_import_circle():
    edges = graph()
    state, circles = {}, []

    def visit(node, path):
        state[node] = "open"
        for target in sorted(edges.get(node, ())):
            if target.startswith(node + ".") or node.startswith(target + "."):
                continue  # a package and its own modules
            if state.get(target) == "open":
                circles.append(" -> ".join(path[path.index(target):] + [target]))
            elif target not in state:
                visit(target, path + [target])
        state[node] = "done"

    for start in sorted(edges):
        if start not in state:
            visit(start, [start])
    assert not circles, "import circles: " + "; ".join(circles)


def test_the_graph_sees_the_packages_and_their_imports():
    edges = graph()
    assert {"rt.loop", "hil.plant", "drivers.link", "diag.recording", "dsp.safety"} <= set(edges)
    assert "hil.plant" in edges["rt.loop"] and "dsp.safety" in edges["rt.loop"]
    assert "hil.rig" in edges["diag.recording"]
