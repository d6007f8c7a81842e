"""Embree 4 packet tracing for the ray caster.

embreex ships Intel Embree 4 (embreex.libs/libembree4*.so) but its Python `run` traces one ray at a time on one
thread. Here the same library is called through ctypes with 16-ray packets (rtcIntersect16 / rtcOccluded16, the
coherent traversal Embree is built for) from numba kernels running on every core: about 3x embreex's `run` per
thread for camera rays on this machine (benchmarks/bench_raycast.py measures both in one run).

Ray packet layout (Embree 4, rtcore_ray.h, structure of arrays, 64-byte aligned), in 32-bit words:
ray: org_x 0, org_y 16, org_z 32, tnear 48, dir_x 64, dir_y 80, dir_z 96, time 112, tfar 128, mask 144, id 160,
flags 176; hit: Ng 192..239, u 240, v 256, primID 272, geomID 288, instID 304...
"""

from __future__ import annotations

import ctypes
import glob
import os

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ..threads import over_range

__all__ = ["EmbreeTriangles", "trace_first", "trace_occluded", "PACKET", "packet_buffers", "set_ray", "packet_prim",
           "packet_occluded", "call_packet", "INTERSECT16", "OCCLUDED16"]

PACKET = 16
TRACE_CHUNK = 2048  # rays below which a range is not split over threads (phongval.threads.over_range)
_INVALID = np.uint32(0xFFFFFFFF)
_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUFFER_TYPE_INDEX = 0
_RTC_BUFFER_TYPE_VERTEX = 1
_RTC_FORMAT_UINT3 = 0x5003
_RTC_FORMAT_FLOAT3 = 0x9003
_RTC_RAY_QUERY_FLAG_COHERENT = 1
_RTC_FEATURE_FLAG_ALL = 0xFFFFFFFF


def _load_library():
    import embreex

    pattern = os.path.join(os.path.dirname(embreex.__file__), "..", "embreex.libs", "libembree4*")
    found = sorted(glob.glob(pattern))
    if not found:
        raise ImportError(f"Embree 4 library not found beside embreex ({pattern})")
    lib = ctypes.CDLL(found[0])
    vp = ctypes.c_void_p
    sigs = {
        "rtcNewDevice": (vp, [ctypes.c_char_p]),
        "rtcReleaseDevice": (None, [vp]),
        "rtcNewScene": (vp, [vp]),
        "rtcReleaseScene": (None, [vp]),
        "rtcNewGeometry": (vp, [vp, ctypes.c_int]),
        "rtcSetNewGeometryBuffer": (vp, [vp, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t,
                                         ctypes.c_size_t]),
        "rtcCommitGeometry": (None, [vp]),
        "rtcReleaseGeometry": (None, [vp]),
        "rtcAttachGeometry": (ctypes.c_uint, [vp, vp]),
        "rtcCommitScene": (None, [vp]),
        "rtcGetDeviceError": (ctypes.c_int, [vp]),
        "rtcIntersect16": (None, [vp, vp, vp, vp]),
        "rtcOccluded16": (None, [vp, vp, vp, vp]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    return lib


_lib = _load_library()
# Addresses of the packet functions, passed to the kernels as integers so that numba can cache them (a kernel
# that refers to a ctypes function object cannot be cached, and would be compiled again in every process).
INTERSECT16 = ctypes.cast(_lib.rtcIntersect16, ctypes.c_void_p).value
OCCLUDED16 = ctypes.cast(_lib.rtcOccluded16, ctypes.c_void_p).value


@intrinsic
def call_packet(typingctx, fn, valid, scene, rays, args):
    """Call the C function at address `fn` as void fn(const int*, RTCScene, void*, void*)."""
    sig = types.void(types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, llargs):
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i8p, i8p, i8p])
        fptr = builder.inttoptr(llargs[0], fnty.as_pointer())
        builder.call(fptr, [builder.inttoptr(a, i8p) for a in llargs[1:]])
        return context.get_dummy_value()

    return sig, codegen


