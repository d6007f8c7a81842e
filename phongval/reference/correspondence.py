"""Correspondence is a test, not an assumption: Mitsuba's AOVs against the caster's G-buffer at pixel centres.

Hit positions, shading normals and shape indices are compared pixel for pixel; edge ties (a pixel centre on an edge
two shapes share, an open edge, a ridge of a flat-shaded mesh) are counted and left out, not reported as failures."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .._mitsuba import choose_variant, mitsuba
from ..scene.instances import group_shapes
from ..scene.model import Scene
from .mitsuba_scene import load_mitsuba_scene, sensor_dict


# ---------------------------------------------------------------------------------------- correspondence
def render_aov(scene: Scene, variant: str | None = None) -> dict:
    """Mitsuba's view of the pixel centres: position (H, W, 3), shading normal (H, W, 3), geometric normal
    "geo_normal" (H, W, 3), shape index (H, W) (position in Mitsuba's scene.shapes(), -1 where nothing is hit) and
    "member" (H, W) (a shape group's shape, see `_aov_shape_index`), from the `aov` integrator with one sample per
    pixel at the pixel centre (stratified sampler without jitter)."""
    mi = mitsuba(choose_variant(variant))
    ms = load_mitsuba_scene(mi, scene)
    sensor = mi.load_dict(sensor_dict(mi, scene, {"type": "stratified", "sample_count": 1, "jitter": False}))
    aov = mi.load_dict({"type": "aov", "aovs": "pp:position,nn:sh_normal,ng:geo_normal,si:shape_index"})
    t0 = time.perf_counter()
    mi.render(ms, sensor=sensor, integrator=aov, spp=1)
    seconds = time.perf_counter() - t0
    parts = dict(sensor.film().bitmap().split())
    value = np.rint(np.array(parts["si"], dtype=np.float64)).astype(np.int64)
    value = value.reshape(scene.camera.height, scene.camera.width)
    shape, member = _aov_shape_index(mi, ms, value)
    return {"position": np.array(parts["pp"], dtype=np.float64), "normal": np.array(parts["nn"], dtype=np.float64),
            "geo_normal": np.array(parts["ng"], dtype=np.float64), "shape": shape, "member": member,
            "render_seconds": seconds}


def _aov_shape_index(mi, ms, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The aov's shape index (H, W) as (position in scene.shapes(), or -1; the group shape's number of
    `phongval.scene.group_shapes`, or -1). The aov reports the shape's registry id in JIT variants (process-wide,
    so it keeps growing from scene to scene) and its position + 1 in scalar variants; 0 is a miss. On an instance's
    hit, the scalar variants report the Instance's position + 1 and the JIT variants the registry id of the group's
    shape that was hit (the same for every instance of the group): that is its `member` number, and the position is
    -1 (the hit's place tells the instances apart)."""
    ids, members = {}, {}
    jit = not mi.variant().startswith("scalar")
    if jit:
        import drjit as dr

        def reg(shape):
            return int(dr.reinterpret_array(mi.UInt32, mi.ShapePtr(shape))[0])
        k = 0
        for shapes in group_shapes(mi, ms).values():
            for inner in shapes:
                members[reg(inner)] = k
                k += 1
    for pos, shape in enumerate(ms.shapes()):
        ids[pos + 1 if not jit else reg(shape)] = pos
    pos_of = np.vectorize(lambda v: ids.get(int(v), -1), otypes=[np.int64])
    member_of = np.vectorize(lambda v: members.get(int(v), -1), otypes=[np.int64])
    return pos_of(value), member_of(value)


POSITION_TOLERANCE = 1e-5  # hit positions, relative to the scene's extent


NORMAL_TOLERANCE = 1e-5  # 1 - n_caster . n_mitsuba (one-sided materials), 1 - |n_caster . n_mitsuba| (two-sided)


EDGE_TIE = 1e-6  # a barycentric coordinate this close to 0 puts the caster's hit on a triangle's edge


# the check fails when more than this share of the hit pixels disagree: a camera or transform error moves nearly every
# pixel, while a few pixels where the two renderers resolve a mesh differently (a flipped one-sided normal on a
# public OBJ, a NaN vertex normal) are left out of the fit with the reason, not a reason to reject the scene
DISAGREE_SHARE = 0.05


@dataclass(frozen=True)
class Correspondence:
    """How exactly the ray caster's G-buffer at pixel centres matches Mitsuba's AOVs."""
    pixels: int
    hit_pixels: int
    mask_mismatches: int
    shape_mismatches: int
    max_position_error: float  # relative to the scene's extent
    max_normal_error: float  # 1 - n_caster . n_mitsuba (1 - |.| on two-sided materials), worst pixel
    normal_flips: int = 0  # pixels of two-sided materials where the two normals point opposite ways (not an error:
    # the caster orients a two-sided material's normal towards the viewer, Mitsuba its BSDF's frame)
    position_tolerance: float = POSITION_TOLERANCE
    render_seconds: float = 0.0  # Mitsuba's time in mi.render for the AOV pass
    edge_ties: int = 0  # pixels on an edge two shapes share: the same point, another shape's name (left out)
    perturbed_normals: int = 0  # pixels of bump- or normal-mapped materials: normals not compared (Mitsuba's differ)
    mismatch: np.ndarray | None = field(default=None, repr=False, compare=False)  # (H, W) pixels that disagree

    @property
    def passed(self) -> bool:
        """At most DISAGREE_SHARE of the hit pixels disagree (they are left out of the fit); without the per-pixel
        record, every pixel must agree."""
        if self.mismatch is None:
            return (self.mask_mismatches == 0 and self.shape_mismatches == 0
                    and self.max_position_error <= self.position_tolerance
                    and self.max_normal_error <= NORMAL_TOLERANCE)
        return self.disagree_share <= DISAGREE_SHARE

    @property
    def disagree_share(self) -> float:
        """The share of the hit pixels where the renderers disagree (mask, shape, position or normal); edge ties,
        left out of the fit as well, are no disagreement about the scene and do not count."""
        return max(self.mismatched_pixels - self.edge_ties, 0) / max(self.hit_pixels, 1)

    @property
    def mismatched_pixels(self) -> int:
        return int(self.mismatch.sum()) if self.mismatch is not None else 0

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "mismatch"}
        return {**d, "mismatched_pixels": self.mismatched_pixels, "disagree_share": self.disagree_share,
                "disagree_share_max": DISAGREE_SHARE, "passed": self.passed}


def _on_triangle_edge(caster, g, idx: np.ndarray) -> np.ndarray:
    """(len(idx),) bool: the caster's hit of G-buffer sample i lies on an edge of its triangle (a barycentric
    coordinate within EDGE_TIE of 0). For the few pixels where only the caster hits: solved here, in float64."""
    a = caster.arrays
    n_meshes = len(caster.scene.meshes)
    out = np.zeros(len(idx), bool)
    for j, i in enumerate(idx):
        if g.prim[i] < 0 or g.shape[i] < 0 or g.shape[i] >= n_meshes:
            continue  # analytic shapes have no edges
        rows = np.nonzero((a.tri_shape == g.shape[i]) & (a.tri_local == g.prim[i]))[0]
        if not len(rows):
            continue
        t = rows[0]
        d, e1, e2 = g.p[i] - a.v0[t], a.e1[t], a.e2[t]
        d00, d01, d11, d20, d21 = e1 @ e1, e1 @ e2, e2 @ e2, d @ e1, d @ e2
        den = d00 * d11 - d01 * d01
        if den <= 0:
            continue
        b1, b2 = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        out[j] = min(b1, b2, 1.0 - b1 - b2) <= EDGE_TIE
    return out


NORMAL_PERTURBING = ("bumpmap", "normalmap")  # BSDFs whose shading normals Mitsuba perturbs by design


def _perturbed_normals(scene: Scene, g, shape_shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the caster's pixel centre is on a material whose BSDF (or a wrapper in it) is a bump or normal
    map. Mitsuba's shading normal there is the perturbed one, which the caster does not reproduce (the material is
    not fitted), so its normals are not compared; the pixels are counted."""
    perturbing = np.array([m.bsdf in NORMAL_PERTURBING or any(m.reason.startswith(f"{p}:") or f" {p}:" in m.reason
                                                             for p in NORMAL_PERTURBING) for m in scene.materials]
                          + [False], bool)
    mat = np.array([m.material for m in scene.meshes] + [q.material for q in scene.quadrics] + [-1])
    return perturbing[mat[g.shape]].reshape(shape_shape)


def check_correspondence(scene: Scene, caster=None, variant: str | None = None, aov: dict | None = None,
                         gbuffer=None) -> Correspondence:
    """Compare Mitsuba's AOVs with the caster's G-buffer at pixel centres (`gbuffer`, cast when not given)."""
    from ..caster.raycast import RayCaster

    caster = caster or RayCaster(scene)
    aov = aov or render_aov(scene, variant)
    cam = scene.camera
    g = gbuffer if gbuffer is not None else caster.primary(1)
    shapes = np.array([m.index for m in scene.meshes] + [q.index for q in scene.quadrics] + [-1])
    members = np.array([m.member for m in scene.meshes] + [q.member for q in scene.quadrics] + [-1])
    theirs_member = aov.get("member", np.full(aov["shape"].shape, -1))
    # where Mitsuba names a shape group's shape (JIT variants), the caster's shape is compared by that number;
    # elsewhere by position in scene.shapes() (an instance's, for a group's shape in scalar variants)
    by_member = theirs_member >= 0
    ours = np.where(by_member, members[g.shape].reshape(cam.height, cam.width),
                    shapes[g.shape].reshape(cam.height, cam.width))
    theirs = np.where(by_member, theirs_member, aov["shape"])
    hit_o = shapes[g.shape].reshape(cam.height, cam.width) >= 0
    hit_t = theirs >= 0
    both = hit_o & hit_t
    p = g.p.reshape(cam.height, cam.width, 3)
    n = g.n_sh.reshape(cam.height, cam.width, 3)
    per_p = np.linalg.norm(p[both] - aov["position"][both], axis=-1) / scene.extent
    nrm = aov["normal"][both]
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-300)
    # sign-aware: a one-sided material's flipped normal turns its front away (black in the caster), so it is a full
    # miss (up to 2); a two-sided material is shaded the same from either side, so a flip there is counted only
    cos_n = np.einsum("ij,ij->i", n[both], nrm)
    twosided = np.array([m.twosided for m in scene.materials] + [False])[g.material.reshape(ours.shape)[both]]
    per_n = np.where(twosided, 1 - np.abs(cos_n), 1 - cos_n)
    per_n = np.where(np.isfinite(per_n), per_n, 1.0)  # a NaN or zero normal from Mitsuba counts as a full miss
    # an edge tie: a pixel centre on an edge two shapes share (a Cornell box's wall corners), where both renderers
    # hit the same point but name different shapes. Not a disagreement about the scene, but no one material's either:
    # it is left out of the fit and counted, and the normals there are not compared
    ties = np.zeros_like(both)
    ties[both] = (ours[both] != theirs[both]) & (per_p <= POSITION_TOLERANCE)
    # ... and a pixel centre on an open edge of a mesh (a floor's border, say): the caster's hit lies on the edge
    # (a barycentric coordinate within EDGE_TIE of 0) and Mitsuba's ray passes it by
    lone = np.nonzero((hit_o & ~hit_t).reshape(-1))[0]
    ties.reshape(-1)[lone[_on_triangle_edge(caster, g, lone)]] = True
    # ... and a pixel centre on an edge inside one mesh where its normal jumps (a flat-shaded mesh: the triangles on
    # either side have other face normals): both renderers hit the same point of the same shape, and each may take
    # either triangle's normal
    jumps = (ours[both] == theirs[both]) & (per_p <= POSITION_TOLERANCE) & (per_n > NORMAL_TOLERANCE)
    on = np.nonzero(both.reshape(-1))[0][jumps]
    ties.reshape(-1)[on[_on_triangle_edge(caster, g, on)]] = True
    perturbed = _perturbed_normals(scene, g, ours.shape) & both
    per_n = np.where(perturbed[both], 0.0, per_n)
    same = ~ties[both]
    pos_err = float(np.max(per_p)) if both.any() else 0.0
    n_err = float(np.max(per_n[same])) if same.any() else 0.0
    flips = int(np.sum(twosided & same & (cos_n < 0)))
    # pixels where the two renderers disagree (mask, shape, position or normal): the fit leaves them out
    mismatch = hit_o != hit_t
    mismatch[both] = (ours[both] != theirs[both]) | ~(per_p <= POSITION_TOLERANCE) | (per_n > NORMAL_TOLERANCE)
    return Correspondence(pixels=int(ours.size), hit_pixels=int(both.sum()),
                          mask_mismatches=int(((hit_o != hit_t) & ~ties).sum()),
                          shape_mismatches=int((both & (ours != theirs) & ~ties).sum()), max_position_error=pos_err,
                          max_normal_error=max(n_err, 0.0), render_seconds=float(aov.get("render_seconds", 0.0)),
                          edge_ties=int(ties.sum()), normal_flips=flips, perturbed_normals=int(perturbed.sum()),
                          mismatch=mismatch)
