"""The table of the committed reports (docs/reports.md): one row per material of every report folder under a directory
(default reports/), floors and not-fitted materials included, read from each fit.json.

    python tools/report_table.py [REPORTS_DIR]
"""

from __future__ import annotations

import glob
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from phongval.fitting import FittedPhong  # noqa: E402
from phongval.pipeline.fit_json import check_schema  # noqa: E402


def fmt(v, spec=".4g") -> str:
    return "-" if v is None else format(v, spec)


def rows(folder: str) -> list[str]:
    out = []
    for path in sorted(glob.glob(os.path.join(folder, "*", "fit.json"))):
        with open(path) as fh:
            doc = json.load(fh)
        check_schema(doc, path)
        scene = os.path.basename(os.path.dirname(path))
        spp = doc["reference"].get("spp")
        for name, m in doc["materials"].items():
            p = FittedPhong.from_dict(m["optimum"], m["model"], m.get("posterior"), where=f"{path}: {name}")
            n = p.n
            ci = (m.get("posterior") or {}).get("n", {}).get("ci68")
            n_text = "-" if n is None else (f"{n:.4g} [{ci[0]:.4g}, {ci[1]:.4g}]" if ci else f"{n:.4g}")
            d = m["diagnostics"]
            conv = "yes" if d.get("converged") else "no"
            # the anomalies as the report's own index shows them (phongval.report.verdict.anomalies, fit.json's
            # index_entries)
            entry = next((e for e in doc.get("index_entries", []) if e.get("material") == name), {})
            check = entry.get("anomalies", "-")
            who = (m.get("verdict") or {}).get("culprit", "-")
            take = (m.get("verdict") or {}).get("take")
            take_text = f"{take['k_d'][1]:.4g}" if take else "-"
            out.append(f"| {scene} | {name} | {who} | {m['model']} | {p.value('k_d.g'):.4g} | {take_text} "
                       f"| {p.value('k_s.g'):.4g} | {n_text} | {entry.get('departure', '-')} "
                       f"| {fmt(m['chi2']['reduced_chi2_noise_only'], '.3g')} "
                       f"| {fmt(m['departure']['metrics']['flip'], '.3f')} | {spp} | {conv} | {check} |")
        for name, why in doc.get("not_fitted", {}).items():
            out.append(f"| {scene} | {name} | | not fitted: {' '.join(why.split())[:90]} | | | | | | | | {spp} | | |")
    return out


def main() -> int:
    folder = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "reports")
    print("| scene | material | who departs | model | K_D (g) | K_D to take (g) | K_S (g) | n [68%] "
          "| sigma_model / signal [68%] | reduced chi2, noise only | FLIP | spp | posterior converged | check |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows(folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
