"""The reference cache and the reference EXR format.

References are cached, content-addressed by the bytes of the scene and every file it references and by every
setting; entries are written atomically and checked when read (a truncated or corrupt entry is removed and rendered
again)."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from ..errors import InputError, PhongvalError
from .image import Reference


def default_cache_dir() -> str:
    """$PHONGVAL_CACHE, else $XDG_CACHE_HOME/phongval, else ~/.cache/phongval."""
    if os.environ.get("PHONGVAL_CACHE"):
        return os.environ["PHONGVAL_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "phongval")


# ---------------------------------------------------------------------------------------------- storage
_CHANNELS = ["R", "G", "B", "var.R", "var.G", "var.B"]


def save_reference(path: str, ref: Reference) -> None:
    """One multi-channel EXR (float32): R, G, B = mean, var.R, var.G, var.B = variance of the mean, and the
    metadata as JSON in the string attribute phongval:meta. Written atomically (OpenImageIO)."""
    from ..imageio import write_image

    data = np.concatenate([ref.mean, ref.variance], axis=-1)
    write_image(path, data, channels=_CHANNELS, metadata={"phongval:meta": json.dumps(ref.meta, sort_keys=True)})


def load_reference(path: str, expect_shape: tuple[int, int] | None = None) -> Reference:
    """Read a reference EXR written by save_reference (or any EXR with R, G, B and var.R, var.G, var.B)."""
    from ..imageio import read_exr

    data, channels, attrs = read_exr(path)
    missing = [c for c in _CHANNELS if c not in channels]
    if missing:
        raise InputError(f"{path}: reference EXR lacks channel {missing[0]}; expected {', '.join(_CHANNELS)}")
    idx = [channels.index(c) for c in _CHANNELS]
    data = data[..., idx].astype(np.float64)
    if expect_shape is not None and data.shape[:2] != tuple(expect_shape):
        raise InputError(f"{path}: reference is {data.shape[1]}x{data.shape[0]}, the scene renders "
                         f"{expect_shape[1]}x{expect_shape[0]}; expected the same size")
    try:
        meta = json.loads(attrs.get("phongval:meta", "{}"))
    except json.JSONDecodeError:
        raise InputError(f"{path}: metadata phongval:meta is not valid JSON") from None
    return Reference(mean=data[..., :3], variance=data[..., 3:], meta=meta)


def _discard(path: str, then: str) -> None:
    """Warn that a cache entry is corrupt, remove it, and return None (a miss)."""
    import warnings

    warnings.warn(f"cache entry {path} is corrupt; {then}", RuntimeWarning, stacklevel=3)
    try:
        os.unlink(path)
    except OSError:
        pass
    return None


class ReferenceCache:
    """Content-addressed references in `root/references/<key>.exr`. A truncated or corrupt entry is detected on
    read (unreadable, wrong channels, or a key that does not match its name), removed and rendered again.
    While a reference renders, each finished batch is kept in `root/batches/<batch key>.exr` (R, G, B), so an
    interrupted render resumes; they are removed once the reference is stored."""

    def __init__(self, root: str | None = None):
        self.root = os.path.join(root or default_cache_dir(), "references")
        self.batch_root = os.path.join(root or default_cache_dir(), "batches")

    def batch_path(self, key: str) -> str:
        return os.path.join(self.batch_root, f"{key}.exr")

    def get_batch(self, key: str) -> np.ndarray | None:
        """A cached batch image (H, W, 3) float64, or None; a corrupt entry is removed (and rendered again)."""
        from ..imageio import read_exr

        p = self.batch_path(key)
        if not os.path.isfile(p):
            return None
        try:
            data, channels, attrs = read_exr(p)
            if channels[:3] != ["R", "G", "B"] or json.loads(attrs.get("phongval:meta", "{}")).get("key") != key:
                raise InputError(f"{p}: not the batch it is named after")
            return data[..., :3].astype(np.float64)
        except (PhongvalError, OSError, ValueError):
            return _discard(p, "rendering that batch again")

    def put_batch(self, key: str, image: np.ndarray, meta: dict) -> str:
        from ..imageio import write_image

        os.makedirs(self.batch_root, exist_ok=True)
        p = self.batch_path(key)
        write_image(p, image, channels=["R", "G", "B"], metadata={"phongval:meta": json.dumps(meta, sort_keys=True)})
        return p

    def drop_batches(self, keys) -> None:
        for k in keys:
            try:
                os.unlink(self.batch_path(k))
            except FileNotFoundError:
                pass

    def path(self, key: str) -> str:
        return os.path.join(self.root, f"{key}.exr")

    def get(self, key: str) -> Reference | None:
        p = self.path(key)
        if not os.path.isfile(p):
            return None
        try:
            ref = load_reference(p)
            if ref.meta.get("key") != key:
                raise InputError(f"{p}: key mismatch")
            return dataclasses.replace(ref, meta={**ref.meta, "cache": "hit", "cache_path": p})
        except (PhongvalError, OSError, ValueError):
            return _discard(p, "rendering it again")

    def put(self, key: str, ref: Reference) -> str:
        os.makedirs(self.root, exist_ok=True)
        p = self.path(key)
        save_reference(p, dataclasses.replace(ref, meta={**ref.meta, "key": key}))
        return p
