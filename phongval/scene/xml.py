"""A Mitsuba 3 scene file as one XML tree, for the tools that rewrite a scene (fitted.xml, the white-Lambertian
lighting scene): `<include>`s inlined, found as Mitsuba finds them, with `$name` substituted in their file names.

Mitsuba resolves a relative file name (an include, a mesh, a texture) through its file resolver: the folders of the
scene's `<path>` elements, the latest first (each is prepended), then the main scene file's folder. `search_dirs`
gives that order, so a rewritten scene that lists them as absolute (or re-relativised) `<path>`s, or resolves each
name through `resolve`, reads the same files from any folder. `shape_elements` lists the `<shape>` elements in the
order of Mitsuba's `Scene.shapes()` (document order after inlining; a shapegroup's members are not the scene's)."""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from ..errors import SceneError
from .resolver import resolve

__all__ = ["ExpandedScene", "expand_scene_xml", "substitute", "shape_elements", "spectrum_files", "check_sizes"]

MAX_INCLUDE_DEPTH = 16


@dataclass
class ExpandedScene:
    """root : the scene's root element with every <include> replaced by the included file's children (and no
    <path> elements); search_dirs : absolute folders, Mitsuba's resolution order; values : the $name values
    (each <default>, overridden by the load-time parameters)."""
    root: ET.Element
    search_dirs: list[str]
    values: dict[str, str]


def substitute(text: str, values: dict[str, str]) -> str:
    """`text` with each `$name` replaced by its value (unknown names are left as they are, as Mitsuba reports)."""
    return re.sub(r"\$(\w+)", lambda m: values.get(m.group(1), m.group(0)), text)


def _parse(path: str) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SceneError(f"{path}: not valid XML ({exc})") from None
    except OSError as exc:
        raise SceneError(f"{path}: {exc.strerror or exc}") from None


def _expand(root: ET.Element, path: str, state: ExpandedScene, depth: int) -> None:
    """Inline `root`'s includes in place (depth first, in document order), collecting <default>s and <path>s."""
    if depth > MAX_INCLUDE_DEPTH:
        raise SceneError(f"{path}: <include> nested more than {MAX_INCLUDE_DEPTH} deep")
    here = os.path.dirname(os.path.abspath(path))
    for parent in [root] + [el for el in root.iter() if el is not root]:
        for child in list(parent):
            if child.tag == "default" and child.get("name"):
                state.values.setdefault(child.get("name"), child.get("value", ""))
            elif child.tag == "path" and child.get("value") is not None:
                value = substitute(child.get("value"), state.values)
                folder = value if os.path.isabs(value) else os.path.normpath(os.path.join(here, value))
                state.search_dirs.insert(0, folder)
                parent.remove(child)
            elif child.tag == "include":
                name = substitute(child.get("filename", ""), state.values)
                found = resolve(name, state.search_dirs + [here])
                if found is None or not os.path.isfile(found):
                    raise SceneError(f"{path}: <include filename={name!r}>: file not found; expected it beside "
                                     f"the scene or in one of its <path> folders")
                sub = _parse(found)
                _expand(sub, found, state, depth + 1)
                idx = list(parent).index(child)
                parent.remove(child)
                for k, node in enumerate(list(sub)):
                    parent.insert(idx + k, node)


def expand_scene_xml(path: str, parameters=()) -> ExpandedScene:
    """The scene file `path` as one tree (see the module docstring). parameters : (name, value) pairs or a dict of
    load-time `$name` values, which take precedence over the file's <default>s."""
    items = parameters.items() if isinstance(parameters, dict) else parameters
    state = ExpandedScene(root=_parse(path), search_dirs=[os.path.dirname(os.path.abspath(path))],
                          values={str(k): str(v) for k, v in items})
    _expand(state.root, path, state, 0)
    return state


def shape_elements(root: ET.Element) -> list[ET.Element]:
    """The <shape> elements that are the scene's shapes, in the order of Mitsuba's Scene.shapes(): document order,
    leaving out shapegroups and the shapes inside them."""
    out = []

    def walk(el):
        for child in el:
            if child.tag == "shape":
                if child.get("type") == "shapegroup":
                    continue
                out.append(child)
            walk(child)

    walk(root)
    return out


def spectrum_files(xmls: list[str], parameters: tuple[tuple[str, str], ...]) -> list[str]:
    """`<spectrum filename="..."/>` files: Mitsuba's parser reads them into values, so its state no longer names
    them; they are taken from the XML files, with `$name` replaced by the load-time value or the `<default>`."""
    trees = []
    for f in xmls:
        try:
            trees.append(ET.parse(f).getroot())
        except (ET.ParseError, OSError):  # Mitsuba parsed these files; nothing is lost if ElementTree cannot
            continue
    values = {el.get("name"): el.get("value", "") for root in trees for el in root.iter("default")}
    values.update(dict(parameters))
    out = []
    for root in trees:
        for el in root.iter("spectrum"):
            name = el.get("filename")
            if name:
                out.append(re.sub(r"\$(\w+)", lambda m: values.get(m.group(1), m.group(0)), name))
    return out


_POSITIVE = {"film": ("width", "height", "crop_width", "crop_height"), "sampler": ("sample_count",)}


def check_sizes(path: str) -> None:
    """Film sizes and sample counts must be positive. Mitsuba accepts 0 and then fails on something else (a width
    of 0 is reported as a field of view out of range), so they are checked here first, naming the field."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        return  # Mitsuba reports the syntax error, with its line and column
    for tag, names in _POSITIVE.items():
        for el in root.iter(tag):
            for child in el.findall("integer"):
                name, value = child.get("name"), child.get("value", "")
                try:
                    v = int(value)
                except ValueError:
                    continue  # a $parameter, or something Mitsuba will report
                if name in names and v < 1:
                    raise SceneError(f"{path}: {tag} {el.get('type', '')} {name} is {v}; expected a positive "
                                     f"integer")
