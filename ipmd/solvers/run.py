"""The record of one solver run."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .._core.io import atomic_path, check_output_file, json_plain
from .._core.validate import real

__all__ = ["Run"]

#: The array fields :meth:`Run.save` writes (those that are None are left out).
_ARRAYS = ("objective", "tasks", "steps", "q_evaluations", "policy", "log_policy", "policies", "samples", "recorded",
           "q_errors")
#: The file format :meth:`Run.save` writes and :meth:`Run.load` accepts.
_FORMAT = "ipmd.Run/1"


def _json_default(value):
    """numpy scalars and arrays as their Python values (:func:`~ipmd._io.json_plain`); anything
    else as its repr."""
    try:
        return json_plain(value)
    except TypeError:
        return repr(value)


@dataclass(frozen=True, eq=False)
class Run:
    """What a solver did, iteration by iteration.

    Attributes
    ----------
    method : str
        ``"ipmd"`` (Algorithm 3.1), ``"pmd"`` (Algorithm 2.1 on Σᵢ Qⁱ), …
    objective : (K,), or (J,) where only some updates were recorded
        ``objective[k]`` = f(π_{k+1}), the value after the k-th update (as Appendix A records
        ``cum_f``). Where ``recorded`` is set, ``objective[j]`` = f(π_{recorded[j]}).
    objective0 : float
        f(π₀).
    tasks : (K,) int
        The task whose Q drove update k; −1 where all tasks did (centralised PMD).
    steps : (K,)
        α_k.
    q_evaluations : (K,) int, or (J,) as ``objective``
        Task Q-functions evaluated up to and including update k (one per IPMD update, N per
        PMD update): the cost axis on which IPMD and PMD compare fairly.
    policy : (n_states, n_actions)
        π_K, the final policy.
    log_policy : (n_states, n_actions) or None
        log π_K as the exact mirror step carries it (entries can be far below log of the
        smallest float, where ``policy`` reads 0); None for the SLSQP step.
    tau : int
        The realised τ of Assumption 1: one more than the longest run of iterations without
        some task (see :func:`ipmd.orders.realised_tau`); 1 for centralised PMD.
    wall_time : float
        Seconds spent in the solver loop, the K updates only (for the exact-Q solvers the
        evaluation of f(π₀) before the loop is not counted), so wall_time / K is the cost of
        an iteration.
    policies : (K + 1, n_states, n_actions) or None
        π₀, …, π_K when the run was asked to keep them (``keep_policies=True``).
    samples : (K,) int, (J,) as ``objective``, or None
        Transitions sampled up to and including update k, for sample-based runs.
    recorded : (J,) int or None
        The updates after which f was recorded, increasing, the last = K: ``objective``,
        ``q_evaluations`` and ``samples`` hold one entry per recorded update (the actor-critic
        records every ``record_every`` transitions). None: every update was recorded (J = K).
        ``tasks`` and ``steps`` always hold all K updates; :attr:`updates` gives the k of each
        ``objective`` entry either way.
    q_errors : (K,) or None
        For sample-based IPMD and aggregated IPMD: ‖Q̂_k − Qⁱ_{π_k}‖∞, the sup-norm error of update
        k's estimate against the exact Q of its task (measured along the run, as f is), the ε_k of
        ``bounds.repaired(..., q_error=)``. None for exact Q and the actor-critic.
    """

    method: str
    objective: np.ndarray
    objective0: float
    tasks: np.ndarray
    steps: np.ndarray
    q_evaluations: np.ndarray
    policy: np.ndarray
    log_policy: np.ndarray | None
    tau: int
    wall_time: float
    policies: np.ndarray | None = None
    samples: np.ndarray | None = None
    settings: dict = field(default_factory=dict)
    recorded: np.ndarray | None = None
    q_errors: np.ndarray | None = None

    @property
    def iterations(self) -> int:
        """K, the number of updates."""
        return self.tasks.shape[0]

    @property
    def updates(self) -> np.ndarray:
        """The number of updates behind each entry of ``objective``, (J,): 1, 2, …, K when every
        update was recorded, else ``recorded``; ``objective[j]`` = f(π_{updates[j]})."""
        return np.arange(1, self.iterations + 1) if self.recorded is None else self.recorded

    @property
    def objective_with_start(self) -> np.ndarray:
        """f(π₀) followed by ``objective``: f(π₀), f(π₁), …, f(π_K), (K + 1,), or f(π₀) and the
        recorded values, (J + 1,). ``objective`` itself always means the values after updates."""
        return np.concatenate(([self.objective0], self.objective))

    def save(self, path) -> Path:
        """Write the run to ``path`` (``.npz`` is appended if missing), atomically: its arrays,
        and its scalars and :attr:`settings` as JSON inside the same file. :meth:`load` reads it
        back. Settings that JSON cannot hold (a callable step, say) are stored as their ``repr``."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        check_output_file(path, "path")
        arrays = {name: getattr(self, name) for name in _ARRAYS if getattr(self, name) is not None}
        meta = {"format": _FORMAT, "method": self.method, "objective0": float(self.objective0),
                "tau": int(self.tau), "wall_time": float(self.wall_time), "settings": self.settings}
        arrays["meta"] = np.array(json.dumps(meta, default=_json_default, sort_keys=True))
        with atomic_path(path) as temporary, open(temporary, "wb") as stream:
            np.savez_compressed(stream, **arrays)
        return path

    @classmethod
    def load(cls, path) -> Run:
        """A run written by :meth:`save` (no pickles are read)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                arrays = {name: data[name] for name in _ARRAYS if name in data.files}
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as error:
            raise ValueError(f"path {str(path)!r} is not a run written by Run.save ({error})") from None
        if meta.get("format") != _FORMAT:
            raise ValueError(f"path {str(path)!r} is not a run written by Run.save (format {meta.get('format')!r})")
        return cls(method=meta["method"], objective0=meta["objective0"], tau=meta["tau"], wall_time=meta["wall_time"],
                   settings=meta["settings"], log_policy=arrays.pop("log_policy", None), **arrays)

    def to_frame(self, optimum: float | None = None) -> pd.DataFrame:
        """One row per recorded update (every update unless ``recorded`` says otherwise), with
        k the update's 0-based index: ``k``, ``task``, ``step``, ``q_evaluations``,
        ``objective`` (= f(π_{k+1})), and with ``optimum`` = f(π*) also ``error`` =
        f(π*) − f(π_{k+1}); ``samples`` for sample-based runs, and ``q_error`` where the run
        measured its estimates' errors."""
        k = self.updates - 1
        frame = pd.DataFrame(
            {
                "method": self.method,
                "k": k,
                "task": self.tasks[k],
                "step": self.steps[k],
                "q_evaluations": self.q_evaluations,
                "objective": self.objective,
            }
        )
        if self.samples is not None:
            frame["samples"] = self.samples
        if self.q_errors is not None:
            frame["q_error"] = self.q_errors[k]
        if optimum is not None:
            frame["error"] = real("optimum", optimum) - self.objective
        return frame

    def __repr__(self) -> str:
        return (
            f"Run(method={self.method!r}, iterations={self.iterations}, "
            f"objective0={self.objective0:.6g}, final={self.objective[-1]:.6g}, tau={self.tau}, "
            f"wall_time={self.wall_time:.3g}s)"
        )
