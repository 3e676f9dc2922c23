"""Flush subnormal numbers to zero while SuperLU factorises I − γP_π.

Late in a long run, π_k puts tiny probabilities on bad actions, and the LU factors of
I − γP_π pick up subnormal numbers (below 2.2·10⁻³⁰⁸) from products of small entries along
elimination chains. x86 processors handle subnormal operands in microcode, hundreds of times
slower than normal ones. Measured on a 316×316 random maze (γ = 0.9, ρ uniform, the theorem's
step): SuperLU took 0.50 s at π₀ and 1.29 s at π₂₀₀, whose factors hold 38,181 subnormal
entries; with flush-to-zero (FTZ) and denormals-are-zero (DAZ) set, it took 0.56 s at π₂₀₀ and
the factors hold none. A subnormal entry contributes below 10⁻³⁰⁰ to V: on the same maze after
10 steps of α = 5, the six tasks' V came out bit for bit the same with and without the flags.

The two flags are bits 15 and 6 of the SSE control register MXCSR, which is per thread. There
is no maintained Python package that sets them (``daz`` 0.0.1 dates from 2018), so this module
uses the C library's ``fegetenv``/``fesetenv`` through :mod:`ctypes`, on x86-64 Linux with
glibc, whose ``fenv_t`` holds MXCSR at byte 28. Elsewhere, or if a self-check finds that the
flags had no effect, :func:`flush_subnormals` does nothing and the factorisations run at their
normal (slower, equally exact) pace.

The flags are per thread. SuperLU itself runs on the calling thread, but it calls BLAS for its
supernodes, and OpenBLAS's worker threads do not take the caller's MXCSR: inside the block BLAS
is therefore limited to the calling thread (threadpoolctl; no measurable cost to SuperLU on the
random mazes, 0.52–0.56 s either way at 10⁵ states). Threads started inside the block inherit
the flags and keep them.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import platform
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

_MXCSR_OFFSET = 28  # glibc's x86-64 fenv_t: the 28-byte x87 environment, then MXCSR
_FTZ_DAZ = (1 << 15) | (1 << 6)
_ENV_BYTES = 64  # room beyond sizeof(fenv_t) = 32, in case a libc grows it


def _mxcsr(env: ctypes.Array[ctypes.c_uint8]) -> int:
    return int.from_bytes(bytes(env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4]), "little")


def _with_mxcsr(env: ctypes.Array[ctypes.c_uint8], value: int) -> None:
    env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4] = list(value.to_bytes(4, "little"))


@functools.cache
def _blas() -> Any:  # a threadpoolctl.ThreadpoolController (threadpoolctl has no annotations)
    """A threadpoolctl controller of the BLAS libraries loaded by now (numpy's and SciPy's)."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextlib.contextmanager
def _ftz_daz(libm: ctypes.CDLL) -> Iterator[bool]:
    """Set FTZ and DAZ on the calling thread, yield whether they were set, and put those two bits
    back as they were (the rest of MXCSR, sticky exception flags included, stays as it is then)."""
    env = (ctypes.c_uint8 * _ENV_BYTES)()
    if libm.fegetenv(env) != 0:
        yield False
        return
    before = _mxcsr(env)
    _with_mxcsr(env, before | _FTZ_DAZ)
    if libm.fesetenv(env) != 0:
        yield False
        return
    try:
        yield True
    finally:
        if libm.fegetenv(env) == 0:
            _with_mxcsr(env, (_mxcsr(env) & ~_FTZ_DAZ) | (before & _FTZ_DAZ))
            libm.fesetenv(env)


@functools.cache
def _libm() -> ctypes.CDLL | None:
    """The C maths library if FTZ/DAZ can be set through it here, else None (checked once)."""
    if sys.platform != "linux" or platform.machine() != "x86_64":
        return None
    try:
        libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
    except OSError:
        return None
    if not (hasattr(libm, "fegetenv") and hasattr(libm, "fesetenv")):
        return None
    env = (ctypes.c_uint8 * _ENV_BYTES)()
    if libm.fegetenv(env) != 0 or _mxcsr(env) >> 16:  # MXCSR's upper half is reserved, always 0
        return None
    tiny = np.array([1e-308])
    with _ftz_daz(libm) as set_:
        flushed = set_ and (tiny * 0.5)[0] == 0.0  # 5e-309 is subnormal: FTZ makes it 0
    return libm if flushed and (tiny * 0.5)[0] != 0.0 else None


def rescan_blas() -> None:
    """Let the next block find the BLAS libraries loaded since the last one (a solver that
    brings its own, as kvxopt does, is then held to one thread too)."""
    _blas.cache_clear()


def single_threaded_blas() -> contextlib.AbstractContextManager[Any]:
    """A context in which every BLAS library loaded so far runs on the calling thread."""
    return _blas().limit(limits=1, user_api="blas")


def supported() -> bool:
    """True if :func:`flush_subnormals` takes effect on this machine."""
    return _libm() is not None


@contextlib.contextmanager
def flush_subnormals() -> Iterator[bool]:
    """Within the block, the calling thread flushes subnormal operands and results to zero and
    BLAS runs on that thread alone.

    Only the two flags are changed on entry and put back on exit; the rest of MXCSR and the
    exception flags raised inside the block are kept. Yields whether the flags were set (see
    :func:`supported`)."""
    libm = _libm()
    if libm is None:
        yield False
        return
    with _blas().limit(limits=1, user_api="blas"), _ftz_daz(libm) as set_:
        yield set_


#: What :func:`loaded_kernels` reports of each BLAS library (threadpoolctl's keys).
BLAS_KEYS = ("user_api", "internal_api", "prefix", "version", "threading_layer", "architecture", "num_threads")


def loaded_kernels() -> dict[str, Any]:
    """The CPU kernels this process computes with: each BLAS library numpy and scipy load
    (threadpoolctl: library, version, threading layer, CPU kernel, threads) and numpy's SIMD
    dispatch groups in use (after ``NPY_DISABLE_CPU_FEATURES``). What a figures build pins
    (``ipmd.experiments.notebooks.PINNED_KERNELS``) and the notebook-sweep cache is keyed by."""
    import importlib

    import scipy.linalg  # noqa: F401  (threadpoolctl sees only the libraries already loaded)
    from threadpoolctl import threadpool_info

    simd: list[str] | None
    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")  # numpy's runtime SIMD table
        simd = [name for name in umath.__cpu_dispatch__ if umath.__cpu_features__.get(name)]
    except (ImportError, AttributeError):  # pragma: no cover - a numpy without the runtime feature table
        simd = None
    return {"blas": [{key: library.get(key) for key in BLAS_KEYS} for library in threadpool_info()],
            "numpy_simd": simd}
