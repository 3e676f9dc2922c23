"""The sweep spec: loaded from TOML or a dict, validated before anything runs, and expanded
into its settings (:func:`load_spec`, :func:`expand`), with the seed of each replicate
(:func:`replicate_seed`). What a spec may hold and what a sweep guarantees:
:mod:`ipmd.experiments.sweeps`."""

from __future__ import annotations

import itertools
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .._core.types import PathLike

__all__ = ["load_spec", "expand", "replicate_seed", "SPEC_KEYS", "MAX_RUNS"]

#: The most runs (settings × seeds) one sweep may hold. The parent keeps about a kilobyte per run
#: and ``runs/`` two files per run; a million runs is beyond any study here (the largest
#: committed sweep has 108) and still lists in seconds.
MAX_RUNS = 1_000_000

#: Every key a spec may hold, with the type of one value (a list of such values is swept).
SPEC_KEYS = {
    "": {"name": str, "seeds": int, "master_seed": int, "record": str, "targets": float, "zip": str},
    "problem": {"tasks": str, "gamma": float},
    "solver": {"method": str, "order": str, "step": str, "iterations": int, "tau": int, "q_estimator": str,
               "q_budget": int, "horizon": int, "epsilon": float, "critic_step": float, "mirror": str,
               "c0": float, "graph": str, "solver": str, "certify": bool},
}
REQUIRED = {"": ("name", "seeds"), "problem": ("tasks",), "solver": ("iterations",)}
DEFAULTS = {"master_seed": 0, "record": "log", "gamma": 0.99, "method": "ipmd", "order": "cyclic", "step": "theorem"}
#: Values of an option that mean "no effect" (its default where the method has it), which a
#: setting may carry for an option that does not apply to its method: a zipped list must give
#: every setting a value (``step = "adaptive"`` names adaptive PMD's own step).
NEUTRAL = {"order": ("cyclic",), "step": ("theorem", "adaptive"), "mirror": ("exact",), "graph": ("ring",),
           "c0": (1.0,), "epsilon": (0.0,), "certify": (False,)}
METHODS = ("ipmd", "pmd", "actor_critic", "aggregated_ipmd", "adaptive_pmd", "federated_npg")
#: The methods that take ``certify=True`` (``Run.certificate``, the reach certificate C(π_{k+1}) ≥
#: f* − f(π_{k+1}) after every update): a spec's ``certify = true`` applies to these only.
CERTIFIED = ("ipmd", "pmd", "aggregated_ipmd")


def load_spec(spec: PathLike | dict[str, Any]) -> dict[str, Any]:
    """A validated spec from a TOML path or a dict: unknown keys and wrong types are refused
    with an error that names the key, before anything runs."""
    if isinstance(spec, (str, Path)):
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"spec {str(path)!r} is not a file")
        try:
            spec = tomllib.loads(path.read_bytes().decode("utf-8"))
        except UnicodeDecodeError as error:
            raise ValueError(f"spec {str(path)!r} is not UTF-8 text (byte {error.start}: {error.reason})") from None
        except OSError as error:
            raise ValueError(f"spec {str(path)!r} cannot be read: {error.strerror or error}") from None
        except tomllib.TOMLDecodeError as error:
            raise ValueError(f"spec {str(path)!r} is not valid TOML: {error}") from None
    if not isinstance(spec, dict):
        raise TypeError(f"spec must be a TOML path or a dict, got {type(spec).__name__}")
    out: dict[str, Any] = {"problem": {}, "solver": {}}
    for key, value in spec.items():
        if key in ("problem", "solver"):
            if not isinstance(value, dict):
                raise TypeError(f"spec [{key}] must be a table")
            for inner, inner_value in value.items():
                out[key][inner] = _checked(key, inner, inner_value)
        else:
            out[key] = _checked("", key, value)
    for section, keys in REQUIRED.items():
        where = out if section == "" else out[section]
        for key in keys:
            if key not in where:
                raise ValueError(f"spec needs {(section + '.') if section else ''}{key}")
    for key, value in DEFAULTS.items():
        section = "" if key in SPEC_KEYS[""] else ("problem" if key in SPEC_KEYS["problem"] else "solver")
        (out if section == "" else out[section]).setdefault(key, value)
    if isinstance(out["seeds"], list) or out["seeds"] < 1:
        raise ValueError(f"spec seeds must be one integer >= 1, got {out['seeds']!r}")
    if out["master_seed"] < 0:  # numpy's SeedSequence would say "expected non-negative integer", naming nothing
        raise ValueError(f"spec master_seed must be an integer >= 0, got {out['master_seed']!r}")
    for key in ("iterations", "tau", "q_budget", "horizon"):  # counts: the runs would fail on each, one by one
        for count in as_list(out["solver"].get(key, [])):
            if count < 1:
                raise ValueError(f"spec solver.{key} must be >= 1, got {count}")
    for target in as_list(out.get("targets", [])):
        if not 0 < target < 1:
            raise ValueError(f"spec targets must lie in (0, 1) (fractions of the initial error), got {target!r}")
    zipped = as_list(out.get("zip", []))
    twice = next((key for i, key in enumerate(zipped) if key in zipped[:i]), None)
    if twice is not None:
        raise ValueError(f"spec zip names {twice!r} twice; each key once")
    lengths = set()
    for key in zipped:
        home = next((name for name in ("problem", "solver") if key in out[name]), None)
        if home is None:
            raise ValueError(f"spec zip names {key!r}, which is not a problem or solver key of this spec")
        if not isinstance(out[home][key], list):
            raise ValueError(f"spec zip: {home}.{key} must be a list to be zipped")
        lengths.add(len(out[home][key]))
    if len(lengths) > 1:
        raise ValueError(f"spec zip: the zipped lists {zipped} must have equal lengths, got {sorted(lengths)}")
    if out["record"] not in ("log", "all"):
        raise ValueError(f"spec record must be 'log' or 'all', got {out['record']!r}")
    for method in as_list(out["solver"]["method"]):
        if method not in METHODS:
            raise ValueError(f"spec solver.method must be one of {METHODS}, got {method!r}")
    from ..evaluation.linsolve import SOLVERS

    for linear in as_list(out["solver"].get("solver", [])):
        if linear not in SOLVERS:
            raise ValueError(f"spec solver.solver must be one of {SOLVERS}, got {linear!r}")
    _check_strings(out)
    _check_size(out)
    _check_duplicates(out)
    _check_applicable(out)
    return out


