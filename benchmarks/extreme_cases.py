"""The stiff and extreme cases, measured: what validate recovers or diagnoses on each scene of
reference_scenes/extreme/, at the settings of tests/test_extreme.py (48x36, 64 spp in 8 batches, 600 posterior
steps). Prints, per fitted material, the chosen model and K_D (green); for the Phong-exact ones the relative error
against rho / pi, for the others the diagnoses; and every material left unfitted with its reason.

    bash tools/env.sh python benchmarks/extreme_cases.py
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)

from phongval.data import scene_path  # noqa: E402
from phongval.testing import EXTREME_EXACT as EXACT  # noqa: E402  (the known answers, one copy)
from phongval.testing import diagnoses  # noqa: E402

EXTREME = scene_path("extreme")
SCENES = sorted(f for f in os.listdir(EXTREME) if f.endswith(".xml"))


def main() -> int:
    tmp = tempfile.mkdtemp(prefix="phongval-extreme-")
    env = {**os.environ, "PHONGVAL_CACHE": os.path.join(tmp, "cache")}
    for name in SCENES:
        out = os.path.join(tmp, name[:-4])
        r = subprocess.run([sys.executable, "-m", "phongval", "validate", os.path.join(EXTREME, name), "--resolution",
                            "48x36", "--spp", "64", "--batches", "8", "--steps", "600", "--out", out],
                           capture_output=True, text=True, env=env, cwd=ROOT)
        if r.returncode != 0:
            print(f"{name}: validate failed: {r.stderr.strip().splitlines()[-1]}")
            continue
        doc = json.load(open(os.path.join(out, "fit.json")))
        for mat, m in doc["materials"].items():
            kd = m["optimum"]["k_d"][1]
            rho = EXACT.get(name, {}).get(mat)
            how = (f"K_D relative error {abs(kd - rho / math.pi) / (rho / math.pi):.2e}" if rho is not None
                   else "diagnosis: " + "; ".join(diagnoses(m)))
            print(f"{name:22s} {mat:14s} {m['model']:6s} K_D {kd:.5g}  {how}")
        for mat, why in doc["not_fitted"].items():
            print(f"{name:22s} {mat:14s} not fitted: {why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
