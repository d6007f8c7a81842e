"""The correspondence figures of every bundled scene (reference_scenes/*.xml at their own resolution): the worst
hit-position error relative to the scene size, the worst sign-aware normal error (1 - n.n' on one-sided materials,
1 - |n.n'| on two-sided ones), the flipped normals counted on two-sided materials, and the mask, shape and edge-tie
counts. tests/test_reference.py's tolerances are these worst cases times a stated margin.

    python tests/correspondence_figures.py
"""

from __future__ import annotations

import glob
import os
import sys
import warnings

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from phongval.reference import check_correspondence
from phongval.scene import load_scene


def main() -> int:
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "reference_scenes")
    worst_p = worst_n = 0.0
    print(f"{'scene':34s} {'position':>9s} {'normal':>9s} flips mask shape ties")
    for path in sorted(glob.glob(os.path.join(root, "*.xml"))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c = check_correspondence(load_scene(path))
        worst_p, worst_n = max(worst_p, c.max_position_error), max(worst_n, c.max_normal_error)
        print(f"{os.path.basename(path):34s} {c.max_position_error:9.2e} {c.max_normal_error:9.2e} "
              f"{c.normal_flips:5d} {c.mask_mismatches:4d} {c.shape_mismatches:5d} {c.edge_ties:4d}")
    print(f"worst: position {worst_p:.2e} of the scene size, normal {worst_n:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
