"""The package's layering, read from its source with `ast` (no import of phongval needed).

Rules (README "Architecture"):
- imports go one way, down the pipeline: a module imports only modules of a lower layer (LAYERS below), at the top
  of the module or inside a function alike, so there is no import cycle, hidden or not;
- no module takes another module's `_private` name (`from .x import _y`, `x._y`, or a private field of another
  module's object such as `caster._embree`); what is shared is public and documented. Modules whose own name starts
  with `_` (`_embree`, `_mitsuba`) are private to the package, not to themselves: their public names may be used;
- argparse lives in the command line alone (cli.py and its parser, cli_args.py): everything below takes typed
  options.
"""

from __future__ import annotations

import ast
import os

import pytest

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "phongval")

# Lower layers first. A module may import modules of strictly lower layers only.
LAYERS = [
    {"errors", "noise", "_embree"},
    {"viewer"},
    {"imageio", "_mitsuba", "envmap", "scene_xml"},
    {"scene", "mitsuba_phong"},
    {"raycast"},
    {"shading", "reference"},
    {"adaptive", "fitting", "lobe", "textures"},
    {"analysis", "regress", "lighting", "transport_fit", "family"},
    {"report"},
    {"spp_figure"},
    {"pipeline", "sweeps"},
    {"study", "batch"},
    {"cli_args"},
    {"cli"},
    {"__main__"},
]
RANK = {m: i for i, layer in enumerate(LAYERS) for m in layer}


def modules() -> dict[str, ast.Module]:
    out = {}
    for f in sorted(os.listdir(PACKAGE)):
        if f.endswith(".py") and f != "__init__.py":
            with open(os.path.join(PACKAGE, f)) as fh:
                out[f[:-3]] = ast.parse(fh.read(), filename=f)
    return out


def package_imports(tree: ast.Module) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every import of a phongval module, anywhere in the file."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module is None:  # from . import a, b
                for a in node.names:
                    found.append((a.name, [], node.lineno))
            else:
                found.append((node.module.split(".")[0], [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("phongval"):
            parts = node.module.split(".")
            found.append((parts[1] if len(parts) > 1 else "__init__", [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("phongval."):
                    found.append((a.name.split(".")[1], [], node.lineno))
    return found


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


MODULES = modules()


def test_every_module_has_a_layer():
    assert sorted(set(MODULES) - set(RANK)) == [], "add new modules to LAYERS"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_go_down_the_layers(name):
    wrong = [(target, line) for target, _, line in package_imports(MODULES[name])
             if target in RANK and RANK[target] >= RANK[name]]
    assert wrong == [], f"{name} (layer {RANK[name]}) imports modules of its own or a higher layer: {wrong}"


def test_no_import_cycle():
    graph = {m: {t for t, _, _ in package_imports(tree) if t in MODULES} for m, tree in MODULES.items()}
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in graph[m]:
            if state.get(t) == 1:
                raise AssertionError(f"import cycle: {' -> '.join(path + [m, t])}")
            if t not in state:
                visit(t, path + [m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_taken_from_another_module(name):
    tree = MODULES[name]
    bad = [(t, n, line) for t, names, line in package_imports(tree) for n in names if _private(n)]
    # attribute access to a private name of anything but the module's own objects (self, cls)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            bad.append((ast.unparse(base), node.attr, node.lineno))
    assert bad == [], f"{name} takes private names of other modules: {bad}"


@pytest.mark.parametrize("name", sorted(set(MODULES) - {"cli", "cli_args"}))
def test_argparse_only_in_the_cli(name):
    used = [node.lineno for node in ast.walk(MODULES[name])
            if isinstance(node, (ast.Import, ast.ImportFrom))
            and any(a.name == "argparse" for a in node.names) | (getattr(node, "module", None) == "argparse")]
    assert used == [], f"{name} imports argparse at lines {used}"


def test_the_checks_see_a_violation():
    """The rules catch what they are for, on a made-up module (so an empty walk cannot pass them)."""
    tree = ast.parse("from .cli import _label\nimport argparse\nx = caster._embree\n")
    imports = package_imports(tree)
    assert imports == [("cli", ["_label"], 1)] and _private("_label") and not _private("__all__")
    assert any(isinstance(n, ast.Attribute) and _private(n.attr) for n in ast.walk(tree))
