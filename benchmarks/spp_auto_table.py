"""Issue 16 item 3 on every bundled scene: `--spp auto` against a fixed reference. Each scene of reference_scenes/
is fitted twice at one (small) resolution, with `--spp auto` (no posterior: its optimum is what is compared) and
with a fixed `--spp 2048` in 16 batches (with a posterior: its 68% intervals are the yardstick), from separate
reference caches. One row per fitted material: where auto stopped and why, both chosen models, whether the auto
optimum's K_D, K_S (green) and n lie inside the fixed run's 68% intervals (and by how many of its 68% half-widths
when not), and for the Phong-exact materials (diffuse under delta lights, direct lighting only: the selector of
tests/test_phong_exact.py, read from the XML alone) the auto K_D against rho / pi.

    python benchmarks/spp_auto_table.py [--resolution 80x60] [--fixed-spp 2048] [--max-spp 2048] [--out DIR]
                                   [--scene A.xml ...]

Prints a Markdown table, then the totals. The time is the wall time of each fit in this process (the Mitsuba
references included, the correspondence check and the reports not: `pipeline.fit`).
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from phongval import pipeline  # noqa: E402
from phongval.testing import KD_RTOL, phong_exact_materials  # noqa: E402

PARAMS = (("k_d", "k_d.g"), ("k_s", "k_s.g"), ("n", "n"))
# differences below this relative size are Mitsuba's float32 film accumulation, which grows with the samples per
# batch (up to 128 x 2^-24 ~ 8e-6 here) and which no width sees: the direct-lit floors' K_D are known to ~1e-7
AGREE_REL = 1e-5


def config(resolution, cache: str, spp, posterior: bool, max_spp: int) -> pipeline.ValidateConfig:
    return pipeline.ValidateConfig(
        scene=pipeline.SceneOptions(resolution=resolution),
        reference=pipeline.ReferenceOptions(spp=spp, batches=16, max_spp=max_spp, cache_dir=cache),
        fit=pipeline.FitOptions(posterior=posterior, walkers=16, steps=2000))


def value(params, key: str):
    """A fit's K (green) or n by its name in PARAMS (None for n without a specular term)."""
    return params.n if key == "n" else params.value(f"{key}.g")


def inside(auto_fit, fixed_fit, auto_widths: dict) -> list[str]:
    """Per parameter 'in' or 'OUT h' (the auto optimum's distance from the fixed optimum in the fixed run's 68%
    half-widths h), then '(z ...)': that distance over the two runs' combined standard deviations, sqrt(sd_a^2 +
    sd_f^2) with sd half a 68% width (the auto run's Laplace widths of its last doubling): the two references are
    independent renders, so even two fits of equal spp land inside each other's 68% interval only about half the
    time (|z| < 1/sqrt(2) for the same sd), while |z| < 2 holds 95% of the time when the widths are right. '-'
    where either fit has no such parameter."""
    out = []
    for key, post in PARAMS:
        a, f = value(auto_fit.params, key), value(fixed_fit.params, key)
        p = fixed_fit.posterior.get(post)
        if a is None or f is None or p is None:
            out.append("-")
            continue
        lo, hi = p["ci68"]
        half = (hi - lo) / 2
        sd = math.hypot(half, auto_widths.get(post, 0.0) / 2)
        rel = abs(a - f) / abs(f) if f else math.inf
        z = f" (z {abs(a - f) / sd:.1f}, {rel:.1g} rel)" if sd > 0 else ""
        out.append(("in" if lo <= a <= hi else f"OUT {abs(a - f) / half:.1f}" if half > 0 else "OUT") + z)
    return out


def model(fit) -> str:
    """The chosen model, with ' (S absorbs bias)' when its specular term carries under 1e-3 of the diffuse signal
    (fit.json's specular_absorbs_bias: BIC kept it for a small systematic such as Mitsuba's float32 bias, so it
    comes and goes with the realisation)."""
    return fit.model + (" (S absorbs bias)" if "specular_absorbs_bias" in fit.diagnostics else "")


