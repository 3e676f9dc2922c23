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
normal (slower, equally exact) pace. SuperLU in SciPy runs on the calling thread, which is the
one whose flags are set.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import platform
import sys

import numpy as np

_MXCSR_OFFSET = 28  # glibc's x86-64 fenv_t: the 28-byte x87 environment, then MXCSR
_FTZ_DAZ = (1 << 15) | (1 << 6)
_ENV_BYTES = 64  # room beyond sizeof(fenv_t) = 32, in case a libc grows it


@functools.cache
def _libm():
    """The C maths library if FTZ/DAZ can be set through it here, else None (checked once)."""
    if sys.platform != "linux" or platform.machine() != "x86_64":
        return None
    try:
        libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
        getenv, setenv = libm.fegetenv, libm.fesetenv
    except (OSError, AttributeError):
        return None
    saved = (ctypes.c_uint8 * _ENV_BYTES)()
    if getenv(saved) != 0:
        return None
    mxcsr = int.from_bytes(bytes(saved[_MXCSR_OFFSET:_MXCSR_OFFSET + 4]), "little")
    if mxcsr >> 16:  # MXCSR's upper half is reserved and always 0: this is not MXCSR
        return None
    modified = (ctypes.c_uint8 * _ENV_BYTES).from_buffer_copy(saved)
    modified[_MXCSR_OFFSET:_MXCSR_OFFSET + 4] = list((mxcsr | _FTZ_DAZ).to_bytes(4, "little"))
    tiny = np.array([1e-308])
    try:
        if setenv(modified) != 0:
            return None
        flushed = (tiny * 0.5)[0] == 0.0  # 5e-309 is subnormal: FTZ makes it 0
    finally:
        setenv(saved)
    return libm if flushed and (tiny * 0.5)[0] != 0.0 else None


def supported() -> bool:
    """True if :func:`flush_subnormals` takes effect on this machine."""
    return _libm() is not None


@contextlib.contextmanager
def flush_subnormals():
    """Within the block, the calling thread flushes subnormal operands and results to zero.

    Only the two flags are changed on entry and put back on exit; the exception flags raised
    inside the block stay raised. Yields whether the flags were set (see :func:`supported`)."""
    libm = _libm()
    if libm is None:
        yield False
        return
    env = (ctypes.c_uint8 * _ENV_BYTES)()
    libm.fegetenv(env)
    before = int.from_bytes(bytes(env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4]), "little")
    env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4] = list((before | _FTZ_DAZ).to_bytes(4, "little"))
    libm.fesetenv(env)
    try:
        yield True
    finally:
        libm.fegetenv(env)
        now = int.from_bytes(bytes(env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4]), "little")
        env[_MXCSR_OFFSET:_MXCSR_OFFSET + 4] = list(((now & ~_FTZ_DAZ) | (before & _FTZ_DAZ)).to_bytes(4, "little"))
        libm.fesetenv(env)
