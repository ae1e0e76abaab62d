"""Every command's --help, as pyproject.toml installs them: it states the exit statuses and carries no markup."""

import importlib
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
