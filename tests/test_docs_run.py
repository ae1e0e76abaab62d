"""Every command block of README.md and docs/ runs as printed from a folder outside the clone, and prints what
the docs say it prints.

Each markdown file gets its own temporary folder; its command blocks run there in order (a later block may
use what an earlier one wrote, as a reader following the page would), each as one ``bash -e`` script with
this environment's installed commands first on PATH. ``python tools/X.py`` runs the clone's tool by its
path (the docs say so where they use one). A ``python`` block runs as a script in the same folder.

Where the docs show output (an ``output`` block right after the commands, tests/docs_blocks.py), every
line of it must appear, in order, among the lines the block printed on stdout or stderr: the words as
printed, every number within one unit of its last printed digit (the docs print rounded values of seeded
runs; another CPU may round the last digit the other way). Lines that start with ``...`` are status lines,
printed when the terminal happens to be sampled, and are shown, not compared.

Not run, and why (``SKIPPED``): the README's two set-up commands (CI itself runs them: a fresh venv and an
install); rt-loop's synopsis in docs/loop.md (placeholders, not a command; tests/test_docs_commands.py
parses its flags); docs/rotor-model.md's ROSS table is output only (ROSS is not a dependency).
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.docs_blocks import ROOT, all_blocks

SKIPPED = {
    ("README.md", "pip install -e . "): "a set-up command: CI runs it on a fresh clone (a new venv and an install)",
    ("README.md", "pip install -e '.[test]'"): "a set-up command: CI runs it on a fresh clone (a new venv and "
                                               "an install, then this suite)",
    ("loop.md", "rt-loop [--driver"): "rt-loop's synopsis (placeholders); test_docs_commands.py parses its flags",
}
# a number standing alone: "ring2", "2H" and "x1.15" are names, compared as words
NUMBER = re.compile(r"(?<![A-Za-z_\d.])[+-]?\d+(?:\.\d+)?(?:e[+-]?\d+)?(?![A-Za-z_\d])")


def skip_reason(block):
    return next((reason for (name, start), reason in SKIPPED.items()
                 if block.path.name == name and start in block.text), None)


BLOCKS = [block for block in all_blocks() if block.is_command or block.info == "python"]


def tokens(line):
    """(words with runs of blanks made one, [(number, unit of its last digit), ...]) of a printed line."""
    numbers = []
    for found in NUMBER.finditer(line):
        text = found.group().split("e")[0]
        decimals = len(text.split(".")[1]) if "." in text else 0
        numbers.append((float(found.group()), 10.0 ** -decimals))
    return " ".join(NUMBER.sub("#", line).split()), numbers


def line_matches(expected, printed):
    words, numbers = tokens(expected)
    printed_words, printed_numbers = tokens(printed)
    if words != printed_words:
        return False
    # the tolerance is one unit of the docs' last digit, plus a hair for the float of the decimal string
    return all(abs(a - b) <= unit * (1 + 1e-9) for (a, unit), (b, _) in zip(numbers, printed_numbers))


def unmatched_output(expected_lines, printed_text):
    """The first expected line (``...`` lines aside) not found, in order, in the printed lines; None if all are."""
    printed = printed_text.splitlines()
    at = 0
    for expected in expected_lines:
        if not expected.strip() or expected.lstrip().startswith("..."):
            continue
        while at < len(printed) and not line_matches(expected, printed[at]):
            at += 1
        if at == len(printed):
            return expected
        at += 1
    return None


def test_the_matcher_takes_a_rounding_of_the_last_digit_and_nothing_else():
    shown = "detected; location ring2 (margin 42.33): 99.91 g mm at 0.15 deg, 3 operating points"
    assert line_matches(shown, "detected; location ring2 (margin 42.34): 99.90 g mm at 0.15 deg, 3 operating points")
    assert not line_matches(shown, "detected; location ring2 (margin 42.35): 99.91 g mm at 0.15 deg, 3 operating points")
    assert not line_matches(shown, "detected; location ring3 (margin 42.33): 99.91 g mm at 0.15 deg, 3 operating points")
    assert not line_matches(shown, "detected; location ring2 (margin 42.33): 99.91 g mm at 0.15 deg, 5 operating points")
    assert not line_matches("2H: 1.692 um, -49 %", "2V: 1.692 um, -49 %")
    assert not line_matches("2H: 1.692 um, -49 %", "2H: 1.692 um, +49 %")
    assert line_matches("2H: 1.692 um, -49 %", "2H:   1.693 um, -48 %")
    assert unmatched_output(["b 1.0", "...anything", "c 2"], "a\nb 1.1\nx\nc 3\nc 2\n") is None
    assert unmatched_output(["c 2", "b 1.0"], "b 1.0\nc 2\n") == "b 1.0"  # in order


def test_the_docs_have_blocks_to_run_and_outputs_to_compare():
    runnable = [block for block in BLOCKS if skip_reason(block) is None]
    assert len(runnable) >= 10 and sum(1 for block in runnable if block.output) >= 6
    assert all(skip_reason(block) is None or block.path.name in ("README.md", "loop.md") for block in BLOCKS)
    assert sum(1 for block in BLOCKS if skip_reason(block)) == len(SKIPPED)  # every skip still names a block


@pytest.fixture(scope="module")
def doc_folders(tmp_path_factory):
    folders = {}

    def folder(path):
        if path not in folders:
            folders[path] = tmp_path_factory.mktemp(path.stem)
        return folders[path]

    return folder


@pytest.mark.parametrize("block", BLOCKS, ids=[block.where for block in BLOCKS])
def test_a_documented_block_runs_and_prints_what_the_docs_show(block, doc_folders):
    reason = skip_reason(block)
    if reason:
        pytest.skip(reason)
    folder = doc_folders(block.path)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "MPLBACKEND": "Agg"}
    if block.info == "python":
        script = folder / f"block_{block.line}.py"
        script.write_text(block.text)
        argv = [sys.executable, str(script)]
    else:
        argv = ["bash", "-e", "-c", block.text.replace("python tools/", f"python {ROOT}/tools/")]
    done = subprocess.run(argv, cwd=folder, env=env, capture_output=True, text=True, timeout=600)
    printed = done.stdout + done.stderr
    assert done.returncode == 0, f"{block.where} exited {done.returncode}:\n{printed[-3000:]}"
    missing = unmatched_output(block.output, done.stdout + "\n" + done.stderr)
    assert missing is None, f"{block.where}: the docs show\n  {missing}\nwhich it did not print:\n{printed[-3000:]}"
