"""Instances of Mitsuba shape groups (`shapegroup` + `instance`): each instance becomes its group's shapes, placed by
the instance's to_world composed after each shape's own.

The scenes are written here: a group of two shapes instanced three times, once plainly (rotated and moved), once
mirrored (det < 0) and once non-uniformly scaled. Independent truths:
- (a) the same scene written out by hand, each copy a mesh file of its own whose vertices are T_instance @ T_own @ v
  computed here with NumPy from the group's local data, triangles reversed where the product mirrors (so that they
  keep facing outward) and normals by the inverse transpose: the caster must render the same image;
- (b) Mitsuba's own AOVs of the instanced scene at the pixel centres (its Instance code: positions, signed shading
  and geometric normals, which shape was hit);
- (c) a diffuse BSDF of reflectance rho under a point light with direct lighting is Phong-exact: K_D = rho / pi.
"""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

from phongval.caster import RayCaster, render
from phongval.reference import NORMAL_TOLERANCE, POSITION_TOLERANCE, check_correspondence, render_aov
from phongval.scene import load_scene

ROT = np.array([[np.cos(0.5), -np.sin(0.5), 0, 0], [np.sin(0.5), np.cos(0.5), 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
INSTANCES = {  # the instances' to_world
    "plain": np.array([[1, 0, 0, -1.6], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]) @ ROT,
    "mirrored": np.array([[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1.0]]),
    "stretched": np.array([[1.4, 0, 0, 1.7], [0, 0.6, 0, 0], [0, 0, 0.8, 0], [0, 0, 0, 1.0]]) @ ROT,
}
OWN = {  # each group shape's own to_world: non-commuting with the instances' (rotations, translations)
    "blob": np.array([[0.5, 0, 0, 0], [0, 0.5, 0, 0.3], [0, 0, 0.5, 0], [0, 0, 0, 1.0]]) @ ROT.T,
    "card": np.array([[0, 0, 0.35, 0.4], [0.35, 0, 0, -0.3], [0, 0.35, 0, 0.2], [0, 0, 0, 1.0]]),
    "ball": np.array([[0.3, 0, 0, 0.35], [0, 0.3, 0, -0.3], [0, 0, 0.3, 0.2], [0, 0, 0, 1.0]]),
}
RHO = {"floor": (0.5, 0.5, 0.5), "blob": (0.7, 0.4, 0.2), "card": (0.3, 0.6, 0.3), "ball": (0.2, 0.5, 0.8)}
F64_IMAGE = 1e-6  # relative: the two scenes differ by float32 rounding of vertices and transforms alone


def uv_sphere(n_lat=8, n_lon=12, faceted=False):
    """A sphere squashed in z (so its normals are not its positions): vertices (V, 3), triangles (F, 3) facing
    outward, unit vertex normals (V, 3). faceted: every triangle has its own three vertices, each with the
    triangle's normal (then interpolating normals gives the face normal, whatever their lengths)."""
    v, n, f = [], [], []
    for i in range(n_lat + 1):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            p = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
            v.append(p * [1, 1, 0.7])
            n.append(p / [1, 1, 0.7] / np.linalg.norm(p / [1, 1, 0.7]))
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            if i > 0:
                f.append((a, a + n_lon, b))
            if i < n_lat - 1:
                f.append((b, a + n_lon, b + n_lon))
    v, n, f = np.array(v), np.array(n), np.array(f)
    if faceted:
        v = v[f].reshape(-1, 3)
        fn = np.cross(v[1::3] - v[0::3], v[2::3] - v[0::3])
        n = np.repeat(fn / np.linalg.norm(fn, axis=1, keepdims=True), 3, axis=0)
        f = np.arange(len(v)).reshape(-1, 3)
    return v, f, n


def write_obj(path, v, f, n):
    with open(path, "w") as fh:
        fh.writelines("v %.17g %.17g %.17g\n" % tuple(p) for p in v)
        fh.writelines("vn %.17g %.17g %.17g\n" % tuple(q) for q in n)
        fh.writelines("f %d//%d %d//%d %d//%d\n" % tuple(x + 1 for k in t for x in (k, k)) for t in f)


def _matrix(m):
    return " ".join("%.17g" % x for x in np.asarray(m).reshape(-1))


def _head(name="floor"):
    return f"""<scene version="3.0.0">
 <integrator type="direct"/>
 <sensor type="perspective"><float name="fov" value="50"/>
  <transform name="to_world"><lookat origin="0.3,-6,2.5" target="0,0,0" up="0,0,1"/></transform>
  <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="36"/><rfilter type="box"/></film>
  <sampler type="independent"><integer name="sample_count" value="32"/></sampler></sensor>
 <emitter type="point"><point name="position" x="1" y="-4" z="5"/><rgb name="intensity" value="60"/></emitter>
 <shape type="rectangle"><transform name="to_world"><scale value="5"/><translate z="-0.9"/></transform>
  <bsdf type="diffuse" id="{name}"><rgb name="reflectance" value="{' '.join(map(str, RHO['floor']))}"/></bsdf></shape>
"""


def _bsdf(name, declared):
    if name in declared:
        return f'<ref id="{name}"/>'
    declared.add(name)
    return f'<bsdf type="diffuse" id="{name}"><rgb name="reflectance" value="{" ".join(map(str, RHO[name]))}"/></bsdf>'


def _shape(kind, name, to_world, declared, extra=""):
    return (f'<shape type="{kind}">{extra}<transform name="to_world"><matrix value="{_matrix(to_world)}"/>'
            f'</transform>{_bsdf(name, declared)}</shape>\n')


def instanced_xml(members: dict[str, tuple[str, str]]) -> str:
    """members: {name: (Mitsuba shape type, extra XML)}; the group `grp` holds them with their OWN transforms."""
    declared: set[str] = set()
    group = "".join(_shape(kind, name, OWN[name], declared, extra) for name, (kind, extra) in members.items())
    placed = "".join(f'<shape type="instance" id="{i}"><ref id="grp"/><transform name="to_world"><matrix '
                     f'value="{_matrix(T)}"/></transform></shape>\n' for i, T in INSTANCES.items())
    return _head() + f'<shape type="shapegroup" id="grp">{group}</shape>\n' + placed + "</scene>\n"


CARD = (np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]), np.array([[0, 1, 2], [2, 3, 0]]),
        np.tile([0.0, 0, 1], (4, 1)))  # Mitsuba's rectangle: [-1, 1]^2 in z = 0, normal +z


def flattened_xml(folder, local: dict, order=lambda T, own: T @ own) -> str:
    """The instanced scene of group {blob: faceted mesh, card: rectangle} written out by hand: one OBJ per copy in
    world space. order: how an instance's T and a shape's own transform compose (Mitsuba: T after own)."""
    declared: set[str] = set()
    out = []
    for i, T in INSTANCES.items():
        for name, (v, f, n) in local.items():
            M = order(T, OWN[name])
            A = M[:3, :3]
            vw = v @ A.T + M[:3, 3]
            nw = n @ np.linalg.inv(A)
            nw /= np.linalg.norm(nw, axis=1, keepdims=True)
            fw = f[:, ::-1] if np.linalg.det(A) < 0 else f  # a mirror turns the winding: turn it back
            file = f"{i}_{name}.obj"
            write_obj(os.path.join(folder, file), vw, fw, nw)
            out.append(_shape("obj", name, np.eye(4), declared, f'<string name="filename" value="{file}"/>'))
    return _head() + "".join(out) + "</scene>\n"


def load(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Mitsuba's note on the sphere's non-uniform scale inside the group
        return load_scene(str(path))


@pytest.fixture(scope="module")
def faceted(tmp_path_factory):
    d = tmp_path_factory.mktemp("faceted")
    v, f, n = uv_sphere(faceted=True)
    write_obj(d / "blob.obj", v, f, n)
    members = {"blob": ("obj", '<string name="filename" value="blob.obj"/>'), "card": ("rectangle", "")}
    (d / "instanced.xml").write_text(instanced_xml(members))
    (d / "flat.xml").write_text(flattened_xml(str(d), {"blob": (v, f, n), "card": CARD}))
    return d


def _image(path):
    return render(load(path), "lit", supersample=3)


def test_instances_render_as_the_scene_flattened_by_hand(faceted, tmp_path):
    scene = load(faceted / "instanced.xml")
    assert len(scene.meshes) == 1 + 2 * len(INSTANCES) and [m.name for m in scene.materials] == ["floor", "blob",
                                                                                                    "card"]
    inst, flat = _image(faceted / "instanced.xml"), _image(faceted / "flat.xml")
    lit = flat > 1e-3 * flat.max()
    assert lit.sum() > 0.5 * lit.size  # most of the frame is lit: the comparison is not of black pixels
    err = np.abs(inst - flat).max() / flat.max()
    print(f"instanced vs flattened by hand: max |diff| / max = {err:.3g}")
    assert err <= F64_IMAGE, err
    # the same by-hand scene with the composition the wrong way round (own after the instance) is another image:
    # the test tells the orders apart
    d = tmp_path / "wrong"
    d.mkdir()
    v, f, n = uv_sphere(faceted=True)
    (d / "flat.xml").write_text(flattened_xml(str(d), {"blob": (v, f, n), "card": CARD}, order=lambda T, own: own @ T))
    assert np.abs(inst - _image(d / "flat.xml")).max() / flat.max() > 100 * F64_IMAGE


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    """Group {blob: smooth mesh with shared vertex normals, ball: Mitsuba sphere}: an ellipsoid in the stretched
    instance, which no flat Mitsuba sphere can be, and normals interpolated before the instance's transform."""
    d = tmp_path_factory.mktemp("smooth")
    write_obj(d / "blob.obj", *uv_sphere())
    (d / "instanced.xml").write_text(instanced_xml({"blob": ("obj", '<string name="filename" value="blob.obj"/>'),
                                                     "ball": ("sphere", "")}))
    return d


def _unit(a):
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-300)


@pytest.mark.parametrize("variant", ["scalar_rgb", "llvm_ad_rgb"])
@pytest.mark.parametrize("which", ["faceted", "smooth"])
def test_instances_match_mitsubas_aovs_with_signed_normals(request, which, variant):
    scene = load(request.getfixturevalue(which) / "instanced.xml")
    caster = RayCaster(scene)
    aov = render_aov(scene, variant)
    g = caster.primary(1)
    corr = check_correspondence(scene, caster, aov=aov, gbuffer=g)
    # no shapes touch here, so no pixel is an edge tie (a shape named differently at the same point, which
    # check_correspondence leaves out rather than counts): every hit names the same shape in both renderers
    assert corr.passed and corr.shape_mismatches == 0 and corr.edge_ties == 0, corr.to_dict()
    H, W = scene.camera.height, scene.camera.width
    index = np.array([m.index for m in scene.meshes] + [q.index for q in scene.quadrics] + [-1])[g.shape]
    both = (index >= 0).reshape(H, W) & ((aov["shape"] >= 0) | (aov["member"] >= 0))
    # every instance is seen (positions in scene.shapes(): 0 the floor, then the three instances)
    assert set(np.unique(index[both.reshape(-1)])) == {0, 1, 2, 3}
    # Mitsuba's normals, signed: the caster's shading and geometric normals point the same way as Mitsuba's
    # (check_correspondence compares |n . n'|, blind to a flipped side)
    for ours, theirs in ((g.n_sh, aov["normal"]), (g.n_geo, aov["geo_normal"])):
        dots = np.einsum("ij,ij->i", ours.reshape(H, W, 3)[both], _unit(theirs[both]))
        assert np.max(1 - dots) <= NORMAL_TOLERANCE, np.max(1 - dots)
    assert corr.max_position_error <= POSITION_TOLERANCE


def test_validate_fits_rho_over_pi_on_instanced_materials(smooth, tmp_path):
    out = tmp_path / "rep"
    env = dict(os.environ)  # the session's reference cache (conftest.py)
    from cli_here import run_here  # the command line's entry point in this process

    r = run_here(["validate", str(smooth / "instanced.xml"), "--resolution", "48x36", "--spp", "32",
                  "--no-posterior", "--out", str(out)], tmp_path, env)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "fit.json").read_text())
    assert doc["correspondence"]["passed"] and not doc["not_fitted"]
    for name in ("floor", "blob", "ball"):
        k_d = np.array(doc["materials"][name]["optimum"]["k_d"])
        # K_D_TOLERANCE: 1% relative. Measured with --seed 1..3 at these settings: the worst error of any
        # channel 0.2% (ball), standard deviation over seeds <= 0.06%; a material of the wrong group shape is off
        # by 40% or more (the reflectances differ that much)
        np.testing.assert_allclose(k_d, np.array(RHO[name]) / np.pi, rtol=K_D_TOLERANCE, err_msg=name)
    # fitted.xml: the group's BSDFs (named) are replaced by the plugin inside the shape group
    fitted = load(out / "fitted.xml")
    assert {m.name: m.bsdf for m in fitted.materials} == {n: "phongval_phong" for n in ("floor", "blob", "ball")}


