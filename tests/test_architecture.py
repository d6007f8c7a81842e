"""The package's layering, read from its source with `ast` (no import of phongval needed).

Rules (README "Architecture"):
- imports go one way, down the pipeline: a module imports only modules of a lower layer (LAYERS below), at the top
  of the module or inside a function alike, so there is no import cycle, hidden or not;
- no module takes another module's `_private` name (`from .x import _y`, `x._y`, or a private field of another
  module's object such as `caster._embree`); what is shared is public and documented. Modules whose own name starts
  with `_` (`_embree`, `_mitsuba`) are private to the package, not to themselves: their public names may be used;
- argparse lives in the command line alone (phongval.cli: its parser, cli.args): everything below takes typed
  options.
"""

from __future__ import annotations

import ast
import os

import pytest

PACKAGE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "phongval")

# Lower layers first. A module may import modules of strictly lower layers only.
LAYERS = [
    {"analysis.culprit", "analysis.spp", "analysis.sweeps", "clock", "data", "errors", "fitting.config",
     "fitting.model", "fitting.nnls", "pipeline.provenance", "plots", "reference.direct", "reference.noise",
     "scene.resolver", "threads"},
    {"_mitsuba", "caster._embree", "fitting.data", "imageio", "reference.image", "scene.envmap", "scene.xml"},
    {"batch.survey", "fitting.statistics", "pipeline.fit_json", "pipeline.publish", "plots.figure", "reference.cache",
     "reference.phong_bsdf", "report.index", "report.mtl", "report.viewer", "scene.files", "scene.model", "testing"},
    {"bsdf.lobes", "caster.camera", "caster.lights", "fitting.degeneracy", "fitting.invariants", "fitting.optimum",
     "fitting.params", "fitting.sandwich", "fitting.table", "plots.angles", "plots.corner", "plots.maps", "plots.spp",
     "plots.study", "reference.mitsuba_scene", "reference.phong_albedo", "scene.area_lights", "scene.traverse"},
    {"bsdf.quadrature", "caster.raycast", "fitting.posterior", "fitting.selection", "fitting.summary", "plots.albedo",
     "reference.render", "report.spp", "scene.bsdf_reading", "scene.emitters", "scene.instances"},
    {"bsdf.intrinsic", "bsdf.physical", "bsdf.views", "caster.shading", "fitting.weights", "reference.correspondence",
     "scene.shapes"},
    {"analysis.departure", "bsdf.conversion", "caster.render", "fitting.fit", "plots.halfdiff", "plots.lobes",
     "reference", "reference.textures", "scene.reader"},
    {"bsdf", "caster.basis", "fitting", "fitting.family", "fitting.transport", "pipeline.bsdf_view", "pipeline.needs",
     "plots.sweeps", "scene"},
    {"analysis.lighting", "analysis.study", "caster.adaptive", "pipeline.results", "regress", "report.tables"},
    {"analysis", "caster", "pipeline.options", "report.verdict"},
    {"batch.manifest", "cli.args", "pipeline.reuse", "pipeline.stages", "report.page"},
    {"batch.tables", "pipeline.export", "pipeline.spp_auto", "report"},
    {"pipeline.pages"},
    {"pipeline.validate"},
    {"batch.jobs", "pipeline"},
    {"batch.drivers"},
    {"batch", "cli.commands"},
    {"__main__", "cli"},
]
RANK = {m: i for i, layer in enumerate(LAYERS) for m in layer}


def _dotted(path: str) -> str:
    """phongval/fitting/fit.py -> 'fitting.fit'; phongval/fitting/__init__.py -> 'fitting' (the package's facade)."""
    rel = os.path.relpath(path, PACKAGE)[:-3].replace(os.sep, ".")
    return rel[:-len(".__init__")] if rel.endswith(".__init__") else rel


def modules() -> dict[str, tuple[ast.Module, bool]]:
    """{dotted name: (parsed module, is a package's __init__)} of every module of the package but its own
    __init__."""
    out = {}
    for d, _, fs in os.walk(PACKAGE):
        for f in sorted(fs):
            path = os.path.join(d, f)
            if f.endswith(".py") and path != os.path.join(PACKAGE, "__init__.py"):
                with open(path) as fh:
                    out[_dotted(path)] = (ast.parse(fh.read(), filename=f), f == "__init__.py")
    return out


