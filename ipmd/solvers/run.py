"""The record of one solver run."""

from __future__ import annotations

import errno
import io
import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._core.io import atomic_path, check_output_file, json_plain
from .._core.types import PathLike
from .._core.validate import check_memory, real

__all__ = ["Run", "RunFileNotFoundError"]

#: The array fields :meth:`Run.save` writes (those that are None are left out).
_ARRAYS = ("objective", "tasks", "steps", "q_evaluations", "policy", "log_policy", "policies", "samples", "recorded",
           "q_errors", "estimated_objective", "objective_interval", "evaluation_samples", "certificate")
#: The fields of an estimated objective (:func:`ipmd.solvers.env_ipmd`): all three or none.
_ESTIMATED = ("estimated_objective", "objective_interval", "evaluation_samples")
#: The file format :meth:`Run.save` writes and :meth:`Run.load` accepts.
_FORMAT = "ipmd.Run/1"


def _json_default(value: object) -> Any:
    """numpy scalars and arrays as their Python values (:func:`~ipmd._core.io.json_plain`); anything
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
    estimated_objective : (J + 1,) or None
        For runs that learn from an environment (:func:`ipmd.solvers.env_ipmd`): f̂, the sum over
        tasks of the mean discounted return of episodes from ρ, at π₀ and then after each update
        of :attr:`updates` (positions as :attr:`objective_with_start`). Where no model was given,
        ``objective`` and ``objective0`` are NaN: the exact f is reported only where a model
        exists. None for every other run.
    objective_interval : (J + 1, 2) or None
        The lower and upper ends of a confidence interval for f at the same iterates, at the
        level ``settings["confidence"]``, of the kind ``settings["interval"]`` (``"hoeffding"``
        or ``"t"``, see :func:`ipmd.solvers.env_ipmd`).
    evaluation_samples : (J + 1,) int or None
        Env steps spent estimating f up to and including each estimate, counted apart from the
        learning budget in ``samples``.
    certificate : (K,) or None
        For the exact-evaluation solvers asked for it (``tol=`` or ``certify=True`` of
        :func:`ipmd.ipmd`, :func:`ipmd.pmd`, :func:`ipmd.aggregated_ipmd`): ``certificate[k]`` =
        C(π_{k+1}) ≥ f(π*) − f(π_{k+1}), the reach certificate of the iterate after update k
        (:func:`ipmd.theory.certificates.certificate`, from the exact Q), positions as ``objective``;
        NaN after the updates a ``certify`` of update numbers left out. With
        ``tol`` the run stops at the first k with ``certificate[k]`` ≤ ``tol``, so K may be fewer
        than the iterations asked (``settings["max_iterations"]``). None for every other run, and
        in files saved before the field existed.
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
    estimated_objective: np.ndarray | None = None
    objective_interval: np.ndarray | None = None
    evaluation_samples: np.ndarray | None = None
    certificate: np.ndarray | None = None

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

    def save(self, path: PathLike) -> Path:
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
    def load(cls, path: PathLike) -> Run:
        """A run written by :meth:`save` (no pickles are read), checked field by field.

        Everything read is validated before a Run is built: the archive and every member's CRC,
        each array's header (its declared size against the bytes present and this machine's
        memory), the format tag, the presence of every field and the absence of any other, each
        field's dtype, the shapes against K = len(tasks) and J = len(recorded) (K where nothing is
        recorded), and the values the solvers guarantee: finite floats, positive steps, policies
        on the simplex, counts that never decrease. Anything else raises a ``ValueError`` naming
        the file and the field; a missing file raises :class:`RunFileNotFoundError`, which is a
        ``FileNotFoundError`` and a ``ValueError`` both."""
        path = Path(path)
        fields = _read_fields(path)
        meta = _read_meta(path, fields.pop("meta"), model_free="estimated_objective" in fields)
        arrays = _check_arrays(path, fields, meta)
        return cls(method=meta["method"], objective0=meta["objective0"], tau=meta["tau"], wall_time=meta["wall_time"],
                   settings=meta["settings"], log_policy=arrays.pop("log_policy", None), **arrays)

    def to_frame(self, optimum: float | None = None) -> pd.DataFrame:
        """One row per recorded update (every update unless ``recorded`` says otherwise), with
        k the update's 0-based index: ``k``, ``task``, ``step``, ``q_evaluations``,
        ``objective`` (= f(π_{k+1})), and with ``optimum`` = f(π*) also ``error`` =
        f(π*) − f(π_{k+1}); ``samples`` for sample-based runs, ``q_error`` where the run
        measured its estimates' errors, and for runs with an estimated objective
        ``estimated_objective``, ``lower``, ``upper`` and ``evaluation_samples`` (after the
        update, as ``objective``), and ``certificate`` where the run recorded certificates."""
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
        if self.estimated_objective is not None and self.objective_interval is not None:
            frame["estimated_objective"] = self.estimated_objective[1:]
            frame["lower"], frame["upper"] = self.objective_interval[1:, 0], self.objective_interval[1:, 1]
            if self.evaluation_samples is not None:
                frame["evaluation_samples"] = self.evaluation_samples[1:]
        if self.certificate is not None:
            frame["certificate"] = self.certificate
        if optimum is not None:
            frame["error"] = real("optimum", optimum) - self.objective
        return frame

    def __repr__(self) -> str:
        return (
            f"Run(method={self.method!r}, iterations={self.iterations}, "
            f"objective0={self.objective0:.6g}, final={self.objective[-1]:.6g}, tau={self.tau}, "
            f"wall_time={self.wall_time:.3g}s)"
        )


#: The fields every saved run holds; the other :data:`_ARRAYS` are optional.
_REQUIRED = ("objective", "tasks", "steps", "q_evaluations", "policy")
#: Per array field: its dtype kind ("f" float, "i" integer) and number of dimensions.
_LAYOUT = {"objective": ("f", 1), "tasks": ("i", 1), "steps": ("f", 1), "q_evaluations": ("i", 1),
           "policy": ("f", 2), "log_policy": ("f", 2), "policies": ("f", 3), "samples": ("i", 1),
           "recorded": ("i", 1), "q_errors": ("f", 1), "estimated_objective": ("f", 1),
           "objective_interval": ("f", 2), "evaluation_samples": ("i", 1), "certificate": ("f", 1)}
#: The scalars of the ``meta`` field, with the JSON types they must have.
_META = {"format": (str,), "method": (str,), "objective0": (int, float), "tau": (int,), "wall_time": (int, float),
         "settings": (dict,)}
#: Tolerance on a loaded policy row's sum (the solvers normalise to rounding; SLSQP to its own tolerance).
_ROW_ATOL = 1e-6


#: What :mod:`zipfile` raises on a damaged archive: a bad signature, size or CRC, a truncated or
#: corrupt deflate stream, an unknown version, compression method or encryption flag.
_UNREADABLE = (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError, RuntimeError)


class RunFileNotFoundError(FileNotFoundError, ValueError):
    """:meth:`Run.load` of a path where there is no file: a ``FileNotFoundError`` (``errno``
    ENOENT, ``filename`` the path) for callers that catch a missing file, and a ``ValueError``
    like every other refusal of :meth:`Run.load`. The message names the path."""

    def __init__(self, path: PathLike) -> None:
        super().__init__(f"path {str(path)!r} is not a run written by Run.save: no such file")
        self.errno, self.filename = errno.ENOENT, str(path)

    def __str__(self) -> str:  # the message alone, not OSError's "[Errno 2] …: 'path'"
        return str(self.args[0])

    def __reduce__(self) -> tuple[type, tuple[str]]:  # pickles (to a worker and back) as built
        return type(self), (self.filename,)


def _invalid(path: Path, reason: str) -> ValueError:
    return ValueError(f"path {str(path)!r} is not a run written by Run.save: {reason}")


def _read_fields(path: Path) -> dict[str, np.ndarray]:
    """Every member of the ``.npz`` at ``path`` as an array, by field name: the archive, each
    member's CRC and each ``.npy`` header are checked, and a member's declared size is held to
    the bytes present before anything is allocated. Unknown, repeated and missing fields are
    refused."""
    try:
        archive = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise RunFileNotFoundError(path) from None
    except IsADirectoryError:
        raise _invalid(path, "it is a directory") from None
    except _UNREADABLE as error:
        raise _invalid(path, f"not a readable .npz archive ({str(error) or type(error).__name__})") from None
    fields = {}
    with archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            if name not in _ARRAYS and name != "meta" or not info.filename.endswith(".npy"):
                raise _invalid(path, f"unknown field {info.filename!r}")
            if name in fields:
                raise _invalid(path, f"field {name!r} appears twice")
            try:
                check_memory(f"field {name!r}", info.file_size)
                raw = archive.read(info)  # checks the CRC
            except _UNREADABLE as error:
                raise _invalid(path, f"field {name!r} cannot be read ({str(error) or type(error).__name__})") from None
            fields[name] = _npy_array(path, name, raw)
    missing = [name for name in ("meta",) + _REQUIRED if name not in fields]
    if missing:
        raise _invalid(path, f"field {missing[0]!r} is missing")
    return fields


def _npy_array(path: Path, name: str, raw: bytes) -> np.ndarray:
    """The array a ``.npy`` file's bytes hold, refusing objects and a header whose shape does not
    match the bytes that follow it."""
    stream = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(stream)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
            np.lib.format.read_array_header_2_0
        shape, fortran_order, dtype = read_header(stream)
    except (ValueError, OSError, EOFError, SyntaxError, TypeError) as error:
        raise _invalid(path, f"field {name!r} has no valid .npy header ({error})") from None
    if dtype.hasobject or dtype.kind not in "biufcU":
        raise _invalid(path, f"field {name!r} has dtype {dtype}, not a plain numeric or string dtype")
    offset = stream.tell()
    expected = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if len(raw) - offset != expected:
        raise _invalid(path, f"field {name!r} declares shape {shape} of {dtype} ({expected} bytes) but holds "
                             f"{len(raw) - offset} bytes")
    array = np.frombuffer(raw, dtype=dtype, count=expected // max(dtype.itemsize, 1), offset=offset)
    return array.reshape(shape, order="F" if fortran_order else "C").copy()


def _read_meta(path: Path, meta: np.ndarray, model_free: bool = False) -> dict:
    """The scalars and settings stored as JSON in the ``meta`` field, each checked. With
    ``model_free`` (a run with an estimated objective) ``objective0`` may also be NaN."""
    if meta.ndim != 0 or meta.dtype.kind != "U":
        raise _invalid(path, f"field 'meta' must be a JSON string, got {meta.dtype} of shape {meta.shape}")
    try:
        values = json.loads(str(meta))
    except ValueError as error:
        raise _invalid(path, f"field 'meta' is not valid JSON ({error})") from None
    if not isinstance(values, dict):
        raise _invalid(path, f"field 'meta' must hold a JSON object, got {type(values).__name__}")
    if values.get("format") != _FORMAT:
        raise _invalid(path, f"format {values.get('format')!r}, expected {_FORMAT!r}")
    for key, types in _META.items():
        if key not in values:
            raise _invalid(path, f"meta field {key!r} is missing")
        if not isinstance(values[key], types) or isinstance(values[key], bool):
            raise _invalid(path, f"meta field {key!r} must be {' or '.join(t.__name__ for t in types)}, "
                                 f"got {values[key]!r}")
    extra = sorted(set(values) - set(_META))
    if extra:
        raise _invalid(path, f"unknown meta field {extra[0]!r}")
    if not values["method"]:
        raise _invalid(path, "meta field 'method' is empty")
    for key, minimum in (("objective0", None), ("wall_time", 0.0)):
        try:
            value = float(values[key])
        except OverflowError:
            value = float("inf")
        if key == "objective0" and model_free and np.isnan(value):
            values[key] = value  # no model: the exact f(π₀) is unknown
            continue
        if not np.isfinite(value) or (minimum is not None and value < minimum):
            raise _invalid(path, f"meta field {key!r} must be finite{' and >= 0' if minimum is not None else ''}, "
                                 f"got {values[key]!r}")
        values[key] = value
    return values


def _check_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> dict[str, np.ndarray]:
    """The array fields, each with its dtype, shape and the values the solvers guarantee checked
    against K = len(tasks) and J (the number of recorded updates)."""
    for name, array in arrays.items():
        kind, ndim = _LAYOUT[name]
        if kind == "f" and array.dtype.kind != "f" or kind == "i" and array.dtype.kind not in "iu":
            raise _invalid(path, f"field {name!r} must hold {'floats' if kind == 'f' else 'integers'}, "
                                 f"got dtype {array.dtype}")
        if array.ndim != ndim:
            raise _invalid(path, f"field {name!r} must have {ndim} dimension{'s' * (ndim > 1)}, got shape "
                                 f"{array.shape}")
        model_free = name == "objective" and "estimated_objective" in arrays and bool(np.all(np.isnan(array)))
        # certify= update numbers leave NaN after the other updates; what was certified is finite
        uncertified = np.isnan(array) if name == "certificate" else False
        if kind == "f" and not model_free and not np.all(np.isfinite(array) | uncertified):
            raise _invalid(path, f"field {name!r} holds NaN or inf")
        if kind == "i":
            if array.dtype.kind == "u" and array.size and array.max() > np.iinfo(np.int64).max:
                raise _invalid(path, f"field {name!r} holds integers beyond int64")
            arrays[name] = array.astype(np.int64, copy=False)
    K = arrays["tasks"].shape[0]
    if K < 1:
        raise _invalid(path, "field 'tasks' is empty (a run has K >= 1 updates)")
    recorded = arrays.get("recorded")
    if recorded is not None and not (recorded.size and recorded[0] >= 1 and recorded[-1] == K
                                     and np.all(np.diff(recorded) > 0)):
        raise _invalid(path, f"field 'recorded' must increase from >= 1 to K = {K}, got {recorded.size} entries "
                             f"from {recorded[:1].tolist()} to {recorded[-1:].tolist()}")
    J = K if recorded is None else recorded.shape[0]
    S, A = arrays["policy"].shape
    present = [name for name in _ESTIMATED if name in arrays]
    if present and len(present) != len(_ESTIMATED):
        missing = next(name for name in _ESTIMATED if name not in arrays)
        raise _invalid(path, f"field {missing!r} is missing (an estimated objective has all of {_ESTIMATED})")
    expected = {"objective": (J,), "steps": (K,), "q_evaluations": (J,), "samples": (J,), "q_errors": (K,),
                "policy": (S, A), "log_policy": (S, A), "policies": (K + 1, S, A), "estimated_objective": (J + 1,),
                "objective_interval": (J + 1, 2), "evaluation_samples": (J + 1,), "certificate": (J,)}
    for name, shape in expected.items():
        if name in arrays and arrays[name].shape != shape:
            raise _invalid(path, f"field {name!r} has shape {arrays[name].shape}, expected {shape} (K = {K} "
                                 f"updates, J = {J} recorded, policy {S}×{A})")
    if S < 1 or A < 1:
        raise _invalid(path, f"field 'policy' is empty, shape {(S, A)}")
    checks = [("tasks", lambda x: np.all(x >= -1), "task indices >= -1"),
              ("steps", lambda x: np.all(x > 0), "positive steps"),
              ("q_evaluations", lambda x: np.all(x >= 1) and np.all(np.diff(x) >= 0), "counts >= 1, non-decreasing"),
              ("samples", lambda x: np.all(x >= 0) and np.all(np.diff(x) >= 0), "counts >= 0, non-decreasing"),
              ("q_errors", lambda x: np.all(x >= 0), "errors >= 0"),
              ("certificate", lambda x: np.all(np.isnan(x) | (x >= 0)), "certificates >= 0 (NaN where not certified)"),
              ("objective_interval", lambda x: np.all(x[:, 0] <= x[:, 1]), "intervals with lower <= upper"),
              ("evaluation_samples", lambda x: np.all(x >= 0) and np.all(np.diff(x) >= 0),
               "counts >= 0, non-decreasing"),
              ("policy", _on_simplex, f"rows on the probability simplex (within {_ROW_ATOL:g})"),
              ("policies", _on_simplex, f"rows on the probability simplex (within {_ROW_ATOL:g})")]
    for name, holds, what in checks:
        if name in arrays and not holds(arrays[name]):
            raise _invalid(path, f"field {name!r} must hold {what}")
    if not 1 <= meta["tau"] <= K + 1:
        raise _invalid(path, f"meta field 'tau' must lie in [1, K + 1] = [1, {K + 1}], got {meta['tau']}")
    return arrays


def _on_simplex(pi: np.ndarray) -> bool:
    return bool(np.all(pi >= 0) and np.all(pi <= 1) and np.all(np.abs(pi.sum(axis=-1) - 1.0) <= _ROW_ATOL))
