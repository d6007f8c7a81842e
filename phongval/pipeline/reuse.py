"""Run keys and reuse: a report folder that holds the results of the same inputs is not redone."""

from __future__ import annotations

import hashlib
import json
import os

from ..errors import SceneError
from ..scene.files import file_digest, referenced_files
from .fit_json import FIT_JSON_SCHEMA, schema_of
from .options import ValidateConfig
from .provenance import source_digest


# ------------------------------------------------------------------------------------------------ reuse and keys
def run_key(path: str, config: ValidateConfig) -> str:
    """What a validate run's outputs depend on: the bytes of the scene and of every file it references, every
    setting, and phongval's own source."""
    if not os.path.isfile(path):
        raise SceneError(f"{path}: scene file not found")
    h = hashlib.sha256(file_digest(referenced_files(path, config.scene.parameters)).encode())
    h.update(json.dumps(config.settings(), sort_keys=True, default=str).encode())
    h.update(source_digest().encode())
    return h.hexdigest()[:32]


_REUSE_KEYS = {"files": list, "index_entries": list, "materials": dict, "correspondence": dict, "not_fitted": dict}


def up_to_date(out: str, key: str) -> dict | None:
    """The stored fit.json of `out` when its run key matches and every report file it lists exists."""
    try:
        with open(os.path.join(out, "fit.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("run_key") != key or schema_of(doc) != FIT_JSON_SCHEMA:
        return None
    # a fit.json lacking any key the reuse needs (or listing no files) is not trusted: the work is redone
    if not all(isinstance(doc.get(k), t) for k, t in _REUSE_KEYS.items()):
        return None
    files = doc["files"]
    if not files or not all(isinstance(f, str) for f in files):
        return None
    if not all(os.path.isfile(os.path.join(out, f)) for f in files):
        return None
    return doc
