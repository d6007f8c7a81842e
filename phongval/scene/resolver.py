"""How Mitsuba finds a relative file name (an include, a mesh, a texture, an environment map): the one resolver.

Mitsuba's file resolver holds folders in search order: the folders of the scene's `<path>` elements, the latest
first (each is prepended), then the main scene file's folder, then the resolver's earlier entries. phongval's
readers (phongval.scene.files) and rewriters (phongval.scene.xml) resolve names through `resolve` with that order,
so both find the files Mitsuba reads."""

from __future__ import annotations

import os

__all__ = ["resolve"]


def resolve(name: str, search_dirs: list[str]) -> str | None:
    """The absolute path of file `name` as Mitsuba's resolver finds it in `search_dirs` (in order), or None. An
    absolute name is taken as it is when it names a file."""
    if os.path.isabs(name):
        return name if os.path.isfile(name) else None
    for d in search_dirs:
        cand = os.path.abspath(os.path.join(d, name))
        if os.path.isfile(cand):
            return cand
    return None
