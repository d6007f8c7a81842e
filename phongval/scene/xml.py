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


def parse_xml_file(path: str) -> ET.Element:
    """The root element of an XML file; a SceneError naming the file when it does not parse or cannot be read."""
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
                sub = parse_xml_file(found)
                _expand(sub, found, state, depth + 1)
                idx = list(parent).index(child)
                parent.remove(child)
                for k, node in enumerate(list(sub)):
                    parent.insert(idx + k, node)


def expand_scene_xml(path: str, parameters=()) -> ExpandedScene:
    """The scene file `path` as one tree (see the module docstring). parameters : (name, value) pairs or a dict of
    load-time `$name` values, which take precedence over the file's <default>s."""
    items = parameters.items() if isinstance(parameters, dict) else parameters
    state = ExpandedScene(root=parse_xml_file(path), search_dirs=[os.path.dirname(os.path.abspath(path))],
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


# ------------------------------------------------------------------------------------- BSDFs replaced in a scene
@dataclass(frozen=True)
class BsdfElement:
    """A BSDF to write into a scene file: its plugin type and its properties as (tag, name, value) triples, each
    written as `<tag name="name" value="value"/>` in order (e.g. ("rgb", "k_d", "0.1, 0.2, 0.3"))."""
    plugin: str
    properties: tuple[tuple[str, str, str], ...] = ()

    def element(self, bsdf_id: str | None = None) -> ET.Element:
        el = ET.Element("bsdf", {"type": self.plugin})
        if bsdf_id is not None:
            el.set("id", bsdf_id)
        for tag, name, value in self.properties:
            ET.SubElement(el, tag, {"name": name, "value": value})
        return el


def _replace_bsdf(old: ET.Element, name: str | None, new: BsdfElement) -> ET.Element:
    """The replacement of BSDF element `old`: `new`, inside `old`'s twosided wrapper when it has one (the caster's
    two-sided materials flip N towards the viewer, as twosided does)."""
    if old.get("type") == "twosided":
        wrapper = ET.Element("bsdf", {k: v for k, v in old.attrib.items()})
        wrapper.append(new.element(None))
        wrapper.tail = old.tail
        return wrapper
    el = new.element(name if old.get("id") is not None else None)
    el.tail = old.tail
    return el


def _find_bsdf(root: ET.Element, bsdf_id: str | None) -> ET.Element | None:
    if bsdf_id is None:
        return None
    for el in root.iter("bsdf"):
        if el.get("id") == bsdf_id:
            return el
    return None


def _replace_shape_bsdf(root: ET.Element, shape: ET.Element, new: BsdfElement) -> None:
    """Give `shape` alone the BSDF `new`: its nested BSDF replaced, a shared one by reference or Mitsuba's default
    diffuse replaced by a BSDF of its own (inside the shared BSDF's twosided wrapper when it has one)."""
    inner = [j for j, c in enumerate(shape) if c.tag in ("bsdf", "ref")]
    old = shape[inner[0]] if inner else None
    if old is not None and old.tag == "bsdf":
        shape[inner[0]] = _replace_bsdf(old, None, new)
        return
    el = new.element(None)
    if old is None:
        shape.append(el)
        return
    ref = _find_bsdf(root, old.get("id"))
    if ref is not None and ref.get("type") == "twosided":
        el = _replace_bsdf(ref, None, new)
    el.tail = old.tail
    shape[inner[0]] = el


def _replace_materials(root: ET.Element, todo: dict[str, BsdfElement], shape_materials,
                       group_members=None) -> set[str]:
    """Replace, in place, each BSDF declared with an id in `todo`, each shape group's unnamed BSDF named in
    `group_members` (see `rewrite_bsdfs`), and each shape whose own material is in `todo`. The tree has its
    includes inlined, so the groups' numbering is the whole scene's. Returns the names replaced."""
    done: set[str] = set()
    by_member = {k: name for name, k in (group_members or {}).items() if name in todo}
    members = [c for g in root.iter("shape") if g.get("type") == "shapegroup" for c in g if c.tag == "shape"]
    for k, name in by_member.items():
        inner = [j for j, c in enumerate(members[k]) if c.tag == "bsdf" and c.get("id") is None
                 ] if k < len(members) else []  # a named BSDF is found by its id below
        if inner:
            members[k][inner[0]] = _replace_bsdf(members[k][inner[0]], None, todo[name])
            done.add(name)
    declared = {el.get("id") for el in root.iter("bsdf") if el.get("id")}

    def walk(parent):
        for i, child in enumerate(list(parent)):
            if child.tag == "bsdf" and child.get("id") in todo and child.get("id") not in done:
                name = child.get("id")
                parent[i] = _replace_bsdf(child, name, todo[name])
                done.add(name)
                continue
            walk(child)

    walk(root)
    for k, shape in enumerate(shape_elements(root)):
        key = shape.get("id") if shape_materials is None else (
            shape_materials[k] if k < len(shape_materials) else None)
        if key in todo and key not in done and key not in declared:
            _replace_shape_bsdf(root, shape, todo[key])
            done.add(key)
    return done


def _relocate(root: ET.Element, expanded: ExpandedScene, out_dir: str) -> None:
    """Make the tree read the same files from `out_dir`: relative file names resolved as Mitsuba resolves them
    and rewritten relative to out_dir, the search folders given as <path>s (in Mitsuba's order: each <path> is
    prepended, so the first to search comes last), and the load-time values as <default>s."""
    for el in root.iter():
        attr = "value" if el.tag == "string" and el.get("name") == "filename" else (
            "filename" if el.tag == "spectrum" and el.get("filename") else None)
        value = el.get(attr) if attr else None
        if value and not os.path.isabs(value):
            found = resolve(substitute(value, expanded.values), expanded.search_dirs)
            if found is not None and "$" not in value:
                el.set(attr, os.path.relpath(found, out_dir))
    for d in reversed(expanded.search_dirs):
        path_el = ET.Element("path", {"value": os.path.relpath(d, out_dir)})
        root.insert(0, path_el)
    defaults = {el.get("name"): el for el in root.iter("default")}
    for name, value in expanded.values.items():
        if name in defaults:
            defaults[name].set("value", value)
        else:
            root.insert(0, ET.Element("default", {"name": name, "value": value}))


def rewrite_bsdfs(scene_xml_path: str, bsdfs: dict[str, BsdfElement], out_dir: str, shape_materials=None,
                  parameters=(), group_members: dict[str, int] | None = None) -> tuple[str, set[str]]:
    """(XML text, names replaced): the scene file `scene_xml_path` as one file with the BSDF of every material in
    `bsdfs` replaced, reading the same files from folder `out_dir`.

    Material names are phongval's (phongval.scene): a BSDF's id, or for a shape with a material of its own (an
    unnamed BSDF, Mitsuba's default diffuse, an emitting shape) the name in `shape_materials` (a sequence: the
    material name of shape i of Mitsuba's Scene.shapes(), from `Scene.shape_materials()`); without it such a shape
    is named by its id. The scene's `<include>`s are inlined and its search folders given as `<path>`s, so the
    materials of included files are replaced too; relative file names are rewritten relative to out_dir.
    parameters : the load-time `$name` values, written as the file's `<default>`s. group_members: {material name:
    k} for a material that is the unnamed BSDF of a shape inside a `shapegroup`, k the shape's number among the
    file's shape groups' shapes in the file's order (`TriangleMesh.member`); such a BSDF is replaced where it is,
    so every instance of the group shows the new material."""
    expanded = expand_scene_xml(scene_xml_path, parameters)
    root = expanded.root
    done = _replace_materials(root, dict(bsdfs), shape_materials, group_members)
    _relocate(root, expanded, os.path.abspath(out_dir))
    ET.indent(root, space="    ")  # the replaced elements come in unindented; the bundled scenes use 4 spaces
    return ET.tostring(root, encoding="unicode"), done


# ------------------------------------------------------------------------------- the white-Lambertian scene
_WHITE = "1, 1, 1"


def _white_bsdf(el: ET.Element, twosided: bool) -> None:
    """Turn element `el` into a white Lambertian BSDF in place (its id kept), two-sided if it was."""
    keep = {k: v for k, v in el.attrib.items() if k in ("id", "name")}
    el.clear()
    el.attrib.update(keep)
    if twosided:
        el.set("type", "twosided")
        inner = ET.SubElement(el, "bsdf", {"type": "diffuse"})
    else:
        el.set("type", "diffuse")
        inner = el
    ET.SubElement(inner, "rgb", {"name": "reflectance", "value": _WHITE})


def white_lambertian_xml(path: str, parameters=()) -> str:
    """The scene file `path` with every BSDF replaced by a white Lambertian (reflectance 1; `twosided` kept
    two-sided), as XML text that loads from any folder: includes are inlined, and the scene's own folder, its
    <path> folders and those of included files are given as absolute <path> entries first. Shapes without a BSDF
    (Mitsuba's default diffuse 0.5) get a white one too. Emitters, sensor, integrator and geometry are kept."""
    expanded = expand_scene_xml(path, parameters)
    root = expanded.root
    parent = {c: p for p in root.iter() for c in p}
    bsdf_ids = set()
    for el in list(root.iter("bsdf")):
        top = parent.get(el) is root or parent.get(el).tag == "shape"
        if not top:
            continue
        if el.get("id"):
            bsdf_ids.add(el.get("id"))
        _white_bsdf(el, el.get("type") == "twosided")
    for shape in root.iter("shape"):
        if shape.get("type") in ("shapegroup", "instance"):
            continue
        has = any(c.tag == "bsdf" or (c.tag == "ref" and c.get("id") in bsdf_ids) for c in shape)
        if not has:
            _white_bsdf(ET.SubElement(shape, "bsdf"), False)
    for d in reversed(expanded.search_dirs):  # Mitsuba prepends each <path>: the first to search comes last
        root.insert(0, ET.Element("path", {"value": d}))
    return ET.tostring(root, encoding="unicode")


# ------------------------------------------------------------------------------------- batch sweeps' variants
def parse_xml_bytes(data: bytes) -> ET.Element:
    """The root element of a scene file's bytes; a SceneError with the parser's message when they are not XML."""
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise SceneError(str(exc)) from None


def bsdf_ids(root: ET.Element) -> list[str]:
    """The ids of the scene's BSDF elements, in document order."""
    return [b.get("id") for b in root.iter("bsdf") if b.get("id")]


def bsdf_parameter(root: ET.Element, bsdf: str, param: str):
    """(the BSDF element with id `bsdf`, its descendant named `param` or None); the BSDF is None when absent."""
    for el in root.iter("bsdf"):
        if el.get("id") == bsdf:
            for child in el.iter():
                if child is not el and child.get("name") == param and child.tag != "bsdf":
                    return el, child
            return el, None
    return None, None


def scene_variant(source: str, root_text: bytes, params: tuple, comment: str) -> bytes:
    """The bytes of scene file `source` (its text `root_text`) with each (`bsdf.param`, value) of `params` set: an
    existing property's value replaced, a missing one added (float or string). Relative file names (meshes,
    textures) are made absolute so the variant loads from any folder; `comment` heads the file."""
    root = ET.fromstring(root_text)
    base = os.path.dirname(os.path.abspath(source))
    for el in root.iter():
        if el.get("name") == "filename" and el.get("value") and not os.path.isabs(el.get("value")):
            el.set("value", os.path.join(base, el.get("value")))
    for name, value in params:
        bsdf, param = name.split(".", 1)
        el, child = bsdf_parameter(root, bsdf, param)
        text = repr(value) if isinstance(value, float) else str(value)
        if child is None:
            ET.SubElement(el, "float" if isinstance(value, float) else "string", {"name": param, "value": text})
        else:
            child.set("value", text)
    return f"<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<!-- {comment} -->\n".encode() + ET.tostring(root) + b"\n"


def declared_integrator(path: str) -> str | None:
    """The plugin type of the scene file's top-level `<integrator>` as written (None when there is none or the file
    does not parse: Mitsuba's own default then applies)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None
    el = root.find("integrator")
    return el.get("type") if el is not None else None


# ------------------------------------------------------------------------- the scenes of a folder (survey)
def _parse_or_none(path: str):
    """The root element of `path`, or None when it is not well-formed XML."""
    try:
        return ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return None


def _includes(path: str, root) -> list[str]:
    """The files `root` (parsed from `path`) <include>s, found as Mitsuba finds them: beside `path`, then in each
    <path> folder (relative to `path`'s folder). Names with $parameters, or not found, are left out."""
    here = os.path.dirname(os.path.abspath(path))
    folders = [here] + [os.path.join(here, p.get("value", "")) for p in root.iter("path")]
    found = []
    for inc in root.iter("include"):
        name = inc.get("filename", "")
        if "$" in name:
            continue
        for folder in folders:
            cand = os.path.normpath(os.path.join(folder, name))
            if os.path.isfile(cand):
                found.append(cand)
                break
    return found


def _has_sensor(path: str, root, depth: int = 0) -> bool:
    """Whether `root` has a <sensor>, directly or in a file it <include>s."""
    if root.find("sensor") is not None:
        return True
    return depth < 8 and any(sub is not None and _has_sensor(inc, sub, depth + 1)
                             for inc in _includes(path, root) for sub in [_parse_or_none(inc)])


def _scene_or_reason(path: str, included_by: dict[str, str]) -> str | None:
    """None when `path` is a scene to validate, else why it is skipped: it is <include>d by another file, its root
    is not <scene>, or no <sensor> is reachable from it (a fragment)."""
    root = _parse_or_none(path)
    if root is None:
        return "not well-formed XML"
    if os.path.abspath(path) in included_by:
        return f"<include>d by {included_by[os.path.abspath(path)]}"
    if root.tag != "scene":
        return f"root element is <{root.tag}>, not <scene>"
    if not _has_sensor(path, root):
        return "a <scene> without a <sensor>, directly or through its <include>s (a fragment)"
    return None


def find_scene_files(folder: str) -> tuple[list[str], dict[str, str]]:
    """The scene files under `folder` (sorted) and the skipped *.xml files with why."""
    paths = []
    for base, dirs, files in os.walk(folder):
        dirs.sort()
        paths += [os.path.join(base, n) for n in sorted(files) if n.endswith(".xml")]
    included_by = {}
    for path in paths:
        root = _parse_or_none(path)
        for inc in (_includes(path, root) if root is not None else []):
            included_by.setdefault(os.path.abspath(inc), os.path.relpath(path, folder))
    scenes, skipped = [], {}
    for path in paths:
        why = _scene_or_reason(path, included_by)
        if why is None:
            scenes.append(path)
        else:
            skipped[path] = why
    return scenes, skipped
