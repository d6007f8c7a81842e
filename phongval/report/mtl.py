"""The fitted materials as Wavefront MTL.

MTL convention: MTL's Kd is an albedo, so phongval writes Kd = pi K_D (a diffuse BSDF's rho), and likewise
Ka = pi K_A and Ks = pi K_S, with Ns = n. A renderer that computes (Kd/pi)(N.L) E reproduces phongval's radiance;
one that uses Kd (N.L) E directly (legacy OpenGL) must divide the three colours by pi."""

from __future__ import annotations

import math

from ..imageio import atomic_path


def write_mtl(path: str, fits: dict, scene_fits: dict | None = None) -> str:
    """The fitted materials as Wavefront MTL (Ka, Kd, Ks = pi x phongval's K; Ns = n; see the module docstring).
    A material whose K_D scales a bitmap texture (fit.extra["k_d_texture"], phongval.reference.textures) gets
    `map_Kd <file>` (the bitmap's absolute path) beside Kd = pi k_d, which MTL multiplies by the map. scene_fits:
    the scene fits where `fits` holds the parameters to take instead (phongval.pipeline.export.taken); a material
    whose two differ gets the scene fit as a comment."""
    lines = ["# phongval fit: Kd = pi K_D (albedo), Ka = pi K_A, Ks = pi K_S, Ns = n", ""]
    for name, fit in fits.items():
        p = fit.params
        lines.append(f"newmtl {name}")
        scene_fit = (scene_fits or {}).get(name)
        if scene_fit is not None and scene_fit.params != p:
            q = scene_fit.params
            source = ((fit.extra.get("verdict") or {}).get("take") or {}).get("source")
            lines.append(f"# the material's own Phong ({source}); "
                         f"the scene fit, which absorbed the caster's missing light transport, was: "
                         + "; ".join(f"{mtl} " + " ".join(f"{math.pi * float(v):.6g}" for v in k)
                                     for k, mtl in ((q.k_a, "Ka"), (q.k_d, "Kd"), (q.k_s, "Ks")))
                         + f"; Ns {q.n if q.n is not None else 0:.6g}")
        for k, mtl in ((p.k_a, "Ka"), (p.k_d, "Kd"), (p.k_s, "Ks")):
            lines.append(f"{mtl} " + " ".join(f"{math.pi * float(v):.6g}" for v in k))
        tex = fit.extra.get("k_d_texture") or {}
        if tex.get("plugin") == "bitmap" and tex.get("file"):
            lines.append(f"map_Kd {tex['file']}")
        lines.append(f"Ns {p.n if p.n is not None else 0:.6g}")
        lines.append("illum 2")
        lines.append("")
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(lines))
    return path