def _resolve(name: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The dotted module (relative to phongval) a relative `from` import in module `name` refers to."""
    base = name.split(".") if is_package else name.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
    return ".".join(base + ([node.module] if node.module else []))


def package_imports(tree: ast.Module, name: str = "", is_package: bool = False) -> list[tuple[str, list[str], int]]:
    """(module imported, names taken from it, line) for every import of a phongval module, anywhere in the file;
    `from . import a` imports module a of the package."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level >= 1:
            target = _resolve(name, is_package, node)
            if node.module is None:  # from . import a, b
                for a in node.names:
                    found.append((f"{target}.{a.name}" if target else a.name, [], node.lineno))
            else:
                found.append((target or "__init__", [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "phongval":
            parts = node.module.split(".")
            found.append((".".join(parts[1:]) if len(parts) > 1 else "__init__", [a.name for a in node.names],
                          node.lineno))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("phongval."):
                    found.append((a.name.split(".", 1)[1], [], node.lineno))
    return found


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


MODULES = modules()


def _facades() -> set[str]:
    """Subpackages whose __init__ re-exports names of their own submodules (a user's entry point, not a place
    where anything is defined)."""
    out = set()
    for m, (tree, pkg) in MODULES.items():
        if pkg and any(t.startswith(m + ".") for t, _, _ in package_imports(tree, m, True)):
            out.add(m)
    return out


FACADES = _facades()


def imports_of(name: str) -> list[tuple[str, list[str], int]]:
    tree, pkg = MODULES[name]
    return package_imports(tree, name, pkg)


def test_every_module_has_a_layer():
    assert sorted(set(MODULES) - set(RANK)) == [], "add new modules to LAYERS"
    assert sorted(set(RANK) - set(MODULES)) == [], "LAYERS names modules that do not exist"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_go_down_the_layers(name):
    wrong = [(target, line) for target, _, line in imports_of(name)
             if target in RANK and RANK[target] >= RANK[name]]
    assert wrong == [], f"{name} (layer {RANK[name]}) imports modules of its own or a higher layer: {wrong}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_modules_import_the_module_that_defines_a_name(name):
    """Inside the package a module imports from the module that defines a name, not from a subpackage's facade
    (its __init__, which re-exports the public names for users): the layers then say exactly what needs what."""
    if name in FACADES:
        return
    via = [(target, line) for target, _, line in imports_of(name) if target in FACADES]
    assert via == [], f"{name} imports through a package facade: {via}"


def needed_layers() -> list[set[str]]:
    """The layering the imports need: each module one layer above the highest module it imports (layer 0 for a
    module that imports none), i.e. its longest chain of imports. Assumes no cycle (test_no_import_cycle)."""
    deps = {m: {t for t, _, _ in imports_of(m) if t in MODULES and t != m} for m in MODULES}
    depth: dict[str, int] = {}

    def level(m, seen=()):
        if m not in depth:
            if m in seen:
                raise AssertionError(f"import cycle through {m}")
            depth[m] = 1 + max((level(t, seen + (m,)) for t in deps[m]), default=-1)
        return depth[m]

    for m in MODULES:
        level(m)
    return [{m for m, d in depth.items() if d == i} for i in range(max(depth.values()) + 1)]


def test_the_layer_list_is_what_the_modules_need():
    """LAYERS documents the architecture: it must be exactly the layering the imports need (no module placed
    higher than its imports require, so the list cannot drift from the code). To update it, print
    needed_layers()."""
    need = needed_layers()
    assert [sorted(layer) for layer in LAYERS] == [sorted(layer) for layer in need], (
        "LAYERS differs from the imports; they need:\n" + "\n".join(f"    {sorted(layer)}," for layer in need))


def test_no_import_cycle():
    graph = {m: {t for t, _, _ in imports_of(m) if t in MODULES} for m in MODULES}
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


PUBLIC_UNDERSCORE = {("os", "_exit")}  # the standard library's documented names that begin with an underscore


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_taken_from_another_module(name):
    tree = MODULES[name][0]
    bad = [(t, n, line) for t, names, line in imports_of(name) for n in names if _private(n)]
    # attribute access to a private name of anything but the module's own objects (self, cls)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                continue
            if (ast.unparse(base), node.attr) in PUBLIC_UNDERSCORE:
                continue
            bad.append((ast.unparse(base), node.attr, node.lineno))
    assert bad == [], f"{name} takes private names of other modules: {bad}"


@pytest.mark.parametrize("name", sorted(m for m in MODULES if m != "cli" and not m.startswith("cli.")))
def test_argparse_only_in_the_cli(name):
    used = [node.lineno for node in ast.walk(MODULES[name][0])
            if isinstance(node, (ast.Import, ast.ImportFrom))
            and any(a.name == "argparse" for a in node.names) | (getattr(node, "module", None) == "argparse")]
    assert used == [], f"{name} imports argparse at lines {used}"


def test_the_checks_see_a_violation():
    """The rules catch what they are for, on a made-up module (so an empty walk cannot pass them)."""
    tree = ast.parse("from .cli import _label\nimport argparse\nx = caster._embree\n")
    imports = package_imports(tree, "report")
    assert imports == [("cli", ["_label"], 1)] and _private("_label") and not _private("__all__")
    assert any(isinstance(n, ast.Attribute) and _private(n.attr) for n in ast.walk(tree))


# ------------------------------------------------------------------------------------ one concept per module
MAX_LINES = 500  # issue 21: a module over this holds more than one concept
# numba kernel modules, where each kernel is written loop by loop, may go to KERNEL_MAX_LINES, each for a reason
KERNEL_MAX_LINES = 800
KERNEL_MODULES = {}  # {module: why it needs more than MAX_LINES}; none does today


def _path(name: str) -> str:
    rel = name.replace(".", os.sep)
    pkg = os.path.join(PACKAGE, rel, "__init__.py")
    return pkg if os.path.isfile(pkg) else os.path.join(PACKAGE, rel + ".py")


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_size(name):
    with open(_path(name)) as fh:
        n = sum(1 for _ in fh)
    cap = KERNEL_MAX_LINES if name in KERNEL_MODULES else MAX_LINES
    assert n <= cap, f"{name} has {n} lines, over {cap}: split it by concept"


def _imported_top_level(tree: ast.Module) -> list[tuple[str, int]]:
    """(top-level package, line) of every absolute import in a file."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name.split(".")[0], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module.split(".")[0], node.lineno))
    return out


PLOTTING = {"matplotlib", "corner"}  # corner draws with matplotlib


@pytest.mark.parametrize("name", sorted(MODULES))
def test_only_the_plotting_layer_imports_matplotlib(name):
    """colour-science's rule: the plots (phongval.plots) import the computing modules, never the other way; so no
    module outside plots/ imports matplotlib (or corner), and Agg is set up in one place (plots.figure)."""
    if name == "plots" or name.startswith("plots."):
        return
    bad = [(m, line) for m, line in _imported_top_level(MODULES[name][0]) if m in PLOTTING]
    assert bad == [], f"{name} imports a plotting library outside phongval.plots: {bad}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_elementtree_only_in_the_xml_module(name):
    """Every read or edit of a scene's XML text goes through phongval.scene.xml (issue 21)."""
    if name == "scene.xml":
        return
    tree = MODULES[name][0]
    bad = [line for m, line in _imported_top_level(tree) if m == "xml"]
    assert bad == [], f"{name} imports xml (ElementTree) at lines {bad}; edit scene XML through phongval.scene.xml"


def _string_constants(tree: ast.Module) -> list[tuple[str, int]]:
    """String constants that are not docstrings."""
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docs.add(id(first.value))
    return [(n.value, n.lineno) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


@pytest.mark.parametrize("name", sorted(MODULES))
def test_the_package_does_not_read_the_checkout(name):
    """An installed phongval has no tests/, tools/ or benchmarks/ (its data are phongval/data): no path into them."""
    bad = [(s, line) for s, line in _string_constants(MODULES[name][0])
           if s in ("tests", "tools", "benchmarks", "reference_scenes") or s.startswith(("tests/", "tools/"))]
    assert bad == [], f"{name} names a folder of the checkout: {bad}"


ROOT = os.path.dirname(PACKAGE)


@pytest.mark.parametrize("folder", ["tools", "benchmarks"])
def test_tools_and_benchmarks_import_nothing_from_tests(folder):
    """Helpers that tests and tools both need live in the package (phongval.testing), so neither side reaches into
    the other: no `import tests...`, no test module, no tests/ folder put on sys.path."""
    bad = []
    for f in sorted(os.listdir(os.path.join(ROOT, folder))):
        if not f.endswith(".py"):
            continue
        with open(os.path.join(ROOT, folder, f)) as fh:
            tree = ast.parse(fh.read(), filename=f)
        bad += [f"{f}:{line} imports {m}" for m, line in _imported_top_level(tree)
                if m == "tests" or m.startswith("test_") or m in ("helpers", "pixel_sums")]
        bad += [f"{f}:{line} names {s!r}" for s, line in _string_constants(tree) if s == "tests"]
    assert bad == []


def test_the_new_checks_see_violations():
    """The checks above fail where they should, on made-up code (so an empty walk cannot pass them)."""
    tree = ast.parse("import matplotlib.pyplot as plt\nfrom corner import corner\nimport xml.etree.ElementTree as ET\n"
                     "p = os.path.join(root, 'tests', 'golden')\n")
    assert [m for m, _ in _imported_top_level(tree)] == ["matplotlib", "corner", "xml"]
    assert ("tests", 4) in _string_constants(tree)
    assert _string_constants(ast.parse('"""a docstring naming tests"""\n')) == []
