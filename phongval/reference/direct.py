"""phongval's deterministic direct-lighting integrator for Mitsuba, a Python `mi.SamplingIntegrator`.

One shadow ray to every point, spot and directional light per sample (no random choice of emitter, so delta lights
add no noise); area and environment emitters sampled; emission of visible emitters added."""

from __future__ import annotations

# --------------------------------------------------------------------------------------------- Mitsuba side
_REGISTERED: set[str] = set()


def register_direct(mi):
    """Register phongval's deterministic direct-lighting integrator for the current variant."""
    if mi.variant() in _REGISTERED:
        return
    import drjit as dr

    class PhongvalDirect(mi.SamplingIntegrator):
        """Direct lighting with shadows: every emitter is sampled once per camera sample (delta lights exactly,
        area and environment emitters by one light sample each), plus emission seen by the camera."""

        def __init__(self, props=None):
            props = props if props is not None else mi.Properties()
            super().__init__(props)
            self.hide = bool(props.get("hide_emitters", False))  # as Mitsuba's own integrators: no visible emission

        def sample(self, scene, sampler, ray, medium=None, active=True):
            si = scene.ray_intersect(ray, active)
            valid = si.is_valid()
            result = mi.Spectrum(0.0)
            env = scene.environment()
            if env is not None and not self.hide:
                miss = valid == False  # noqa: E712 (`~` of scalar variants' Python bool is an int, -1 or -2)
                result += dr.select(miss, env.eval(si, miss), 0.0)
            hit_emitter = si.emitter(scene, valid) if not self.hide else None
            if hit_emitter is not None:  # scalar variants give None where the surface emits nothing
                result += dr.select(valid, hit_emitter.eval(si, valid), 0.0)
            if isinstance(valid, bool) and not valid:  # scalar variants: no BSDF to evaluate on a miss
                return result, valid, []
            bsdf = si.bsdf(ray)
            ctx = mi.BSDFContext()
            for em in scene.emitters():
                ds, weight = em.sample_direction(si, sampler.next_2d(valid), valid)
                ok = valid & (ds.pdf > 0)
                vis = ~scene.ray_test(si.spawn_ray_to(ds.p), ok)
                f = bsdf.eval(ctx, si, si.to_local(ds.d), ok)
                result += dr.select(ok & vis, f * weight, 0.0)
            return result, valid, []

    mi.register_integrator("phongval_direct", lambda props: PhongvalDirect(props))
    _REGISTERED.add(mi.variant())
