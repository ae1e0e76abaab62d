"""Every command line in the code blocks of README.md and docs/ parses as its command would parse it.

A documented flag that was renamed, a choice that no longer exists or a
missing argument fails here with the file and line. Each line is parsed,
not run: the command's own argparse parser takes it, then the test stops
it before any work. Synopsis lines (``[--method ls|wls]``, ``...``,
placeholders) are set apart and counted; ``python tools/X.py`` lines are
checked for the tool's file only. Commands quoted inline in the prose are often fragments
(`rt-identify chirp`, `rt-loop --config`): for them, every ``--flag`` must be an option of that
command (or of its rt-identify step). Running the blocks and comparing what they print:
tests/test_docs_run.py.
"""

import argparse
import importlib
import re
import shlex

import pytest

from tests.docs_blocks import DOCS, ROOT, SCRIPTS, all_blocks, prose

SYNOPSIS = re.compile(r"\[|\||\.\.\.|<|>|\$\(|\bFILE\b|\bCASE\b|\bREF\b|\bPTY\b|PID")


class Parsed(Exception):
    """Raised right after a command's arguments parsed: nothing after parsing runs."""


def command_lines():
    """(file, line number, command line) of every documented command: the ``&&`` segments of a code block's
    lines that start with an installed command (``.venv/bin/`` stripped) or ``python tools/``."""
    found = []
    for block in all_blocks():
        pending = ""
        for number, raw in enumerate(block.lines, start=block.line + 1):
            line = pending + raw.split(" #")[0].strip()
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            pending = ""
            for segment in line.split("&&"):
                segment = segment.strip().removeprefix(".venv/bin/")
                words = segment.split()
                if words and (words[0] in SCRIPTS or (len(words) > 1 and words[0] == "python"
                                                      and words[1].startswith("tools/"))):
                    found.append((block.path.relative_to(ROOT), number, segment))
    return found


def parse_error(words, monkeypatch, capsys):
    """None if the command ``words`` (its name first) parses as the command parses it, else the message."""
    original = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise Parsed(original(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    module = importlib.import_module(SCRIPTS[words[0]].split(":")[0])
    try:
        module.main(words[1:])
    except Parsed:
        return None
    except SystemExit:
        return capsys.readouterr().err.strip() or "exited while parsing"
    return "never parsed its arguments"


FOUND = command_lines()
LINES = [entry for entry in FOUND if not SYNOPSIS.search(entry[2])]
SYNOPSES = [entry for entry in FOUND if SYNOPSIS.search(entry[2])]  # usage lines with placeholders


def test_the_docs_hold_commands_to_check_and_only_a_few_synopses():
    assert len(LINES) >= 30  # a collector that found none would pass every case below
    assert len(SYNOPSES) <= 5 and all(line.split()[0] in SCRIPTS for _, _, line in SYNOPSES)


def test_the_check_catches_a_flag_that_does_not_exist(monkeypatch, capsys):
    assert "unrecognized arguments: --no-such-flag" in parse_error(["rt-loop", "--no-such-flag"], monkeypatch, capsys)
    assert "invalid choice: 'magic'" in parse_error(["rt-diag", "c.h5", "--reference", "r.h5", "--method", "magic"],
                                                      monkeypatch, capsys)
    assert parse_error(["rt-loop", "--driver", "sim", "--duration", "1"], monkeypatch, capsys) is None


@pytest.mark.parametrize("where,number,line", LINES, ids=[f"{w}:{n}" for w, n, _ in LINES])
def test_a_documented_command_parses(where, number, line, monkeypatch, capsys):
    words = shlex.split(line)
    if words[0] == "python":
        assert (ROOT / words[1]).is_file(), f"{where}:{number}: {words[1]} is not in the repository"
        return
    error = parse_error(words, monkeypatch, capsys)
    assert error is None, f"{where}:{number}: `{line}` does not parse: {error}"


class Captured(Exception):
    """Raised with the parser itself when a command's main asks it to parse: its options, nothing run."""


def inline_commands():
    """(file, line number, span) of every inline code span in the prose that starts with an installed command."""
    found = []
    for path in DOCS:
        text = prose(path)
        for match in re.finditer(r"`([^`]+)`", text):
            span = " ".join(match.group(1).split())
            words = span.split()
            if len(words) > 1 and words[0] in SCRIPTS:
                found.append((path.relative_to(ROOT), text.count("\n", 0, match.start()) + 1, span))
    return found


def options_of(words, monkeypatch):
    """The option strings the command ``words[0]`` (and its subcommand ``words[1]``, if it has one) accepts."""
    def capture(self, args=None, namespace=None):
        raise Captured(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    module = importlib.import_module(SCRIPTS[words[0]].split(":")[0])
    try:
        module.main(words[1:])
    except Captured as captured:
        parser = captured.args[0]
    else:
        raise AssertionError(f"{words[0]} never asked its parser")
    options = set(parser._option_string_actions)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and len(words) > 1 and words[1] in action.choices:
            options |= set(action.choices[words[1]]._option_string_actions)
    return options


INLINE = inline_commands()


def test_the_prose_quotes_commands_to_check():
    assert len(INLINE) >= 40


def test_the_inline_check_catches_a_flag_that_does_not_exist(monkeypatch):
    assert "--no-such-flag" not in options_of(["rt-loop"], monkeypatch)
    assert "--antiresonance" in options_of(["rt-identify", "permittivity"], monkeypatch)
    assert "--antiresonance" not in options_of(["rt-identify", "chirp"], monkeypatch)


@pytest.mark.parametrize("where,number,span", INLINE, ids=[f"{w}:{n}" for w, n, _ in INLINE])
def test_every_flag_of_a_command_quoted_in_the_prose_exists(where, number, span, monkeypatch):
    words = span.split()
    options = options_of(words, monkeypatch)
    flags = [word.split("=")[0].strip("[]") for word in words if word.lstrip("[").startswith("--")]
    unknown = [flag for flag in flags if flag not in options]
    assert not unknown, f"{where}:{number}: `{span}` names {', '.join(unknown)}, which {words[0]} does not have"
