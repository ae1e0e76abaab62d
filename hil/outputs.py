"""Output paths of the command-line tools, checked before any work: a run or an estimate is never lost to a
folder that is missing, read-only, or a plot library that is not installed."""

import importlib.util
import os
from pathlib import Path


class OutputError(ValueError):
    """An output that cannot be written; the message names the flag, the path and the reason."""


def check_output_path(path, what):
    """OutputError unless ``path`` could be created: its folder exists and is writable, it is not a folder.

    ``what``: the flag that named it (it starts the message)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a folder, not a file name")
    if not folder.is_dir():
        raise OutputError(f"{what} {path}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {path}: the folder {folder} is not writable")


def check_plot_output(path, what="--plot"):
    """:func:`check_output_path`, and OutputError unless matplotlib (the ``plot`` extra) is installed."""
    check_output_path(path, what)
    if importlib.util.find_spec("matplotlib") is None:
        raise OutputError(f"{what} {path}: drawing needs matplotlib, which is not installed: "
                          "pip install 'rotorsense[plot]'")