def _check_strings(spec: dict) -> None:
    """Every ``tasks`` string parses (``{seed}`` in ``seed=``), γ lies in (0, 1), and every
    q_estimator is known."""
    from ..problems.specs import parse_task_spec
    from ..sampling.estimators import ESTIMATORS

    for tasks in as_list(spec["problem"]["tasks"]):
        try:
            parse_task_spec(tasks)
        except ValueError as error:
            raise ValueError(f"spec problem.tasks: {error}") from None
    for gamma in as_list(spec["problem"]["gamma"]):
        if not 0 < gamma < 1:
            raise ValueError(f"spec problem.gamma must lie in (0, 1), got {gamma!r}")
    for estimator in as_list(spec["solver"].get("q_estimator", [])):
        if estimator not in ESTIMATORS:
            raise ValueError(f"spec solver.q_estimator must be one of {tuple(ESTIMATORS)}, got {estimator!r}")


def n_settings(spec: dict) -> int:
    """The number of settings :func:`expand` would make, from the lists' lengths (a zip counts once)."""
    zipped = as_list(spec.get("zip", []))
    count, zip_counted = 1, False
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if key in zipped:
                if not zip_counted:
                    count *= len(as_list(value))
                    zip_counted = True
            else:
                count *= len(as_list(value))
    return count


def _check_size(spec: dict) -> None:
    """Refuse a sweep of more than :data:`MAX_RUNS` runs, or whose tables would not fit in memory:
    about 2 KiB of bookkeeping a run, and a results row (8 bytes a column, 64 more for a string
    column) for each recorded k (at most 200 a run with ``record = "log"``, every k with "all")."""
    from .._core.validate import check_memory

    settings = n_settings(spec)
    runs = settings * spec["seeds"]
    if runs > MAX_RUNS:
        raise ValueError(f"spec {spec['name']}: {runs:,} runs ({settings:,} settings × {spec['seeds']:,} seeds) "
                         f"are more than a sweep may hold ({MAX_RUNS:,}, ipmd.experiments.sweeps.MAX_RUNS)")
    iterations = max(as_list(spec["solver"]["iterations"]))
    rows = min(iterations, 201) if spec["record"] == "log" else iterations
    keys = [value for section in ("problem", "solver") for value in spec[section].values()]
    strings = 1 + sum(isinstance(as_list(value)[0], str) for value in keys)  # and the run id
    row_bytes = 8 * (len(keys) + 8) + 64 * strings  # the settings, seed, k, objective, error, …
    check_memory(f"spec {spec['name']}: {runs:,} runs of up to {rows:,} recorded rows",
                 runs * (2048 + rows * row_bytes))


