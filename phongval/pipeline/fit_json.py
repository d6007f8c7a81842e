"""fit.json's schema version, and the one check every reader of a fit.json makes.

The version counts changes of fit.json's layout that a reader must know about; CHANGELOG.md says what each one
changed. A file without "schema" was written before versions were recorded (version 1); its layout is version 2's
less the "schema" key, so it is read. A file of a later version than this phongval knows is refused in one line."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["FIT_JSON_SCHEMA", "schema_of", "check_schema"]

FIT_JSON_SCHEMA = 2  # 1: before versions were recorded (no "schema" key); 2: "schema" recorded (this layout)


def schema_of(doc: dict) -> int | None:
    """The schema version of a fit.json document: its "schema", 1 when it has none, None when that is not an
    integer."""
    v = doc.get("schema", 1)
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def check_schema(doc: dict, where: str) -> int:
    """The document's schema version when this phongval reads it (1 to FIT_JSON_SCHEMA); else a one-line
    InputError naming `where`."""
    v = schema_of(doc)
    if v is None or v < 1:
        raise InputError(f"{where}: schema {doc.get('schema')!r} is not a fit.json schema version; expected an "
                         f"integer from 1 to {FIT_JSON_SCHEMA}")
    if v > FIT_JSON_SCHEMA:
        raise InputError(f"{where}: fit.json schema {v} was written by a newer phongval; this one reads schemas 1 to "
                         f"{FIT_JSON_SCHEMA} (upgrade phongval, or refit with this one)")
    return v
