"""Adaptive supersampling (issue 6 item 2): smooth pixels keep one sample, edges and sub-pixel highlights are refined
until the estimated aliasing error is below the reference noise, and the result is an ordinary Basis."""

import os

import numpy as np

from phongval.caster import adaptive_basis, compute_basis
from phongval.scene import load_scene

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIGMA = 1e-3  # a uniform target noise (radiance units): the scenes' radiance is O(0.1-1)
# the converged integral is the uniform 27 x 27 basis (the adaptive cap): pixels that reach the cap equal it exactly
MAX_ERR_SIGMA = 2.5  # the level-1 tests are estimates (SAFETY 0.5): a few pixels may sit just above 1 sigma
FRACTION_ABOVE = 2e-3  # at most 0.2% of the pixels above 1 sigma (measured 0.125%; uniform 9 x 9: 1.0%)


def test_adaptive_error_below_the_noise_with_few_rays():
    scene = load_scene(os.path.join(ROOT, "reference_scenes", "roughplastic_sphere_spot.xml"), resolution=(80, 60))
    params = [m.phong for m in scene.materials]
    truth = compute_basis(scene, 27).radiance(params)
    b, st = adaptive_basis(scene, np.full((60, 80), SIGMA), max_supersample=27)
    e = np.abs(b.radiance(params) - truth).max(axis=-1) / SIGMA
    assert e.max() <= MAX_ERR_SIGMA and (e > 1).mean() <= FRACTION_ABOVE, (e.max(), (e > 1).mean())
    assert st.pixels_per_level[1] >= 0.75 * 80 * 60  # most pixels are smooth: one sample
    assert st.flagged["discontinuity"] > 0 and st.flagged["lobe"] > 0
    assert st.camera_rays < 0.2 * 80 * 60 * 27 * 27  # at least 5x fewer rays than uniform 27 x 27 (measured 7.8x)
    assert set(np.unique(b.samples)) <= {1, 9, 81, 729}
    # the basis is normalised per pixel: a constant-coverage material pixel has coverage exactly 1
    m = scene.material_index("floor_white")
    assert np.allclose(b.coverage[m][b.pure[m]], 1.0, atol=1e-12)


def test_sub_pixel_highlight_is_refined():
    """alpha = 0.002 gold (n ~ 1.2e5): the lobe test flags the highlight the centre samples miss."""
    scene = load_scene(os.path.join(ROOT, "reference_scenes", "extreme", "sharp_conductor.xml"), resolution=(48, 36))
    b, st = adaptive_basis(scene, np.full((36, 48), SIGMA), max_supersample=81)
    assert st.flagged["lobe"] > 0 and st.pixels_per_level[81] > 0
    assert np.all(np.isfinite(b.radiance([m.phong for m in scene.materials])))


def test_smooth_scene_needs_no_refinement_beyond_edges():
    """A diffuse plane under a directional light is linear across every pixel: nothing but edges is refined."""
    scene = load_scene(os.path.join(ROOT, "reference_scenes", "extreme", "grazing.xml"), resolution=(32, 24))
    b, st = adaptive_basis(scene, np.full((24, 32), SIGMA))
    # the only flags are the horizon's edge pixels (the curvature test fires there too, next to the misses)
    assert st.flagged["lobe"] == 0 and st.flagged["any"] == st.flagged["discontinuity"]
    assert st.camera_rays <= 32 * 24 + st.flagged["any"] * (9 + 81 + 729)
