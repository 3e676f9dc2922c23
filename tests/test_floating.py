"""Flush-to-zero around SuperLU (ipmd._floating)."""

import ctypes
import platform
import sys

import numpy as np
import pytest
import scipy.sparse as sps
from conftest import random_system
from scipy.sparse.linalg import splu

from ipmd._core import floating as _floating
from ipmd.evaluation.exact import sparse_solve

TINY = np.finfo(np.float64).tiny  # the smallest normal number, 2.2e-308

X86_LINUX = sys.platform == "linux" and platform.machine() == "x86_64"


def subnormal_count(lu) -> int:
    return sum(int(((m.data != 0) & (np.abs(m.data) < TINY)).sum()) for m in (lu.L, lu.U))


def chain_matrix() -> sps.csc_matrix:
    """A 3×3 M-matrix whose elimination creates the fill entry −10⁻¹⁶⁰·10⁻¹⁶⁰ = −10⁻³²⁰ (subnormal)."""
    return sps.csc_matrix(np.array([[1.0, -1e-160, 0.0], [0.0, 1.0, 0.0], [-1e-160, 0.0, 1.0]]))


@pytest.mark.skipif(not X86_LINUX, reason="FTZ/DAZ is set on x86-64 Linux only")
def test_supported_where_documented():
    assert _floating.supported()


@pytest.mark.skipif(not _floating.supported(), reason="FTZ/DAZ not available here")
def test_flush_removes_subnormals_from_the_factors_and_restores_the_flags():
    matrix = chain_matrix()
    assert subnormal_count(splu(matrix, permc_spec="NATURAL")) == 1
    with _floating.flush_subnormals() as active:
        assert active
        flushed = splu(matrix, permc_spec="NATURAL")
        assert (np.array([TINY]) * 0.5)[0] == 0.0
    assert subnormal_count(flushed) == 0
    assert (np.array([TINY]) * 0.5)[0] == TINY / 2  # the flags are back: subnormals exist again


@pytest.mark.skipif(not _floating.supported(), reason="FTZ/DAZ not available here")
def test_flags_restored_when_the_block_raises():
    with pytest.raises(RuntimeError), _floating.flush_subnormals():
        raise RuntimeError("inside")
    assert (np.array([TINY]) * 0.5)[0] == TINY / 2


FE_DIVBYZERO = 0x04  # x86's <fenv.h>


@pytest.mark.skipif(not _floating.supported(), reason="FTZ/DAZ not available here")
def test_only_the_two_flags_change_and_raised_exception_flags_survive():
    libm = _floating._libm()
    env = (ctypes.c_uint8 * _floating._ENV_BYTES)()
    assert libm.fegetenv(env) == 0
    before = _floating._mxcsr(env)
    libm.feclearexcept(FE_DIVBYZERO)
    with _floating.flush_subnormals():
        assert libm.fegetenv(env) == 0
        assert _floating._mxcsr(env) == before | (1 << 15) | (1 << 6)
        libm.feraiseexcept(FE_DIVBYZERO)
    assert libm.fetestexcept(FE_DIVBYZERO), "the exception flag raised inside the block was lost"
    libm.feclearexcept(FE_DIVBYZERO)
    assert libm.fegetenv(env) == 0
    assert _floating._mxcsr(env) == before  # rounding mode, masks and the two flags as they were
    assert (np.array([5e-324]) * 2)[0] == 1e-323  # DAZ is off again: a subnormal input counts


@pytest.mark.skipif(not _floating.supported(), reason="FTZ/DAZ not available here")
def test_blas_runs_on_the_calling_thread_inside_the_block():
    """OpenBLAS's worker threads do not take the caller's MXCSR, so BLAS is held to one thread."""
    from threadpoolctl import threadpool_info

    with _floating.flush_subnormals():
        assert all(library["num_threads"] == 1 for library in threadpool_info() if library["user_api"] == "blas")


@pytest.mark.skipif(not _floating.supported(), reason="FTZ/DAZ not available here")
def test_sparse_solve_factorises_with_the_flags_set(monkeypatch):
    import ipmd.linsolve as linsolve

    monkeypatch.delenv("IPMD_SPARSE_SOLVER", raising=False)
    flushed = []

    def recording_splu(matrix, **options):
        flushed.append((np.array([TINY]) * 0.5)[0] == 0.0)
        return splu(matrix, **options)

    monkeypatch.setattr(linsolve, "splu", recording_splu)
    linsolve.solve(chain_matrix(), np.ones(3), "superlu")
    assert flushed == [True, True]  # the analysis (the ordering) and the solve


def test_sparse_solve_with_the_flush_matches_lapack(monkeypatch):
    monkeypatch.delenv("IPMD_SPARSE_SOLVER", raising=False)
    rng = np.random.default_rng(0)
    system = random_system(rng, 200, 0.03, 0.9)
    rhs = rng.normal(size=(200, 2))
    expected = np.linalg.solve(system.toarray(), rhs)  # LAPACK, no flush
    assert np.allclose(sparse_solve(system, rhs, "superlu"), expected, rtol=0, atol=1e-12)
    solution = sparse_solve(chain_matrix(), np.ones(3), "superlu")
    assert np.array_equal(solution, np.ones(3))  # 1 + 10⁻¹⁶⁰ rounds to 1
