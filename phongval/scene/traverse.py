"""Values read back from Mitsuba objects through mi.traverse (never parsed from the XML text).

A textured value is replaced by its mean (bitmap: the mean of its texels; checkerboard: the mean of its two
colours, the area average over whole periods), or by the default when its mean is unknown, and each replacement is
noted (`ParameterReader.notes`)."""

from __future__ import annotations

import numpy as np

from .model import vector


# ------------------------------------------------------------------------------------------------ reading Mitsuba
def matrix4(t) -> np.ndarray:
    m = np.array(t.matrix if hasattr(t, "matrix") else t, dtype=np.float64).reshape(4, 4)
    return m


def child_objects(mi, obj) -> list[tuple[str, object]]:
    """The child objects of a Mitsuba object as (name, object), from its traverse callback. Errors propagate: a
    traversal that fails is a bug to see, not an object without children."""
    out: list[tuple[str, object]] = []

    class _Cb(mi.TraversalCallback):
        def put_parameter(self, name, value, flags, *rest):
            pass

        def put_value(self, name, value, flags, *rest):
            pass

        def put_object(self, name, value, flags, *rest):
            out.append((name, value))

        def put(self, name, value, flags, *rest):  # Mitsuba 3.7+: one method for values and objects
            if hasattr(value, "class_name"):
                out.append((name, value))

    obj.traverse(_Cb())
    return [(n, o) for n, o in out if hasattr(o, "class_name") and o.class_name() != obj.class_name()]


def _describe_texture(mi, owner, key: str) -> str:
    """`checkerboard texture 'planetex'`: the plugin and id of the texture bound to `key` of `owner`."""
    for name, obj in child_objects(mi, owner):
        if name == key:
            cls = obj.class_name().split("[", 1)[0]  # BitmapTextureImpl[float32] -> BitmapTexture
            cls = cls[:-4] if cls.endswith("Impl") else cls
            kind = _TEXTURES.get(cls, cls)
            return f"{kind} texture {obj.id()!r}" if obj.id() else f"{kind} texture"
    return "texture"


_TEXTURES = {"BitmapTexture": "bitmap", "Checkerboard": "checkerboard", "MeshAttribute": "mesh attribute",
             "VolumeAdapter": "volume", "SRGBReflectanceSpectrum": "srgb", "UniformSpectrum": "uniform"}


# what becomes of a textured value beyond its starting value: a diffuse reflectance keeps its pattern in the fit
# (phongval.reference.textures evaluates it at each caster sample, K_D(x) = k_d T(x)); anything else is its mean throughout
_DIFFUSE_TEXTURE = "; the fit keeps the texture's pattern (K_D(x) = k_d T(x), evaluated by Mitsuba at each hit)"


_MEAN_ONLY = "; the caster uses the mean throughout (only diffuse reflectance textures keep their pattern)"


TEXTURE_FATE = {"reflectance": _DIFFUSE_TEXTURE, "diffuse_reflectance": _DIFFUSE_TEXTURE, "base_color": _DIFFUSE_TEXTURE}


class ParameterReader:
    """Reads a BSDF's spectra and floats back from mi.traverse, recording every texture met: a textured value is
    replaced by its mean (bitmap: mean of its texels; checkerboard: mean of its two colours, the area average over
    whole periods), or by the default when its mean is unknown, and each replacement is noted."""

    def __init__(self, mi, bsdf, where: str):
        self.mi, self.bsdf, self.p, self.where = mi, bsdf, mi.traverse(bsdf), where
        self.notes: list[str] = []

    def rgb(self, key: str, default) -> np.ndarray:
        p = self.p
        for k in (f"{key}.value", key):
            if k in p.keys():
                v = p[k]
                try:
                    return vector(list(v) if hasattr(v, "__len__") else float(v))
                except TypeError:
                    return vector(float(v))
        sub = [k for k in p.keys() if k.startswith(f"{key}.")]
        if not sub:
            return vector(default)
        what = _describe_texture(self.mi, self.bsdf, key)
        if f"{key}.data" in p.keys():
            data = np.array(p[f"{key}.data"], dtype=np.float64)
            mean = vector(data.reshape(-1, data.shape[-1]).mean(axis=0)[:3])
        elif f"{key}.color0.value" in p.keys() and f"{key}.color1.value" in p.keys():
            c0, c1 = (vector(list(np.atleast_1d(np.array(p[f"{key}.color{i}.value"], dtype=np.float64))))
                      for i in (0, 1))
            mean = vector(0.5 * (c0 + c1))
        else:
            mean = vector(default)
            self.notes.append(f"{self.where}.{key}: {what} whose mean phongval cannot compute; the default "
                              f"{format_rgb(mean)} is the starting value{TEXTURE_FATE.get(key, _MEAN_ONLY)}")
            return mean
        self.notes.append(f"{self.where}.{key}: {what}: its mean {format_rgb(mean)} is the starting value"
                          f"{TEXTURE_FATE.get(key, _MEAN_ONLY)}")
        return mean

    def scalar(self, key: str, default: float) -> float:
        return float(np.mean(self.rgb(key, default)))


def format_rgb(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in np.atleast_1d(v)) + ")"
