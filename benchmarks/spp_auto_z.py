"""How far `--spp auto`'s optima lie from a higher-spp fit of the same scene (issue 22 item 5).

For each material and each of K_D (green), K_S (green) and n: z = (auto optimum - reference optimum) / the
reference fit's 68% half-width, with the auto fit's noise share of that parameter. The reference fit is an
independent render (another --seed), e.g.

    phongval validate --spp 4096 --seed 1000 --out /tmp/fixed4096
    phongval validate --seed 0 --out /tmp/auto0
    bash tools/env.sh python benchmarks/spp_auto_z.py /tmp/fixed4096/fit.json /tmp/auto0/fit.json [more ...]

Prints one line per material and fit, then the largest |z| of each fit.
"""

from __future__ import annotations

import argparse
import json

from phongval.analysis.spp import WIDTH_PARAMS


def value(material: dict, key: str) -> float:
    name = key.split(".")[0]
    v = material["optimum"][name]
    return float(v[1] if isinstance(v, list) else v)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference", help="fit.json of the higher-spp fit")
    ap.add_argument("auto", nargs="+", help="fit.json of --spp auto runs")
    args = ap.parse_args(argv)
    ref = json.load(open(args.reference))
    print(f"reference: {args.reference}, {ref['reference']['spp']} spp, seed {ref['reference'].get('seed')}")
    for path in args.auto:
        doc = json.load(open(path))
        worst = 0.0
        print(f"{path}: {doc['reference']['spp']} spp, seed {doc['reference'].get('seed')}")
        for name, m in doc["materials"].items():
            r = ref["materials"].get(name)
            if r is None or not r.get("posterior"):
                print(f"  {name}: not in the reference fit or no posterior there")
                continue
            cells = []
            for k in WIDTH_PARAMS:
                if k not in r["posterior"] or m["optimum"].get(k.split(".")[0]) is None:
                    continue
                lo, hi = r["posterior"][k]["ci68"]
                z = (value(m, k) - value(r, k)) / ((hi - lo) / 2)
                worst = max(worst, abs(z))
                share = m["chi2"].get("noise_share", {}).get(k, float("nan"))
                cells.append(f"{k} z {z:+.2f} (share {share:.2f})")
            model = m["model"] + ("" if m["model"] == r["model"] else f" (reference: {r['model']})")
            print(f"  {name} {model}: " + "; ".join(cells))
        print(f"  largest |z|: {worst:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
