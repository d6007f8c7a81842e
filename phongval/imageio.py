"""Reading and writing images: linear EXR through OpenImageIO (never Mitsuba's EXR writer, which can hang with a
small thread pool), sRGB-encoded PNG for looking at. Writes are atomic: a temporary file in the target folder is
renamed into place, so no half-written image is ever left behind."""

from __future__ import annotations

import os
import tempfile

import numpy as np

from .errors import InputError, OutputError

__all__ = ["write_image", "read_exr", "srgb_encode", "tonemap", "atomic_path", "check_output", "deferred_interrupt",
           "material_box"]


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) of linear values clipped to [0, 1]."""
    x = np.clip(np.nan_to_num(linear, nan=0.0, posinf=1.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def check_output(path: str) -> None:
    """Fail early, before any long work, when `path` cannot be written: create its folder and test writing a
    temporary file there. An existing file at `path` is left as it is (a failed or interrupted run keeps it)."""
    probe = atomic_path(path)
    probe.__enter__()
    probe.__exit__(RuntimeError, None, None)  # discard the temporary file, publish nothing


class deferred_interrupt:
    """Hold SIGINT back while a few file-system calls that must not be split run (creating a temporary file and
    remembering its name; renaming it into place); the interrupt is raised when the block ends. Only in the main
    thread, where Python delivers signals; elsewhere a no-op."""

    def __enter__(self):
        import signal
        import threading

        self.pending = False
        self.old = None
        if threading.current_thread() is threading.main_thread():
            def hold(signum, frame):
                self.pending = True

            try:
                self.old = signal.signal(signal.SIGINT, hold)
            except (ValueError, TypeError):  # no signal support here
                self.old = None
        return self

    def __exit__(self, exc_type, exc, tb):
        import signal

        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        if self.pending and exc_type is None:
            raise KeyboardInterrupt
        return False


class atomic_path:
    """Context manager giving a temporary path beside `path`; on success it is renamed to `path`. On any failure
    the temporary file is removed, and an OSError (a full disk, a folder that cannot be written) becomes one
    OutputError naming `path`."""

    def __init__(self, path: str, suffix: str = ""):
        self.path = path
        self.suffix = suffix or os.path.splitext(path)[1]
        self.tmp = None

    def __enter__(self) -> str:
        folder = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(folder):
            try:
                os.makedirs(folder, exist_ok=True)
            except OSError as exc:
                why = "a file is in the way" if isinstance(exc, (FileExistsError, NotADirectoryError)) else \
                    exc.strerror
                raise InputError(f"{self.path}: cannot create output folder {folder} ({why})") from None
        if not os.access(folder, os.W_OK):
            raise InputError(f"{self.path}: output folder {folder} is not writable")
        with deferred_interrupt():
            try:
                fd, self.tmp = tempfile.mkstemp(prefix=".phongval-", suffix=self.suffix, dir=folder)
            except OSError as exc:
                raise InputError(f"{self.path}: cannot write in {folder} ({exc.strerror})") from None
            os.close(fd)
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        with deferred_interrupt():
            if exc_type is None:
                try:
                    os.replace(self.tmp, self.path)
                    return False
                except OSError as err:
                    exc_type, exc = type(err), err
            try:
                os.unlink(self.tmp)
            except FileNotFoundError:
                pass
        if isinstance(exc, OSError):
            raise OutputError.from_os(self.path, exc) from None
        return False


def write_image(path: str, image: np.ndarray, channels: list[str] | None = None,
                metadata: dict[str, str] | None = None) -> None:
    """Write (H, W, C) `image`: .exr as linear float32 (named channels, string metadata), .png as 8-bit sRGB."""
    import OpenImageIO as oiio

    ext = os.path.splitext(path)[1].lower()
    if ext not in (".exr", ".png"):
        raise InputError(f"{path}: output must end in .exr (linear radiance) or .png (sRGB)")
    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    H, W, C = img.shape
    with atomic_path(path) as tmp:
        if ext == ".exr":
            spec = oiio.ImageSpec(W, H, C, oiio.FLOAT)
            if channels:
                spec.channelnames = tuple(channels)
            elif C == 3:
                spec.channelnames = ("R", "G", "B")
            spec.attribute("compression", "zip")
            for k, v in (metadata or {}).items():
                spec.attribute(k, str(v))
            data = np.ascontiguousarray(img, dtype=np.float32)
        else:
            spec = oiio.ImageSpec(W, H, C, oiio.UINT8)
            data = np.ascontiguousarray(np.round(srgb_encode(img) * 255), dtype=np.uint8)
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise InputError(f"{path}: cannot write image ({oiio.geterror()})")
        ok = out.write_image(data)
        out.close()
        if not ok:
            raise InputError(f"{path}: writing the image failed ({oiio.geterror()})")


def read_exr(path: str) -> tuple[np.ndarray, list[str], dict[str, str]]:
    """Read an EXR: (H, W, C) float32 pixels, channel names and the string metadata."""
    import OpenImageIO as oiio

    if not os.path.isfile(path):
        raise InputError(f"{path}: image file not found")
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise InputError(f"{path}: not a readable image ({oiio.geterror()})")
    try:
        spec = inp.spec()
        data = inp.read_image(format=oiio.FLOAT)
        if data is None:
            raise InputError(f"{path}: image data could not be read ({inp.geterror()})")
        meta = {a.name: str(a.value) for a in spec.extra_attribs}
        return np.asarray(data).reshape(spec.height, spec.width, spec.nchannels), list(spec.channelnames), meta
    finally:
        inp.close()


def write_text(path: str, text: str) -> None:
    """Write a text file atomically (a reader sees the old file or the whole new one)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)


def tonemap(img: np.ndarray, scale: float) -> np.ndarray:
    """sRGB-encoded img / scale (NaN and infinities as 0): the display form of a linear radiance image."""
    return srgb_encode(np.nan_to_num(img) / scale)


MATERIAL_BOX_MARGIN = 0.1  # of the box's larger side, on every side: the material's surroundings stay in view


def material_box(mask: np.ndarray, margin: float = MATERIAL_BOX_MARGIN) -> tuple[slice, slice]:
    """(rows, columns) slices of the bounding box of mask's True pixels, widened by `margin` of its larger side and
    clipped to the image; the whole image when the mask is empty. A material's figures and viewer show this box."""
    ys, xs = np.nonzero(mask)
    H, W = mask.shape
    if not len(ys):
        return slice(0, H), slice(0, W)
    pad = int(np.ceil(margin * max(ys.max() - ys.min() + 1, xs.max() - xs.min() + 1)))
    return (slice(max(0, ys.min() - pad), min(H, ys.max() + 1 + pad)),
            slice(max(0, xs.min() - pad), min(W, xs.max() + 1 + pad)))
