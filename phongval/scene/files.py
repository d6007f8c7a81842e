"""The files a scene reads, found as Mitsuba finds them, and their digests (for cache and run keys)."""

from __future__ import annotations

import hashlib
import os

from .._mitsuba import isolated_file_resolver, mitsuba
from .resolver import resolve
from .xml import spectrum_files


# ------------------------------------------------------------------------------------- files Mitsuba reads
def parameter_pairs(parameters) -> tuple[tuple[str, str], ...]:
    """Load-time parameters ($name values) as sorted (name, value) string pairs."""
    if not parameters:
        return ()
    items = parameters.items() if isinstance(parameters, dict) else parameters
    return tuple(sorted((str(k), str(v)) for k, v in items))


def parse_scene(mi, path: str, parameters: tuple[tuple[str, str], ...]):
    """Mitsuba's own parse of the scene (includes expanded, $names substituted, defaults applied) and the search
    paths: those the scene's `<path>` entries added to Mitsuba's file resolver, and those it held before."""
    config = mi.parser.ParserConfig(mi.variant())
    with isolated_file_resolver(mi):
        before = _search_paths(mi.file_resolver())
        state = mi.parser.parse_file(config, path, **dict(parameters))
        added = [p for p in _search_paths(mi.file_resolver()) if p not in before]
    return state, added, before


def _search_paths(resolver) -> list[str]:
    return [str(resolver[i]) for i in range(len(resolver))]


def referenced_files(path: str, parameters=None) -> tuple[str, ...]:
    """Absolute paths of the XML file, every XML file it `<include>`s (recursively), and every file any of them
    names in a `filename` property (meshes, textures, environment maps), as Mitsuba resolves them: with `$name`
    parameters substituted (`parameters`, else each `<default>`), searched in the scene's `<path>` folders, then
    beside the main scene file (not beside an included file), then in Mitsuba's other search paths. A scene
    Mitsuba cannot parse gives the XML file alone (loading it reports the error). Mitsuba's own resolver is
    restored afterwards."""
    mi = mitsuba(variant_or_default())
    try:
        parsed = parse_scene(mi, path, parameter_pairs(parameters))
    except RuntimeError:  # Mitsuba's parse error: load_scene reports it with its file, line and column
        return (os.path.abspath(path),)
    return files_of(mi, path, parsed, parameter_pairs(parameters))


def files_of(mi, path: str, parsed, parameters: tuple[tuple[str, str], ...] = ()) -> tuple[str, ...]:
    """The files of `referenced_files` from a `parse_scene` result (state, added search paths, earlier ones)."""
    state, added, before = parsed
    main = os.path.abspath(path)
    xmls = [os.path.abspath(str(f)) for f in state.files]
    out = dict.fromkeys([main] + xmls)
    string = mi.Properties.Type.String
    names = [node.props["filename"] for node in state.nodes
             if "filename" in node.props.keys() and node.props.type("filename") == string]
    for name in names + spectrum_files(xmls, parameters):
        found = resolve(name, added + [os.path.dirname(main)] + before)
        if found is not None:
            out[found] = None
    return tuple(out)


def variant_or_default() -> str:
    """The Mitsuba variant already set in this process, else scalar_rgb (scene reading needs no other)."""
    import mitsuba as mi  # heavy: imported only where a scene is read

    return mi.variant() or "scalar_rgb"


def file_digest(paths) -> str:
    """SHA-256 over the bytes of the given files (in order)."""
    h = hashlib.sha256()
    for p in paths:
        h.update(os.path.basename(p).encode())
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()
