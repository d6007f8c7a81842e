"""phongval's package data: the bundled scenes (the checkout's reference_scenes/, which phongval/data/scenes links to)
and the caster's golden arrays (for `phongval regress`), so that an installed phongval validates its default scene
and runs its regression check from any folder."""

from __future__ import annotations

import os

__all__ = ["SCENES_DIR", "GOLDEN_DIR", "DEFAULT_SCENE", "scene_path"]

# realpath: in a checkout the scenes are reported where a reader finds them, reference_scenes/
SCENES_DIR = os.path.realpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "scenes"))
GOLDEN_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "golden")
DEFAULT_SCENE = os.path.join(SCENES_DIR, "plastic_and_clay_room.xml")


def scene_path(name: str) -> str:
    """The bundled scene `name` (a path relative to the scenes folder, e.g. "public/cornell_box.xml")."""
    return os.path.join(SCENES_DIR, name)
