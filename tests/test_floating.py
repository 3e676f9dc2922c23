"""Flush-to-zero around SuperLU (ipmd._floating)."""

import platform
import sys

import numpy as np
import pytest
import scipy.sparse as sps
from scipy.sparse.linalg import splu

from ipmd import _floating
from ipmd.evaluation import sparse_solve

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


def test_exception_flags_raised_inside_survive():
    with _floating.flush_subnormals(), np.errstate(divide="raise"), pytest.raises(FloatingPointError):
        np.array([1.0]) / np.array([0.0])


def test_sparse_solve_unchanged_by_the_flush():
    rng = np.random.default_rng(0)
    n = 200
    P = sps.random(n, n, density=0.03, random_state=rng, format="csr") + sps.identity(n) * 1e-3
    P = sps.diags(1.0 / np.asarray(P.sum(axis=1)).ravel()) @ P
    system = (sps.identity(n) - 0.9 * P).tocsc()
    rhs = rng.normal(size=(n, 2))
    expected = np.linalg.solve(system.toarray(), rhs)  # LAPACK, no flush
    assert np.allclose(sparse_solve(system, rhs), expected, rtol=0, atol=1e-12)
    solution = sparse_solve(chain_matrix(), np.ones(3))
    assert np.array_equal(solution, np.ones(3))  # 1 + 10⁻¹⁶⁰ rounds to 1