def _canonical(key: str, value: Any) -> Any:
    """The value two list entries are compared by: a tasks string by its family and parameters
    (``maze:side=4,tasks=2`` is ``maze:tasks=2,side=4``), anything else as it is."""
    if key == "tasks":
        from ..problems.specs import parse_task_spec

        parsed = parse_task_spec(value)
        return parsed.family, tuple(sorted((name, str(item)) for name, item in parsed.parameters.items()))
    return value


def _check_duplicates(spec: dict) -> None:
    """Refuse a list that holds one value twice (or a zip that pairs the same values twice): each
    would run every setting twice under one label, doubling rows. Refused rather than merged, so
    the spec says what runs and the row counts the reader expects are those written."""
    zipped = as_list(spec.get("zip", []))
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if isinstance(value, list) and key not in zipped:
                seen: dict[Any, Any] = {}
                for item in value:
                    canonical = _canonical(key, item)
                    if canonical in seen:
                        same = "" if seen[canonical] == item else f" (as {seen[canonical]!r})"
                        raise ValueError(f"spec {section}.{key} lists {item!r} twice{same}; each value once")
                    seen[canonical] = item
    if zipped:
        lists = [as_list(spec["problem"].get(key, spec["solver"].get(key))) for key in zipped]
        seen_together: set[tuple[Any, ...]] = set()
        for values in zip(*lists):
            canonical = tuple(_canonical(key, item) for key, item in zip(zipped, values))
            if canonical in seen_together:
                raise ValueError(f"spec zip {zipped}: the values {list(values)} appear twice; each combination once")
            seen_together.add(canonical)


_ORDERED = ("ipmd", "aggregated_ipmd", "actor_critic")  # the methods that draw tasks in an order
_SAMPLED = ("ipmd", "aggregated_ipmd")  # the methods that take a q_estimator


def applies(key: str, setting: dict) -> bool:
    """Whether option ``key`` changes the run of ``setting`` (as :func:`execute` passes it on)."""
    method = setting.get("method", "ipmd")
    estimator = setting.get("q_estimator") if method in _SAMPLED else None
    if key == "order":
        return method in _ORDERED
    if key == "step":
        return method != "adaptive_pmd"
    if key == "tau":  # Theorem 3.6's τ in the theorem step, and the bounded and block orders' τ
        return ((method in _ORDERED and setting.get("order") in ("bounded", "block"))
                or (method not in ("adaptive_pmd", "federated_npg") and setting.get("step") == "theorem"))
    if key == "q_estimator":
        return method in _SAMPLED
    if key == "q_budget":
        return estimator is not None
    if key == "horizon":  # the Monte Carlo rollouts' truncation
        return estimator == "monte_carlo"
    if key == "epsilon":  # the actor-critic's and TD's exploration
        return method == "actor_critic" or estimator == "td"
    if key == "critic_step":
        return method == "actor_critic"
    if key == "mirror":
        return method in ("ipmd", "pmd")
    if key == "c0":
        return method == "adaptive_pmd"
    if key == "graph":
        return method == "federated_npg"
    if key == "certify":
        return method in CERTIFIED
    return True


def _why_not(key: str, setting: dict) -> str:
    method = setting.get("method", "ipmd")
    needs = {"q_budget": "a q_estimator", "horizon": "q_estimator = 'monte_carlo'",
             "epsilon": "method 'actor_critic' or q_estimator = 'td'", "critic_step": "method 'actor_critic'",
             "c0": "method 'adaptive_pmd'", "graph": "method 'federated_npg'", "mirror": "method 'ipmd' or 'pmd'",
             "order": f"a method of {_ORDERED}", "q_estimator": f"a method of {_SAMPLED}",
             "tau": "step 'theorem' or order 'bounded'/'block'", "step": "a method other than 'adaptive_pmd'",
             "certify": f"a method of {CERTIFIED}"}
    context = f"method {method!r}" + (f" with q_estimator {setting['q_estimator']!r}"
                                      if setting.get("q_estimator") and key in ("horizon", "epsilon") else "")
    return f"it has no effect on {context} (it needs {needs.get(key, 'another method')})"


