"""fit.json's schema version, the one check every reader of a fit.json makes, and its posterior samples file.

The version counts changes of fit.json's layout that a reader must know about; CHANGELOG.md says what each one
changed. A file without "schema" was written before versions were recorded (version 1); its layout is version 2's
less the "schema" key, so it is read. A file of a later version than this phongval knows is refused in one line."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ..imageio import atomic_path

__all__ = ["FIT_JSON_SCHEMA", "schema_of", "check_schema", "samples_file_for", "move_samples", "write_samples",
           "read_samples"]

# 1: before versions were recorded (no "schema" key); 2: "schema" recorded; 3: the posterior samples moved from
# correlations.samples_thinned to a binary file beside fit.json (this layout)
FIT_JSON_SCHEMA = 3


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


def samples_file_for(json_path: str) -> str:
    """The posterior samples file beside a fit.json: posterior_samples.npz for a report folder's fit.json,
    <stem>.posterior_samples.npz for any other name."""
    folder, name = os.path.split(json_path)
    stem = os.path.splitext(name)[0]
    return os.path.join(folder, "posterior_samples.npz" if stem == "fit" else f"{stem}.posterior_samples.npz")


def move_samples(materials: dict, samples_file: str) -> dict[str, np.ndarray]:
    """Take each material's posterior samples (correlations.samples_thinned, in memory an (S, P) array) out of a
    fit.json document's `materials` (changed in place) and return them by array name (m0, m1, ...);
    correlations.samples then names the file (relative to fit.json), the array, its rows and dtype. The columns are
    correlations.names."""
    arrays = {}
    for i, entry in enumerate(materials.values()):
        corr = entry.get("correlations")
        if not isinstance(corr, dict) or corr.get("samples_thinned") is None:
            continue
        corr = dict(corr)
        a = np.ascontiguousarray(corr.pop("samples_thinned"), dtype=np.float32)
        arrays[f"m{i}"] = a
        corr["samples"] = {"file": os.path.basename(samples_file), "array": f"m{i}", "rows": int(a.shape[0]),
                           "dtype": "float32"}
        entry["correlations"] = corr
    return arrays


def write_samples(path: str, arrays: dict[str, np.ndarray]) -> None:
    """The samples file (NumPy .npz, one float32 array per material; `move_samples`), written atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def read_samples(json_path: str, doc: dict) -> dict[str, np.ndarray]:
    """Every material's posterior samples (S, P) of the fit.json at json_path (document `doc`), by material name; the
    columns are its correlations.names. A schema-2 document still holds them inline. A named file that is missing
    or lacks an array is a one-line InputError."""
    out, files = {}, {}
    for name, entry in (doc.get("materials") or {}).items():
        corr = entry.get("correlations") or {}
        if corr.get("samples_thinned") is not None:
            out[name] = np.asarray(corr["samples_thinned"], dtype=float)
            continue
        ref = corr.get("samples")
        if not ref:
            continue
        path = os.path.join(os.path.dirname(json_path), ref["file"])
        try:
            if path not in files:
                files[path] = np.load(path)
            out[name] = files[path][ref["array"]]
        except (OSError, KeyError, ValueError) as e:
            raise InputError(f"{json_path}: materials.{name}.correlations.samples: cannot read array "
                             f"{ref.get('array')!r} of {path} ({e}); expected the samples file written beside "
                             f"fit.json") from None
    return out
