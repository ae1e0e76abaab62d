"""No code outside the layout module and the presets names an IMS actuator or a column by number.

Column positions come from hil.layout (named indices), actuator names from the rig description. The scan
reads the package sources with ``ast``: string constants that are not docstrings, and subscripts of the
frame, ring and parameter arrays by a literal number.
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rt", "drivers", "dsp", "diag", "hil")
EXEMPT = {"hil/layout.py"}  # the one place that lays columns out (hil/presets/ holds the IMS spec: TOML)
IMS_NAME = re.compile(r"(?<![A-Za-z0-9])[23][HV](?![a-z0-9])")
ARRAYS = {"row", "rows", "frame", "frames", "ticks", "scalars", "params", "sums", "slots", "command", "commands",
          "out"}


def sources():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            relative = path.relative_to(ROOT).as_posix()
            if relative not in EXEMPT:
                yield relative, ast.parse(path.read_text())


def docstrings(tree):
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def literal_numbers(node):
    """Integer constants >= 2 inside a subscript's index (0 and 1 are first/second, not layout positions)."""
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and type(n.value) is int and n.value >= 2]


@pytest.mark.parametrize("relative, tree", list(sources()), ids=lambda v: v if isinstance(v, str) else "")
def test_no_ims_actuator_name_and_no_column_number(relative, tree):
    skip = docstrings(tree)
    problems = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            if IMS_NAME.search(node.value):
                problems.append(f"line {node.lineno}: IMS actuator name in {node.value!r}")
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in ARRAYS:
            numbers = literal_numbers(node.slice)
            if numbers:
                problems.append(f"line {node.lineno}: {node.value.id}[...] indexed by the number {numbers[0]}")
    assert not problems, f"{relative}: " + "; ".join(problems)