def _check_applicable(spec: dict) -> None:
    """Refuse an option value that has no effect on any setting that holds it (unless it is the
    option's neutral value, :data:`NEUTRAL`): ``horizon`` with no Monte Carlo ``q_estimator``,
    ``q_estimator`` with ``pmd``, ``graph`` without ``federated_npg``, … would be ignored and
    still label the rows. A value that acts on some settings may ride along on the others
    (``epsilon`` for the actor-critic of a sweep that also runs PMD), but two settings that
    differ only in options with no effect on them are refused: the same run twice."""
    section_of = {key: section for section in ("problem", "solver") for key in spec[section]}
    effective: dict[Any, Any] = {}
    acts: dict[Any, Any] = {}  # acts: (key, value) → whether it acted anywhere, and a setting holding it
    for setting in expand(spec):
        for key, value in setting.items():
            if value in NEUTRAL.get(key, ()):
                continue
            name = (key, _canonical(key, value))
            acted, first = acts.get(name, (False, setting))
            acts[name] = (acted or applies(key, setting), first)
        if applies("q_estimator", setting) and setting.get("q_estimator"):
            if "q_budget" not in setting:
                raise ValueError(f"spec solver.q_estimator = {setting['q_estimator']!r} needs solver.q_budget, the "
                                 f"transitions each Q estimate may sample")
            if setting.get("mirror", "exact") != "exact":
                raise ValueError(f"spec solver.mirror = {setting['mirror']!r} does not apply with a q_estimator "
                                 f"(mirror 'exact' only)")
        kept = tuple((key, _canonical(key, value)) for key, value in setting.items() if applies(key, setting))
        if kept in effective:
            other = effective[kept]
            differ = [f"{section_of[key]}.{key}" for key in setting if setting[key] != other[key]]
            raise ValueError(f"spec: two settings are the same run ({', '.join(differ)} differ but have no effect on "
                             f"method {setting['method']!r}; zip the lists to pair them): {other} and {setting}")
        effective[kept] = setting
    for (key, _), (acted, setting) in acts.items():
        if not acted:
            raise ValueError(f"spec {section_of[key]}.{key} = {setting[key]!r} does not apply: "
                             f"{_why_not(key, setting)}")


def as_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


def _checked(section: str, key: str, value: Any) -> Any:
    name = f"{section}.{key}" if section else key
    if key not in SPEC_KEYS[section]:
        raise ValueError(f"unknown spec key {name!r}; expected one of {sorted(SPEC_KEYS[section])}")
    kind = SPEC_KEYS[section][key]
    if isinstance(value, tuple):
        value = list(value)
    values = value if isinstance(value, list) else [value]
    if kind is bool and isinstance(value, list):  # certify: one value for the whole sweep
        raise ValueError(f"spec {name} must be one bool (true or false), not a list: it is not swept")
    if isinstance(value, list) and (not value or key in ("name", "seeds", "master_seed", "record")):
        raise ValueError(f"spec {name} cannot be an {'empty ' if not value else ''}list")
    plain = []
    for item in values:  # numpy scalars as Python's (a spec goes into JSON and the run ids)
        if isinstance(item, (np.integer, np.floating, np.str_, np.bool_)):
            item = item.item()
        ok = isinstance(item, bool) if kind is bool else isinstance(item, kind) and not isinstance(item, bool)
        if kind is float and isinstance(item, int) and not isinstance(item, bool):
            ok = True
        if not ok:
            plural = " or a list of them" if section and kind is not bool else ""
            raise TypeError(f"spec {name} must be {kind.__name__}{plural}, got {item!r}")
        if kind is float:
            try:
                item = float(item)
            except OverflowError:
                item = float("inf")
            if not np.isfinite(item):
                raise ValueError(f"spec {name} must be finite, got {item!r}")
        plain.append(item)
    return plain if isinstance(value, list) else plain[0]


def expand(spec: dict) -> list[dict]:
    """The settings: the Cartesian product of every swept (list) value, in spec order; the keys
    named in ``zip`` vary together (their lists are paired element by element), as one factor
    placed where the first of them stands."""
    zipped = as_list(spec.get("zip", []))
    factors = []  # each a list of {key: value} choices
    for section in ("problem", "solver"):
        for key, value in spec[section].items():
            if key not in zipped:
                factors.append([{key: choice} for choice in as_list(value)])
            elif key == next(k for k in zipped if k in spec["problem"] or k in spec["solver"]):
                lists = [spec["problem"].get(k, spec["solver"].get(k)) for k in zipped]
                factors.append([dict(zip(zipped, values)) for values in zip(*lists)])
    settings = []
    for combination in itertools.product(*factors):
        setting = {}
        for part in combination:
            setting.update(part)
        order = [key for section in ("problem", "solver") for key in spec[section]]
        settings.append({key: setting[key] for key in order})
    return settings


def replicate_seed(master_seed: int, replicate: int) -> int:
    """The integer seed of replicate j: ``SeedSequence(master_seed)`` spawned at j."""
    sequence = np.random.SeedSequence(master_seed, spawn_key=(replicate,))
    return int(sequence.generate_state(1, np.uint64)[0])
