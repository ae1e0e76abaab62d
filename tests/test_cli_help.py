"""Every command's --help, as pyproject.toml installs them: it states the exit statuses and carries no markup."""

import importlib
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

SCRIPTS = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_states_the_exit_statuses_without_markup(name, capsys):
    module, function = SCRIPTS[name].split(":")
    main = getattr(importlib.import_module(module), "main")  # rt-loop's command() wraps main with its signals
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: {name}") and "Exit status" in text
    for markup in ("``", "**", "<!--", ":mod:", ":func:"):
        assert markup not in text, f"{name} --help shows {markup!r}"


def test_every_rt_identify_step_states_its_exit_statuses(capsys):
    from rt.identify_cli import STEP_PARSERS, main, parser

    parser()
    assert {"chirp", "antiresonance", "permittivity", "gain", "secondary-path", "config", "update", "all"} <= \
        set(STEP_PARSERS)
    for step in STEP_PARSERS:
        with pytest.raises(SystemExit):
            main([step, "--help"])
        text = capsys.readouterr().out
        assert text.startswith(f"usage: rt-identify {step}") and "Exit status: 0 " in text, step


TOOLS = sorted((Path(__file__).resolve().parents[1] / "tools").glob("*.py"))


@pytest.mark.parametrize("tool", TOOLS, ids=[tool.name for tool in TOOLS])
def test_every_tool_answers_help_from_another_folder(tool, tmp_path):
    """tools/X.py run by its path from a folder outside the clone: --help does no work, states the exit statuses."""
    done = subprocess.run([sys.executable, str(tool), "--help"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: python tools/{tool.name}") and "Exit status" in done.stdout
    assert "``" not in done.stdout and "<!--" not in done.stdout
    assert list(tmp_path.iterdir()) == []  # nothing written where it ran
