"""Rotor specs by value: a spec file's include-resolved document, captured once, with its SHA-256.

A rig config names its specs (a preset name or a TOML path); a run, a
recording or a diagnosis that re-read those files later would follow any
edit made meanwhile. A :class:`SpecDocument` holds what the file said when
it was captured (:func:`capture`): the file's own text, for a person to read,
and the document with its ``include`` resolved (hil.spec.read_document) as
JSON, which is all the spec there is (a spec refers to no other file). Its
``sha256`` is over that document's canonical JSON (keys sorted), so two
captures of the same rig compare equal by hash however the files were laid
out, commented or ordered.
"""

import hashlib
import json
import tomllib
from dataclasses import dataclass

from hil.spec import SpecError, entry_origin, parse_spec, read_document_origins

FORMAT = "rotorsense-spec-document-1"


@dataclass(frozen=True)
class SpecDocument:
    """One spec as captured. ``name``: as the config names it (a preset or a path); ``source``: the file it was
    read from; ``text``: that file's own TOML text; ``document``: the include-resolved document as JSON text;
    ``sha256``: hex SHA-256 of ``document`` in canonical form (keys sorted)."""

    name: str
    source: str
    text: str
    document: str
    sha256: str

    def spec(self):
        """The validated hil.spec.RotorSpec (SpecError naming the captured file on a problem)."""
        try:
            return parse_spec(json.loads(self.document), source=self.source)
        except SpecError as error:
            raise SpecError(f"{self.source} (as captured, sha256 {self.sha256[:12]}): {error}") from None

    def as_dict(self):
        """A JSON-ready dict (:func:`from_dict` reads it back)."""
        return {"format": FORMAT, "name": self.name, "source": self.source, "text": self.text,
                "document": self.document, "sha256": self.sha256}


def _digest(document_json):
    """SHA-256 of a document's canonical JSON (keys sorted): the same spec however its tables were ordered."""
    canonical = json.dumps(json.loads(document_json), sort_keys=True, allow_nan=True, separators=(",", ":"),
                           ensure_ascii=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _document_json(data, source):
    """The JSON text of a TOML document (floats written exactly, by their repr; NaN and infinities too);
    SpecError for a TOML date or time, which JSON cannot carry and no spec field takes."""
    def refuse(value):
        raise SpecError(f"{source}: {type(value).__name__} value {value!r}: a spec holds numbers, strings, booleans, "
                        "arrays and tables only")

    return json.dumps(data, default=refuse, allow_nan=True, separators=(",", ":"), ensure_ascii=False)


def capture(name, path):
    """The SpecDocument of spec file ``path`` (hil.presets.resolve_spec of ``name``) as it is now: its text and
    its include-resolved document. SpecError naming the file when it cannot be read or is no valid spec."""
    data, origins = read_document_origins(path)
    try:
        parse_spec(data, source=path)  # captured only when it is a spec
    except SpecError as error:
        raise SpecError(f"{path}: {error}{entry_origin(str(error), origins, path)}") from None
    document = _document_json(data, path)
    return SpecDocument(name=str(name), source=str(path), text=path.read_text(), document=document,
                        sha256=_digest(document))


def from_text(name, text, source):
    """The SpecDocument of a spec's TOML ``text`` that includes no other file (what recordings made before specs
    were kept by value hold); SpecError when the text is no valid TOML or includes files it does not hold."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SpecError(f"{source}: not valid TOML: {error}") from None
    if data.get("include"):
        raise SpecError(f"{source}: includes {', '.join(map(repr, data['include']))}, whose text was not kept")
    document = _document_json(data, source)
    return SpecDocument(name=str(name), source=str(source), text=text, document=document, sha256=_digest(document))


def from_dict(value, where):
    """A SpecDocument from :meth:`SpecDocument.as_dict`'s dict; SpecError naming ``where`` when it is malformed
    or its document does not hash to its ``sha256`` (a damaged copy)."""
    fields = ("name", "source", "text", "document", "sha256")
    if not isinstance(value, dict) or value.get("format") != FORMAT or \
            not all(isinstance(value.get(key), str) for key in fields):
        raise SpecError(f"{where}: not a kept spec (format {FORMAT!r} with {', '.join(fields)} expected)")
    if _digest(value["document"]) != value["sha256"]:
        raise SpecError(f"{where}: the kept spec {value['name']!r} does not hash to its sha256 (a damaged copy)")
    return SpecDocument(**{key: value[key] for key in fields})