def scene_rows(path: str, args, tmp: str) -> list[list[str]]:
    label = os.path.splitext(os.path.basename(path))[0]
    t = time.perf_counter()
    cfg = config(args.resolution, os.path.join(tmp, label, "a"), "auto", False, args.max_spp)
    _, _, auto, record = pipeline.auto_reference(pipeline.load(path, cfg.scene), cfg)
    t_auto = time.perf_counter() - t
    t = time.perf_counter()
    fixed = pipeline.fit(path, config(args.resolution, os.path.join(tmp, label, "f"), args.fixed_spp, True,
                                      args.max_spp))
    t_fixed = time.perf_counter() - t
    exact = phong_exact_materials(path)
    spp = record["spp"]
    rule = "settled" if record["rule"].startswith("every material settled") else "cap"
    rows = []
    for name, a in auto.fits.items():
        f = fixed.fits.get(name)
        if f is None:
            rows.append([label, name, str(spp), rule, model(a), "not fitted", "-", "-", "-", "-", "-"])
            continue
        kd = "-"
        if name in exact:
            rel = value(a.params, "k_d") / (exact[name][1] / math.pi) - 1
            kd = f"{100 * rel:+.2f}% ({'ok' if abs(rel) <= KD_RTOL else 'OUT'})"
        widths = record["stages"][-1]["materials"][name]["widths_68"]
        rows.append([label, name, str(spp), rule, model(a), model(f), *inside(a, f, widths), kd,
                     f"{t_auto:.0f} / {t_fixed:.0f}"])
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="80x60")
    ap.add_argument("--fixed-spp", type=int, default=2048)
    ap.add_argument("--max-spp", type=int, default=2048)
    ap.add_argument("--scene", action="append", default=None)
    ap.add_argument("--out", default=None, help="folder for the reference caches (default: a temporary one)")
    args = ap.parse_args(argv)
    args.resolution = tuple(int(x) for x in args.resolution.lower().split("x"))
    tmp = args.out or tempfile.mkdtemp(prefix="phongval-spp-auto-table-")
    scenes = args.scene or sorted(glob.glob(os.path.join(ROOT, "reference_scenes", "*.xml")))
    head = ["scene", "material", "auto spp", "stopped", "model auto", "model fixed", "K_D", "K_S", "n",
            "K_D vs rho/pi (auto)", "seconds auto / fixed"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    rows = []
    for path in scenes:
        try:
            new = scene_rows(path, args, tmp)
        except Exception as exc:  # a scene that fails is a row, not the end of the table
            new = [[os.path.basename(path), "-", "-", f"error: {exc}"] + ["-"] * (len(head) - 4)]
        for r in new:
            print("| " + " | ".join(r) + " |", flush=True)
        rows += new
    fitted = [r for r in rows if len(r) == len(head) and r[5] not in ("not fitted", "-")]
    same = sum(r[4] == r[5] for r in fitted)
    bias = sum(r[4] != r[5] and r[4].split()[0].replace("+S", "") == r[5].split()[0].replace("+S", "")
               and "absorbs" in r[4] + r[5] for r in fitted)
    cells = [c for r in fitted for c in r[6:9] if c != "-"]
    exact = [r for r in fitted if r[9] != "-"]
    zs = [tuple(float(x.split()[-2 if "rel" in x else -1]) for x in c.split("(")[1].rstrip(")").split(", "))
          for c in cells if "(z " in c]
    agree = sum(z < 2 or rel < AGREE_REL for z, rel in zs)
    print(f"\n{len(fitted)} materials: same model {same} (and {bias} differing only by a bias-absorbing S); "
          f"optima inside the fixed 68% interval "
          f"{sum(c.startswith('in') for c in cells)} of {len(cells)}, within 2 combined sd (|z| < 2) "
          f"{sum(z < 2 for z, _ in zs)} of {len(zs)} ({agree} with those within {AGREE_REL:g} relative); Phong-exact K_D within {100 * KD_RTOL:g}% of rho/pi "
          f"{sum(r[9].endswith('(ok)') for r in exact)} of {len(exact)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