class EmbreeTriangles:
    """One Embree scene of float32 triangles. vertices (V, 3), faces (F, 3); primID = row of `faces`."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._device = _lib.rtcNewDevice(None)
        self._scene = _lib.rtcNewScene(self._device)
        geom = _lib.rtcNewGeometry(self._device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        v = np.ascontiguousarray(vertices, dtype=np.float32)
        f = np.ascontiguousarray(faces, dtype=np.uint32)
        vb = _lib.rtcSetNewGeometryBuffer(geom, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3, 12, len(v))
        ctypes.memmove(vb, v.ctypes.data, v.nbytes)
        ib = _lib.rtcSetNewGeometryBuffer(geom, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3, 12, len(f))
        ctypes.memmove(ib, f.ctypes.data, f.nbytes)
        _lib.rtcCommitGeometry(geom)
        _lib.rtcAttachGeometry(self._scene, geom)
        _lib.rtcReleaseGeometry(geom)
        _lib.rtcCommitScene(self._scene)
        err = _lib.rtcGetDeviceError(self._device)
        if err:
            raise RuntimeError(f"Embree error {err} while building the scene")
        # RTCIntersectArguments / RTCOccludedArguments: flags, feature_mask, context, filter, intersect (+ spare)
        self._args = np.zeros(8, dtype=np.uint64)
        a32 = self._args.view(np.uint32)
        a32[0] = _RTC_RAY_QUERY_FLAG_COHERENT
        a32[1] = _RTC_FEATURE_FLAG_ALL

    @property
    def handle(self) -> int:
        return self._scene

    @property
    def args(self) -> int:
        return self._args.ctypes.data

    def __del__(self):
        try:
            _lib.rtcReleaseScene(self._scene)
            _lib.rtcReleaseDevice(self._device)
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


@nb.njit(inline="always")
def packet_buffers():
    raw = np.zeros(1024 + 16, np.float32)
    valid = np.zeros(PACKET + 16, np.int32)
    off = ((64 - (raw.ctypes.data % 64)) % 64) // 4
    voff = ((64 - (valid.ctypes.data % 64)) % 64) // 4
    return raw[off:off + 1024], valid[voff:voff + PACKET]


@nb.njit(inline="always")
def set_ray(rb, rbi, j, ox, oy, oz, dx, dy, dz, tnear, tfar):
    """Write ray j of a 16-ray packet (float32 SoA words, see the module docstring)."""
    rb[j] = ox
    rb[16 + j] = oy
    rb[32 + j] = oz
    rb[48 + j] = tnear
    rb[64 + j] = dx
    rb[80 + j] = dy
    rb[96 + j] = dz
    rb[112 + j] = 0.0
    rb[128 + j] = min(tfar, 3.4e38)
    rbi[144 + j] = _INVALID
    rbi[160 + j] = 0
    rbi[176 + j] = 0
    rbi[272 + j] = _INVALID
    rbi[288 + j] = _INVALID


@nb.njit(inline="always")
def packet_prim(rbi, j):
    """The primID hit by ray j of a traced packet, or -1."""
    return np.int64(rbi[272 + j]) if rbi[288 + j] != _INVALID else np.int64(-1)


@nb.njit(inline="always")
def packet_occluded(rb, j):
    """Whether ray j of a packet traced by rtcOccluded16 was blocked (Embree sets its tfar to -inf)."""
    return not (rb[128 + j] >= 0.0)


@nb.njit(inline="always")
def _fill_ray(rb, rbi, j, o, d, i, tnear, tfar):
    oi = np.int64(i) * np.int64(o.shape[0] > 1)
    set_ray(rb, rbi, j, o[oi, 0], o[oi, 1], o[oi, 2], d[i, 0], d[i, 1], d[i, 2], tnear, tfar)


@nb.njit(nogil=True, cache=True)
def _trace(fn, occluded, scene, args, o, d, tnear, tfar, mask, result, a, b):
    """Trace the rays a .. b - 1 where `mask` holds in 16-ray packets with the Embree function at `fn`: result[i] =
    the primID hit or -1 (rtcIntersect16), or 1 / 0 for blocked / free (rtcOccluded16). Other entries are left as
    they are. Embree's traversal is thread-safe: phongval.threads.over_range runs ranges side by side."""
    if a < b:
        rb, valid = packet_buffers()
        rbi = rb.view(np.uint32)
        for s in range(a, b, PACKET):
            m = min(PACKET, b - s)
            active = 0
            for j in range(PACKET):
                valid[j] = 0
                if j < m and mask[s + j]:
                    _fill_ray(rb, rbi, j, o, d, s + j, tnear[s + j], tfar[s + j])
                    valid[j] = -1
                    active += 1
            if active == 0:
                continue
            call_packet(fn, valid.ctypes.data, scene, rb.ctypes.data, args)
            for j in range(m):
                if valid[j] != 0:
                    if occluded:
                        result[s + j] = 1 if packet_occluded(rb, j) else 0
                    else:
                        result[s + j] = packet_prim(rbi, j)


def trace_first(tris: EmbreeTriangles, o: np.ndarray, d: np.ndarray, tnear: np.ndarray,
                tfar: np.ndarray) -> np.ndarray:
    """Nearest triangle (primID, -1 if none) for rays o (N,3) or (1,3), d (N,3) float64, in [tnear, tfar]."""
    prim = np.full(len(d), -1, np.int64)
    if len(d):
        over_range(_trace, len(d), INTERSECT16, False, tris.handle, tris.args, o, d, tnear, tfar,
                   np.ones(len(d), np.bool_), prim, min_chunk=TRACE_CHUNK)
    return prim


def trace_occluded(tris: EmbreeTriangles, o: np.ndarray, d: np.ndarray, tmax: np.ndarray,
                   mask: np.ndarray | None = None) -> np.ndarray:
    """True where a ray o (N,3), d (N,3) float64 meets a triangle in [0, tmax]; rays where `mask` is False are
    not traced (and reported unoccluded)."""
    blocked = np.zeros(len(d), np.int64)
    if len(d):
        m = np.ones(len(d), np.bool_) if mask is None else np.ascontiguousarray(mask, dtype=np.bool_)
        over_range(_trace, len(d), OCCLUDED16, True, tris.handle, tris.args, o, d, np.zeros(len(d)), tmax, m, blocked,
                   min_chunk=TRACE_CHUNK)
    return blocked > 0
