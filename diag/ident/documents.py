"""The JSON files identification steps write: a ``format`` field names the kind, checked when read back."""

import json

from diag.recording import DiagnosisInputError


def write_document(path, format_name, fields):
    """Write ``fields`` with ``format`` = ``format_name`` as indented JSON to ``path``."""
    with open(path, "w") as handle:
        json.dump({"format": format_name, **fields}, handle, indent=1)


def read_document(path, format_name):
    """The dict of a JSON document of ``format_name`` (DiagnosisInputError naming the file otherwise)."""
    try:
        with open(path) as handle:
            document = json.load(handle)
    except (OSError, ValueError) as error:
        raise DiagnosisInputError(f"{path}: cannot read: {error}") from None
    if not isinstance(document, dict) or document.get("format") != format_name:
        raise DiagnosisInputError(f"{path}: not a {format_name} file (written by rt-identify)")
    return document
