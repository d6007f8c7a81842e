"""The catalogue-wide table of the model family (phongval.fitting.family): one row per fitted material of every fit.json
under REPORTS_DIR (searched recursively), with each member's BIC against classic Phong, the noise-only reduced
chi-square, the residual at grazing view, the member BIC prefers, and whether Ngan et al. 2005's ranking (a
half-vector lobe beats a mirror lobe: Blinn-Phong's BIC below classic's) holds there. Then the materials where it
does not.

    python tools/family_table.py REPORTS_DIR
"""

from __future__ import annotations

import glob
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from phongval.errors import InputError  # noqa: E402
from phongval.fitting.family import BIC_MARGIN, MEMBERS  # noqa: E402  (the family's own members and margin)
from phongval.pipeline.fit_json import check_schema  # noqa: E402


def fmt(v, spec=".4g") -> str:
    return "-" if v is None else format(v, spec)


def pct(v) -> str:
    return "-" if v is None else f"{100 * v:.3g}%"


def ngan(fam: dict) -> str:
    """'yes' / 'no' / 'tie' / 'n/a' (no specular lobe in either fit): does Blinn-Phong beat classic by BIC?"""
    c, b = fam.get("classic", {}), fam.get("blinn", {})
    if "bic" not in c or "bic" not in b:
        return "n/a"
    if c.get("n") is None and b.get("n") is None:
        return "n/a (no lobe)"
    d = b["bic"] - c["bic"]
    return "yes" if d < -BIC_MARGIN else ("no" if d > BIC_MARGIN else "tie")


def row(scene: str, name: str, fam: dict) -> tuple[str, str]:
    cells = [scene, name, fam["classic"].get("model", "-")]
    for m in ("normalized", "blinn", "schlick"):
        r = fam.get(m, {})
        cells.append("error" if "error" in r else fmt(r.get("delta_bic"), "+.1f"))
    for m in ("classic", "blinn", "schlick"):
        cells.append(fmt(fam.get(m, {}).get("reduced_chi2_noise_only"), ".4g"))
    g = fam["classic"]["residual"]["grazing"]
    cells.append(f"{g['pixels']}")
    for m in ("classic", "blinn", "schlick"):
        cells.append(pct(((fam.get(m, {}).get("residual") or {}).get("grazing") or {}).get("relative_rms")))
    fitted = [m for m in MEMBERS if "bic" in fam.get(m, {})]
    best = min(fitted, key=lambda m: (fam[m]["bic"], MEMBERS.index(m)))
    verdict = ngan(fam)
    cells += [best, verdict]
    return "| " + " | ".join(cells) + " |", verdict


def load(path: str) -> dict:
    try:
        with open(path) as fh:
            doc = json.load(fh)
        check_schema(doc, path)
        return doc["materials"]
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: cannot read fit.json ({exc})") from None
    except InputError as exc:
        raise SystemExit(str(exc)) from None
    except (KeyError, TypeError):
        raise SystemExit(f"{path}: no 'materials' table; expected a phongval fit.json") from None


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python tools/family_table.py REPORTS_DIR", file=sys.stderr)
        return 2
    folder = argv[0]
    if not os.path.isdir(folder):
        print(f"{folder}: not a directory; expected a folder of phongval reports", file=sys.stderr)
        return 1
    paths = sorted(glob.glob(os.path.join(folder, "**", "fit.json"), recursive=True))
    lines, misses, missing = [], [], []
    for path in paths:
        scene = os.path.relpath(os.path.dirname(path), folder)
        for name, m in load(path).items():
            fam = m.get("family") if isinstance(m, dict) else None
            if not fam or "classic" not in fam:
                missing.append(f"{scene}/{name}")
                continue
            line, verdict = row(scene, name, fam)
            lines.append(line)
            if verdict in ("no", "tie"):
                misses.append(f"{scene}/{name} ({verdict}: blinn - classic BIC "
                              f"{fam['blinn']['bic'] - fam['classic']['bic']:+.1f})")
    if not lines:
        print(f"{folder}: no fit.json with a 'family' table (made by phongval with the model family)",
              file=sys.stderr)
        return 1
    print("| scene | material | classic model | dBIC normalised | dBIC Blinn | dBIC Schlick | noise-only red. chi2 "
          "classic | Blinn | Schlick | grazing px | grazing RMS classic | Blinn | Schlick | best by BIC "
          "| Ngan: half-vector beats mirror |")
    print("|" + "---|" * 15)
    print("\n".join(lines))
    print()
    print("Where Ngan et al. 2005's ranking (Blinn-Phong below classic by more than "
          f"{BIC_MARGIN:g} in BIC) does not hold: " + ("; ".join(misses) if misses else "nowhere"))
    if missing:
        print("Without a family table (older fit.json): " + ", ".join(missing))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