K_D_TOLERANCE = 0.01


def test_textured_diffuse_on_an_instance_is_not_fitted_with_a_reason(tmp_path):
    from phongval.imageio import write_image

    write_image(str(tmp_path / "tex.exr"), np.array([[[0.2, 0.2, 0.2], [0.8, 0.8, 0.8]]], np.float32))
    xml = _head() + ('<shape type="shapegroup" id="grp"><shape type="sphere"><bsdf type="diffuse" id="painted">'
                     '<texture name="reflectance" type="bitmap"><string name="filename" value="tex.exr"/></texture>'
                     '</bsdf></shape></shape><shape type="instance"><ref id="grp"/></shape></scene>')
    (tmp_path / "s.xml").write_text(xml)
    mats = {m.name: m for m in load(tmp_path / "s.xml").materials}
    assert not mats["painted"].fittable and "shapegroup" in mats["painted"].reason
    assert mats["floor"].fittable


def test_unnamed_bsdfs_of_a_group_are_exported_in_place(smooth, tmp_path):
    """fitted.xml for a group whose shapes have unnamed BSDFs (phongval names them after the shape): each is
    replaced inside the group, found by its shape's number among the groups' shapes."""
    from phongval.reference.phong_bsdf import PLUGIN_NAME, export_fitted_xml
    from phongval.scene import PhongParams

    src = tmp_path / "unnamed.xml"
    xml = (smooth / "instanced.xml").read_text().replace('<bsdf type="diffuse" id="blob">', '<bsdf type="diffuse">')
    src.write_text(xml.replace('<bsdf type="diffuse" id="ball">', '<bsdf type="diffuse">'))
    (tmp_path / "blob.obj").write_text((smooth / "blob.obj").read_text())
    scene = load(src)
    members = {}
    for s in scene.meshes + scene.quadrics:
        if s.member >= 0:
            members.setdefault(scene.materials[s.material].name, s.member)
    assert set(members) == {"blob", "sphere1"}  # the mesh's file stem; a sphere has none: its kind and number
    given = {"blob": PhongParams(k_d=[0.1, 0.2, 0.3]), "sphere1": PhongParams(k_d=[0.3, 0.2, 0.1])}
    out = export_fitted_xml(str(src), given, str(tmp_path / "fitted.xml"), group_members=members)
    fitted = load(out)
    for s in fitted.meshes + fitted.quadrics:
        m = fitted.materials[s.material]
        if s.member >= 0:  # every instance's copy carries the parameters given for its group shape's material
            assert m.bsdf == PLUGIN_NAME
            np.testing.assert_allclose(m.phong.k_d, given[m.name].k_d, rtol=1e-6)
        else:
            assert m.name == "floor" and m.bsdf == "diffuse"
