"""Camera rays: Mitsuba's perspective sensor, pixel for pixel, and the stratified samples of each pixel.

Pixel (x, y) has its centre at film coordinate u = (x + 0.5)/W, v = (y + 0.5)/H; a k x k supersample puts one
sample at the centre of each of k x k strata of the pixel (the box integral Mitsuba's box filter gives). Directions
follow Mitsuba's look_at frame (src/render/sensor.cpp), to float32 rounding for every fov_axis."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..scene.model import Camera


@nb.njit(cache=True, inline="always")
def sample_position(i, y0, width, k, offx, offy):
    """Sample i of the tile starting at row y0: (pixel index, film x, film y). The k*k stratified samples of a
    pixel are contiguous, pixels row-major."""
    k2 = k * k
    pixel = i // k2
    sub = i - pixel * k2
    sj = sub // k
    si = sub - sj * k
    py = y0 + pixel // width
    px = pixel - (pixel // width) * width
    return py * width + px, px + (si + 0.5) / k + offx, py + (sj + 0.5) / k + offy


@nb.njit(parallel=True, cache=True)
def _pixel_samples(y0, width, k, offx, offy, pix, fx, fy):
    for ii in nb.prange(pix.shape[0]):
        i = np.int64(ii)
        pix[i], fx[i], fy[i] = sample_position(i, y0, width, k, offx, offy)


@nb.njit(cache=True, inline="always")
def camera_dir(R, tx, ty, full_w, full_h, fx, fy):
    """Mitsuba's perspective ray direction through film position (fx, fy) and |local direction| (1 / cos)."""
    lx = (1.0 - 2.0 * fx / full_w) * tx
    ly = (1.0 - 2.0 * fy / full_h) * ty
    norm = math.sqrt(lx * lx + ly * ly + 1.0)
    inv = 1.0 / norm
    return ((R[0, 0] * lx + R[0, 1] * ly + R[0, 2]) * inv, (R[1, 0] * lx + R[1, 1] * ly + R[1, 2]) * inv,
            (R[2, 0] * lx + R[2, 1] * ly + R[2, 2]) * inv, norm)


@nb.njit(parallel=True, cache=True)
def _camera_dirs(R, tx, ty, full_w, full_h, fx, fy, near, far, d, tnear, tfar):
    for ii in nb.prange(fx.shape[0]):
        i = np.int64(ii)
        d[i, 0], d[i, 1], d[i, 2], norm = camera_dir(R, tx, ty, full_w, full_h, fx[i], fy[i])
        tnear[i] = near * norm
        tfar[i] = far * norm


@nb.njit(parallel=True, cache=True)
def _camera_tile(R, tx, ty, full_w, full_h, y0, width, k, offx, offy, near, far, d, tnear, tfar):
    for ii in nb.prange(d.shape[0]):
        i = np.int64(ii)
        _, fx, fy = sample_position(i, y0, width, k, offx, offy)
        d[i, 0], d[i, 1], d[i, 2], norm = camera_dir(R, tx, ty, full_w, full_h, fx, fy)
        tnear[i] = near * norm
        tfar[i] = far * norm


def row_range(camera: Camera, rows: slice | None) -> tuple[int, int]:
    rows = rows or slice(0, camera.height)
    y0, y1, _ = rows.indices(camera.height)
    return y0, max(y0, y1)


def pixel_samples(camera: Camera, supersample: int, rows: slice | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                        np.ndarray]:
    """Film sample positions for a stratified k x k supersample of each pixel (k = 1: the pixel centre).

    Returns (pixel index into the (H*W) image, film x, film y), each shape (N,), the k*k samples of a pixel
    contiguous and pixels in row-major order. Film coordinates are in pixels of the full film, crop offset
    included."""
    k = int(supersample)
    y0, y1 = row_range(camera, rows)
    n = (y1 - y0) * camera.width * k * k
    pix, fx, fy = np.empty(n, np.int64), np.empty(n), np.empty(n)
    _pixel_samples(y0, camera.width, k, float(camera.crop_offset[0]), float(camera.crop_offset[1]), pix, fx, fy)
    return pix, fx, fy


@nb.njit(parallel=True, cache=True)
def _pixel_list_samples(pixels, width, k, offx, offy, pix, fx, fy):
    k2 = k * k
    for ii in nb.prange(pix.shape[0]):
        i = np.int64(ii)
        p = pixels[i // k2]
        py = p // width
        # the sample (i mod k^2) of pixel p, as a one-pixel tile starting at p's row
        pix[i], fx[i], fy[i] = sample_position((p - py * width) * k2 + i % k2, py, width, k, offx, offy)


def pixel_samples_of(camera: Camera, pixels: np.ndarray, supersample: int) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """pixel_samples for the listed pixels (flat indices) only: the same k x k strata, k*k per pixel in order."""
    k = int(supersample)
    pixels = np.ascontiguousarray(pixels, dtype=np.int64)
    n = len(pixels) * k * k
    pix, fx, fy = np.empty(n, np.int64), np.empty(n), np.empty(n)
    _pixel_list_samples(pixels, camera.width, k, float(camera.crop_offset[0]), float(camera.crop_offset[1]), pix, fx,
                        fy)
    return pix, fx, fy


def camera_frame(camera: Camera):
    tx = math.tan(math.radians(camera.x_fov) / 2)
    ty = tx * camera.full_height / camera.full_width
    return (np.ascontiguousarray(camera.to_world[:3, :3]), tx, ty, float(camera.full_width),
            float(camera.full_height))


def camera_rays(camera: Camera, fx: np.ndarray, fy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """Rays of Mitsuba's perspective camera through film positions (fx, fy) in pixels.

    With u = fx / W, v = fy / H: d ~ (1 - 2u) tan(x_fov/2) left + (1 - 2v) tan(x_fov/2) H/W up + dir.
    Returns origins (N, 3) (a broadcast view: every ray starts at the camera), unit directions (N, 3), tnear (N,)
    and tfar (N,) from the near and far clip planes (Mitsuba starts rays on the near plane: t = near_clip / cos)."""
    n = len(fx)
    d, tnear, tfar = np.empty((n, 3)), np.empty(n), np.empty(n)
    _camera_dirs(*camera_frame(camera), np.asarray(fx, np.float64), np.asarray(fy, np.float64),
                 camera.near_clip, camera.far_clip, d, tnear, tfar)
    return np.broadcast_to(camera.origin, d.shape), d, tnear, tfar


def tile_rays(camera: Camera, supersample: int, rows: slice | None = None):
    """Camera rays of the k x k samples of whole pixel rows, in pixel_samples order: (o (1, 3), d, tnear, tfar)."""
    k = int(supersample)
    y0, y1 = row_range(camera, rows)
    n = (y1 - y0) * camera.width * k * k
    d, tnear, tfar = np.empty((n, 3)), np.empty(n), np.empty(n)
    _camera_tile(*camera_frame(camera), y0, camera.width, k, float(camera.crop_offset[0]),
                 float(camera.crop_offset[1]), camera.near_clip, camera.far_clip, d, tnear, tfar)
    return camera.origin[None, :].copy(), d, tnear, tfar
