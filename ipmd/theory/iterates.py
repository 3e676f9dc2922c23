"""A run's errors against the theory: f* − f(π_k) of its iterates (last, best and worst so far),
the bound forms beside them with their slacks, the fitted rate of the errors, and for aggregated
IPMD whether the passes contract at the measured rate.

Users import these as ``ipmd.theory.X`` or ``ipmd.theory.checks.X``, where the reference documents
them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import numpy.typing as npt
import pandas as pd

from ..solvers.run import Run
from . import bounds
from .trajectories import Check

__all__ = ["iterate_errors", "fitted_rate", "against_bound", "pass_contraction"]


def iterate_errors(run: Run, optimum: float) -> pd.DataFrame:
    """For k = 1..K: the last iterate's error e_k = f* − f(π_k), the best min_{t≤k} e_t and the
    worst max_{t≤k} e_t (with f as the run evaluated it, i.e. under the MDP's ρ)."""
    last = optimum - run.objective
    return pd.DataFrame({
        "k": np.arange(1, run.iterations + 1),
        "last": last,
        "best": np.minimum.accumulate(last),
        "worst": np.maximum.accumulate(last),
    })


def fitted_rate(k: npt.ArrayLike, error: npt.ArrayLike) -> float:
    """Least-squares slope of log(error) against log(k): −1/2 for the O(1/√k) of Theorem 3.6.
    Only positive errors enter the fit."""
    k = np.asarray(k, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    keep = error > 0
    if keep.sum() < 2:
        raise ValueError("fitted_rate needs at least two positive errors")
    slope, _ = np.polyfit(np.log(k[keep]), np.log(error[keep]), 1)
    return float(slope)


def against_bound(errors: pd.DataFrame, N: int, tau_: int, gamma: float, gap0: float, D0: float,
                  forms: Iterable[str] = ("theorem_3_6", "corrected"), *,
                  r_min: float = 0.0, r_max: float = 1.0, order: str = "cyclic") -> pd.DataFrame:
    """``errors`` (from :func:`iterate_errors`) with a column per bound form and, for each, the
    slack of the best, last and worst iterate (bound − error; negative = the bound fails).
    ``r_min``, ``r_max`` and ``order`` are passed to ``"repaired"``."""
    missing = {"k", "best", "last", "worst"} - set(errors.columns)
    if missing:
        raise ValueError(f"errors must have the columns of iterate_errors(), missing {sorted(missing)}")
    frame = errors[errors.k >= 2].copy()
    for form in forms:
        frame[form] = bounds.evaluate_form(form, N, tau_, gamma, frame.k.to_numpy(), gap0, D0,
                                           r_min=r_min, r_max=r_max, order=order)
        for which in ("best", "last", "worst"):
            frame[f"{form} − {which}"] = frame[form] - frame[which]
    return frame


def pass_contraction(errors: npt.ArrayLike, n_tasks: int, rate: float, low: float, high: float,
                     tolerance: float = 0.05) -> tuple[Check, Check]:
    """For aggregated IPMD, for which no rate is proven (``docs/aggregated.md``): do the passes
    bear out the measured rate?

    ``errors`` are e_0, …, e_K (``optimum − Run.objective_with_start``), ``rate`` the per-iteration linear
    rate measured on them (:func:`ipmd.analysis.linear_rate` over [``low``, ``high``]). Over the
    passes p of N iterations whose ends lie in that window, the factors e_{(p+1)N}/e_{pN}:

    - ``every pass contracts``: each factor is below 1 (slack −max log factor);
    - ``pass factor matches the rate``: their geometric mean is exp(−rate·N) within a relative
      ``tolerance`` on the logarithm.
    """
    errors = np.asarray(errors, dtype=np.float64)
    ends = errors[:: int(n_tasks)]
    inside = (ends >= low) & (ends <= high)
    both = inside[1:] & inside[:-1]
    if not np.isfinite(rate) or rate <= 0 or both.sum() < 1:
        raise ValueError(f"pass_contraction needs a positive finite rate and a complete pass in [{low}, {high}], "
                         f"got rate={rate} and {int(both.sum())} passes")
    log_factors = np.log(ends[1:][both] / ends[:-1][both])
    passes = np.flatnonzero(both)
    worst = int(np.argmax(log_factors))
    contracts = Check("every pass contracts", float(-log_factors[worst]), 0.0, f"pass={passes[worst]}")
    relative = abs(log_factors.mean() / (-rate * n_tasks) - 1.0)
    return contracts, Check("pass factor matches the rate", tolerance - relative, 0.0,
                            f"{passes.size} passes, geometric mean {np.exp(log_factors.mean()):.4g} "
                            f"vs exp(−rN) = {np.exp(-rate * n_tasks):.4g}")
