"""Argument checks shared across the package: each names the argument it refuses."""

from __future__ import annotations

import os
from numbers import Integral, Real
from typing import Any, TypeGuard

import numpy as np

from .types import Seed

__all__ = ["is_integer", "is_real", "integer", "real", "positive", "boolean", "random_seed", "memory_limit",
           "check_memory", "format_bytes"]


def is_integer(value: object) -> TypeGuard[int | np.integer[Any]]:
    """True for Python and numpy integers, False for bools (which Python counts as integers)."""
    return isinstance(value, (Integral, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value: object) -> TypeGuard[float | np.floating[Any] | np.integer[Any]]:
    """True for Python and numpy reals (integers included), False for bools."""
    return isinstance(value, (Real, np.floating, np.integer)) and not isinstance(value, (bool, np.bool_))


def integer(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int, refusing bools, floats and strings (TypeError) and values out of
    [minimum, maximum] (ValueError)."""
    if not is_integer(value):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {value}")
    return value


def real(name: str, value: Any, minimum: float | None = None, maximum: float | None = None, *,
         open_minimum: bool = False, open_maximum: bool = False) -> float:
    """``value`` as a finite float (TypeError for non-numbers, ValueError for NaN, inf or out of
    range)."""
    if not is_real(value):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise ValueError(f"{name} is too large for a float, got {value!r}") from None
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if minimum is not None and (value <= minimum if open_minimum else value < minimum):
        raise ValueError(f"{name} must be {'>' if open_minimum else '>='} {minimum:g}, got {value:g}")
    if maximum is not None and (value >= maximum if open_maximum else value > maximum):
        raise ValueError(f"{name} must be {'<' if open_maximum else '<='} {maximum:g}, got {value:g}")
    return value


def positive(name: str, value: Any) -> float:
    """``value`` as a finite float > 0 (TypeError for non-numbers, ValueError otherwise)."""
    if not is_real(value):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def boolean(name: str, value: object) -> bool:
    """``value`` as a bool, refusing anything but ``bool`` and ``numpy.bool_`` (TypeError)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def progress_disable(progress: object) -> bool | None:
    """tqdm's ``disable`` for a ``progress`` argument: True shows a bar always (even when stderr
    is not a terminal), False never, None only when stderr is a terminal (tqdm's
    ``disable=None``: a log file gets no updates). Anything else is a TypeError naming
    ``progress``. One rule for the solvers, the sweeps and the notebook runner (issue 29)."""
    if progress is None:
        return None
    if not isinstance(progress, (bool, np.bool_)):
        raise TypeError(f"progress must be a bool or None (None: a bar only on a terminal), got {progress!r}")
    return not progress


def random_seed(name: str, value: Any) -> Seed:
    """``value`` as a source of randomness for ``numpy.random.default_rng``: None (fresh entropy),
    a non-negative integer (returned as an int), or a ``numpy.random.Generator``,
    ``BitGenerator`` or ``SeedSequence`` (returned as given). Bools, floats, strings and
    sequences are refused (TypeError), negative integers too (ValueError), each naming ``name``:
    numpy's own message ("expected non-negative integer") names no argument."""
    if value is None or isinstance(value, (np.random.Generator, np.random.BitGenerator, np.random.SeedSequence)):
        return value
    if not is_integer(value):
        raise TypeError(f"{name} must be a non-negative integer, a numpy.random.Generator or None, got {value!r}")
    value = int(value)
    if value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value}")
    return value


def memory_limit() -> int:
    """Bytes of physical memory on this machine (``IPMD_MEMORY_LIMIT`` overrides).

    ``IPMD_MEMORY_LIMIT`` is a positive whole number of bytes (``2000000000``, ``2_000_000_000``);
    anything else is a ``ValueError`` naming the variable."""
    override = os.environ.get("IPMD_MEMORY_LIMIT")
    if override is not None and override.strip():
        try:
            limit = int(override)
        except ValueError:
            raise ValueError(f"IPMD_MEMORY_LIMIT must be a positive whole number of bytes, such as 2000000000, "
                             f"got {override!r}") from None
        if limit < 1:
            raise ValueError(f"IPMD_MEMORY_LIMIT must be a positive whole number of bytes, got {override!r}")
        return limit
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 16 * 2**30


def format_bytes(n: float) -> str:
    """1.5 GiB, 72.8 TiB, …"""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if n < 1024 or unit == "EiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} EiB"  # pragma: no cover


def check_memory(what: str, nbytes: float) -> None:
    """Refuse, before allocating, a request that needs more than this machine's memory."""
    limit = memory_limit()
    if nbytes > limit:
        raise ValueError(f"{what} would need {format_bytes(nbytes)}, more than this machine's "
                         f"{format_bytes(limit)} of memory")
