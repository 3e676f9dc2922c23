"""The type aliases of the package's annotations (for type checkers and readers; the numpydoc
sections of each function give the shapes). numpy arrays are ``numpy.typing.NDArray`` of their
dtype; an argument that any array-like will do is ``numpy.typing.ArrayLike``."""

from __future__ import annotations

import os
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

__all__ = ["FloatArray", "IntArray", "BoolArray", "AnyArray", "PathLike", "Seed", "Sparse"]

#: A float64 array (values, policies, rewards, …).
FloatArray: TypeAlias = npt.NDArray[np.float64]
#: An integer array (task sequences, visit counts, states, …).
IntArray: TypeAlias = npt.NDArray[np.integer[Any]]
#: A boolean array (masks).
BoolArray: TypeAlias = npt.NDArray[np.bool_]
#: An array of any dtype.
AnyArray: TypeAlias = npt.NDArray[Any]
#: A file-system path as the functions that write files take it.
PathLike: TypeAlias = str | os.PathLike[str]
#: What ``numpy.random.default_rng`` takes: None (fresh entropy), a non-negative integer, or a
#: Generator, BitGenerator or SeedSequence.
Seed: TypeAlias = int | np.integer[Any] | np.random.Generator | np.random.BitGenerator | np.random.SeedSequence | None
#: A scipy.sparse matrix or array. scipy ships no annotations and its stub package is not in the
#: lock (pyproject's [tool.mypy]), so to a type checker it is Any: the name says what is meant.
Sparse: TypeAlias = Any
