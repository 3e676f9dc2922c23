"""Issue 22, the file and input surfaces: ``Run.load`` on corrupt files, the permissions of atomic
writes, sizes refused before allocating, and seeds, flags and steps checked by name.

Every case asserts the package's standard: a ``ValueError``/``TypeError`` whose message names
the argument (or the file and the field), or the correct result, held to an independent
computation (the definition, a second method or a measurement), never to the code under test.
"""

import contextlib
import json
import os
import re
import struct
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

import ipmd
from ipmd import Run, generators, gridworld, sampling, steps
from ipmd._core.io import atomic_write_text
from ipmd.problems.specs import SpecError, parse_tasks
from ipmd.schedules.orders import task_sequence
from ipmd.solvers import adaptive_pmd, baselines, federated_npg


def two_tasks():
    """One state, two actions: task 0 pays 1 for action 0, task 1 pays 0.5 for action 1."""
    return ipmd.MultiTaskMDP(np.ones((1, 2, 1)), [[[1.0, 0.0]], [[0.0, 0.5]]], gamma=0.5, rho=[1.0])


def chain():
    """Three states in a cycle, two actions (stay or move on), two tasks paying in different states."""
    P = np.zeros((3, 2, 3))
    for s in range(3):
        P[s, 0, s] = 1.0
        P[s, 1, (s + 1) % 3] = 1.0
    R = np.zeros((2, 3, 2))
    R[0, 2, :] = 1.0
    R[1, 1, :] = 0.5
    return ipmd.MultiTaskMDP(P, R, gamma=0.8, rho=np.full(3, 1 / 3))


# ---------------------------------------------------------------------------------------------
# Run.load: every corruption is a ValueError naming the file (and the field), or loads the run.

def sampled_run():
    """A run with every optional field but ``recorded``: policies, log-policy, samples, q_errors."""
    return ipmd.ipmd(chain(), 6, 1.0, order="random", seed=4, keep_policies=True, q_estimator="monte_carlo",
                     q_budget=600)


def recorded_run():
    """An actor-critic run: ``recorded`` (J = 4 of K = 40 updates) and ``samples``."""
    return ipmd.actor_critic(chain(), 40, 0.5, seed=2, record_every=12)


ARRAY_FIELDS = ("objective", "tasks", "steps", "q_evaluations", "policy", "log_policy", "policies", "samples",
                "recorded", "q_errors")


def assert_same_run(a: Run, b: Run):
    assert (a.method, a.objective0, a.tau, a.wall_time, a.settings) == (b.method, b.objective0, b.tau,
                                                                         b.wall_time, b.settings)
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """The bytes of a sampled run's file and of an actor-critic run's file, and the runs."""
    folder = tmp_path_factory.mktemp("saved")
    runs = {"sampled": sampled_run(), "recorded": recorded_run()}
    return {name: (run, run.save(folder / name).read_bytes()) for name, run in runs.items()}


def fields_of(path: Path) -> dict:
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def rewrite(path: Path, **changes):
    """Rewrite the run file at ``path`` with fields replaced (None deletes one)."""
    fields = fields_of(path)
    for name, value in changes.items():
        if value is None:
            del fields[name]
        else:
            fields[name] = value
    with open(path, "wb") as stream:
        np.savez(stream, **fields)


def with_meta(path: Path, change):
    """Rewrite the JSON of the ``meta`` field with ``change(meta)`` (which edits it in place)."""
    meta = json.loads(str(fields_of(path)["meta"]))
    change(meta)
    rewrite(path, meta=np.array(json.dumps(meta)))


def field(name, transform):
    """A corruption that replaces one array field by ``transform(array)``."""
    return lambda path: rewrite(path, **{name: transform(fields_of(path)[name])})


def nan_at_end(array):
    array = array.astype(np.float64)
    array.flat[-1] = np.nan
    return array


def flip_member(name):
    """Invert a byte in the middle of field ``name``'s compressed data."""
    def corrupt(path: Path):
        data = bytearray(path.read_bytes())
        info = zipfile.ZipFile(path).getinfo(f"{name}.npy")
        name_length, extra_length = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
        start = info.header_offset + 30 + name_length + extra_length
        data[start + info.compress_size // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    return corrupt


def truncate(fraction=None, keep=None):
    def corrupt(path: Path):
        data = path.read_bytes()
        path.write_bytes(data[: keep if keep is not None else int(len(data) * fraction)])
    return corrupt


def append_member(path: Path, name: str):
    """Add a member ``name`` to the archive (zip allows a name twice, with a warning)."""
    with contextlib.ExitStack() as stack:
        if name.endswith(".npy"):
            stack.enter_context(pytest.warns(UserWarning, match="Duplicate name"))
        with zipfile.ZipFile(path, "a") as archive:
            archive.writestr(name, b"anything")


def huge_header(path: Path):
    """``objective.npy`` whose header declares 10¹² floats over 3 of them."""
    fields = fields_of(path)
    with zipfile.ZipFile(path, "w") as archive:
        for name, value in fields.items():
            with archive.open(f"{name}.npy", "w") as stream:
                if name == "objective":
                    np.lib.format.write_array_header_1_0(
                        stream, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)})
                    stream.write(np.zeros(3).tobytes())
                else:
                    np.lib.format.write_array(stream, value)


CORRUPTIONS = [
    # the archive itself
    ("empty", truncate(keep=0), None),
    ("truncated to 1 byte", truncate(keep=1), None),
    ("truncated to 30 bytes", truncate(keep=30), None),
    ("truncated at 10%", truncate(0.1), None),
    ("truncated at 50%", truncate(0.5), None),
    ("truncated at 90%", truncate(0.9), None),
    ("last byte cut", truncate(keep=-1), None),
    ("not a zip", lambda path: path.write_text("objective,tasks\n1,0\n"), None),
    # bytes flipped inside one field's data: the CRC or the inflate names the field
    ("flipped in objective", flip_member("objective"), "field 'objective'"),
    ("flipped in tasks", flip_member("tasks"), "field 'tasks'"),
    ("flipped in policy", flip_member("policy"), "field 'policy'"),
    ("flipped in meta", flip_member("meta"), "field 'meta'"),
    # missing, extra and repeated fields
    *[(f"no {name}", lambda path, name=name: rewrite(path, **{name: None}), f"field '{name}' is missing")
      for name in ("meta", "objective", "tasks", "steps", "q_evaluations", "policy")],
    ("an extra field", lambda path: rewrite(path, bonus=np.zeros(3)), "unknown field 'bonus.npy'"),
    ("a member that is not .npy", lambda path: append_member(path, "notes.txt"), "unknown field 'notes.txt'"),
    ("a field twice", lambda path: append_member(path, "tasks.npy"), "field 'tasks' appears twice"),
    ("a header larger than its data", huge_header, "field 'objective' declares shape (1000000000000,)"),
    # NaN and inf where the solvers guarantee finite values
    ("NaN objective", field("objective", nan_at_end), "field 'objective' holds NaN"),
    ("inf step", field("steps", lambda x: np.full_like(x, np.inf)), "field 'steps' holds NaN or inf"),
    ("NaN policy", field("policy", nan_at_end), "field 'policy' holds NaN"),
    ("NaN log-policy", field("log_policy", nan_at_end), "field 'log_policy' holds NaN"),
    ("NaN policies", field("policies", nan_at_end), "field 'policies' holds NaN"),
    ("NaN q_errors", field("q_errors", nan_at_end), "field 'q_errors' holds NaN"),
    # lengths and shapes that disagree with K and the policy's shape
    ("objective one short", field("objective", lambda x: x[:-1]), "field 'objective' has shape (5,), expected (6,)"),
    ("steps one long", field("steps", lambda x: np.append(x, 1.0)), "field 'steps' has shape (7,), expected (6,)"),
    ("q_evaluations short", field("q_evaluations", lambda x: x[:2]), "field 'q_evaluations' has shape (2,)"),
    ("samples long", field("samples", lambda x: np.append(x, x[-1])), "field 'samples' has shape (7,)"),
    ("q_errors short", field("q_errors", lambda x: x[:-1]), "field 'q_errors' has shape (5,)"),
    ("log-policy of another shape", field("log_policy", lambda x: x[:2]), "field 'log_policy' has shape (2, 2)"),
    ("policies one short", field("policies", lambda x: x[:-1]), "field 'policies' has shape (6, 3, 2)"),
    ("no tasks at all", lambda path: rewrite(path, tasks=np.zeros(0, dtype=np.int64)), "field 'tasks' is empty"),
    ("policy flattened", field("policy", np.ravel), "field 'policy' must have 2 dimensions"),
    # dtypes and values
    ("float tasks", field("tasks", lambda x: x.astype(np.float64)), "field 'tasks' must hold integers"),
    ("integer objective", field("objective", lambda x: x.astype(np.int64)), "field 'objective' must hold floats"),
    ("string steps", field("steps", lambda x: x.astype(str)), "field 'steps' must hold floats"),
    ("object objective", lambda path: rewrite(path, objective=np.array([1.0, None] * 3, dtype=object)),
     "field 'objective' has dtype object"),
    ("a negative step", field("steps", lambda x: -x), "field 'steps' must hold positive steps"),
    ("a policy off the simplex", field("policy", lambda x: 2 * x), "field 'policy' must hold rows on the"),
    ("a task below -1", field("tasks", lambda x: x - 5), "field 'tasks' must hold task indices >= -1"),
    ("samples decreasing", field("samples", lambda x: x[::-1].copy()), "field 'samples' must hold counts >= 0"),
    # the meta field: tag, keys and scalars
    ("another format", lambda path: with_meta(path, lambda m: m.update(format="ipmd.Run/2")),
     "format 'ipmd.Run/2', expected 'ipmd.Run/1'"),
    ("no format", lambda path: with_meta(path, lambda m: m.pop("format")), "format None"),
    ("meta not JSON", lambda path: rewrite(path, meta=np.array("{not json")), "field 'meta' is not valid JSON"),
    ("meta a list", lambda path: rewrite(path, meta=np.array("[1, 2]")), "field 'meta' must hold a JSON object"),
    ("meta an array", lambda path: rewrite(path, meta=np.zeros(2)), "field 'meta' must be a JSON string"),
    ("no tau", lambda path: with_meta(path, lambda m: m.pop("tau")), "meta field 'tau' is missing"),
    ("an extra meta key", lambda path: with_meta(path, lambda m: m.update(colour="red")),
     "unknown meta field 'colour'"),
    ("NaN objective0", lambda path: with_meta(path, lambda m: m.update(objective0=float("nan"))),
     "meta field 'objective0' must be finite"),
    ("huge objective0", lambda path: with_meta(path, lambda m: m.update(objective0=10**400)),
     "meta field 'objective0' must be finite"),
    ("negative wall time", lambda path: with_meta(path, lambda m: m.update(wall_time=-1.0)),
     "meta field 'wall_time' must be finite and >= 0"),
    ("tau as a string", lambda path: with_meta(path, lambda m: m.update(tau="3")), "meta field 'tau' must be int"),
    ("tau a bool", lambda path: with_meta(path, lambda m: m.update(tau=True)), "meta field 'tau' must be int"),
    ("tau 0", lambda path: with_meta(path, lambda m: m.update(tau=0)), "meta field 'tau' must lie in [1, K + 1]"),
    ("an empty method", lambda path: with_meta(path, lambda m: m.update(method="")), "meta field 'method' is empty"),
    ("settings a list", lambda path: with_meta(path, lambda m: m.update(settings=[1])),
     "meta field 'settings' must be dict"),
]


@pytest.mark.parametrize("corrupt, fragment", [case[1:] for case in CORRUPTIONS], ids=[case[0] for case in CORRUPTIONS])
def test_load_names_the_file_and_the_field_of_a_corrupt_run(tmp_path, saved, corrupt, fragment):
    path = tmp_path / "run.npz"
    path.write_bytes(saved["sampled"][1])
    corrupt(path)
    with pytest.raises(ValueError) as caught:
        Run.load(path)
    message = str(caught.value)
    assert f"path {str(path)!r} is not a run written by Run.save" in message
    if fragment is not None:
        assert fragment in message


RECORDED_CORRUPTIONS = [
    ("recorded not ending at K", field("recorded", lambda x: x[:-1]), "field 'recorded' must increase from >= 1 to"),
    ("recorded decreasing", field("recorded", lambda x: np.array([40, 30, 20, 40])), "field 'recorded' must increase"),
    ("objective not one per record", field("objective", lambda x: np.zeros(40)),
     "field 'objective' has shape (40,), expected (4,)"),
    ("steps one per record", field("steps", lambda x: x[:4]), "field 'steps' has shape (4,), expected (40,)"),
    ("float records", field("recorded", lambda x: x.astype(np.float64)), "field 'recorded' must hold integers"),
]


@pytest.mark.parametrize("corrupt, fragment", [case[1:] for case in RECORDED_CORRUPTIONS],
                         ids=[case[0] for case in RECORDED_CORRUPTIONS])
def test_load_holds_the_recorded_updates_to_k(tmp_path, saved, corrupt, fragment):
    path = tmp_path / "run.npz"
    path.write_bytes(saved["recorded"][1])
    corrupt(path)
    with pytest.raises(ValueError, match=re.escape(fragment)):
        Run.load(path)


def test_load_names_a_missing_file_and_a_directory(tmp_path):
    for path, fragment in ((tmp_path / "missing.npz", "no such file"), (tmp_path, "it is a directory")):
        with pytest.raises(ValueError, match=re.escape(f"path {str(path)!r} is not a run written by Run.save: "
                                                       f"{fragment}")):
            Run.load(path)


def member_data(path: Path) -> list[range]:
    """The byte ranges of the archive's members' compressed data (after each local header)."""
    data = path.read_bytes()
    ranges = []
    for info in zipfile.ZipFile(path).infolist():
        name_length, extra_length = struct.unpack("<HH", data[info.header_offset + 26:info.header_offset + 30])
        start = info.header_offset + 30 + name_length + extra_length
        ranges.append(range(start, start + info.compress_size))
    return ranges


def test_every_flipped_byte_gives_an_error_or_the_run_itself(tmp_path, saved):
    """A byte inverted anywhere (97 places spread over the file) is refused with the file named,
    or falls where zip keeps nothing that is read back (a timestamp, a version, the local copy of
    a size) and the run loads unchanged; inside a field's data it is always refused (its CRC)."""
    run, data = saved["sampled"]
    path = tmp_path / "run.npz"
    path.write_bytes(data)
    inside = member_data(path)
    outcomes = set()
    for position in np.linspace(0, len(data) - 1, 97).astype(int):
        flipped = bytearray(data)
        flipped[position] ^= 0xFF
        path.write_bytes(bytes(flipped))
        try:
            loaded = Run.load(path)
        except ValueError as error:
            assert f"path {str(path)!r} is not a run written by Run.save" in str(error), position
            outcomes.add("refused")
        else:
            assert not any(position in part for part in inside), f"byte {position} of a field's data was not noticed"
            assert_same_run(loaded, run)
            repr(loaded)
            outcomes.add("loaded")
    assert outcomes == {"refused", "loaded"}


@pytest.mark.parametrize("make", [
    lambda: sampled_run(),
    lambda: recorded_run(),
    lambda: ipmd.ipmd(two_tasks(), 5, steps.theorem(2), order="bounded", tau=3, seed=0),
    lambda: ipmd.pmd(two_tasks(), 3, 1.0, mirror="slsqp"),  # no log-policy
    lambda: ipmd.aggregated_ipmd(chain(), 6, 1.0, q_estimator="td", q_budget=500, seed=1, initial_pass=True),
    lambda: adaptive_pmd(chain(), 5),
    lambda: federated_npg(chain(), 4, 0.5),
], ids=["sampled", "actor-critic", "bounded", "pmd-slsqp", "aggregated-td", "adaptive-pmd", "federated-npg"])
def test_what_every_solver_saves_loads_back_field_for_field(tmp_path, make):
    run = make()
    loaded = Run.load(run.save(tmp_path / "run"))
    assert_same_run(loaded, run)
    assert repr(loaded) == repr(run)


# ---------------------------------------------------------------------------------------------
# Permissions: a new file gets 0666 & ~umask (as open() gives), a replaced file keeps its mode.

@pytest.fixture
def umask():
    """Set the process umask for a test, and restore it after."""
    previous = os.umask(0o022)
    yield os.umask
    os.umask(previous)


def write_with_run_save(path: Path) -> list[Path]:
    ipmd.ipmd(two_tasks(), 2, 1.0).save(path.with_suffix(".npz"))
    return [path.with_suffix(".npz")]


def write_with_save_table(path: Path) -> list[Path]:
    import pandas as pd

    from ipmd.experiments import outputs

    before = os.environ.get("IPMD_FIGURES_DIR")  # restored after, whatever it was (issue 29: no test leaks state)
    os.environ["IPMD_FIGURES_DIR"] = str(path.parent)
    try:
        outputs.save_table(pd.DataFrame({"k": [0, 1]}), path.stem)
    finally:
        if before is None:
            del os.environ["IPMD_FIGURES_DIR"]
        else:
            os.environ["IPMD_FIGURES_DIR"] = before
    return [path.with_suffix(".csv"), path.with_name(f"{path.stem}.settings.json")]


def write_with_cli(path: Path) -> list[Path]:
    from ipmd.cli import main

    assert main(["run", "--tasks", "thesis:n=2", "--iterations", "3", "--out", str(path.with_suffix(".csv"))]) == 0
    return [path.with_suffix(".csv")]


def write_with_atomic_write_text(path: Path) -> list[Path]:
    atomic_write_text(path.with_suffix(".txt"), "hello\n")
    return [path.with_suffix(".txt")]


WRITERS = {"Run.save": write_with_run_save, "save_table": write_with_save_table, "ipmd run --out": write_with_cli,
           "atomic_write_text": write_with_atomic_write_text}


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077, 0o000], ids=lambda mask: f"umask-{mask:03o}")
@pytest.mark.parametrize("writer", list(WRITERS))
def test_a_new_file_honours_the_umask(tmp_path, umask, capsys, writer, mask):
    umask(mask)
    for path in WRITERS[writer](tmp_path / "out"):
        assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~mask), path.name
    assert not [name for name in os.listdir(tmp_path) if ".tmp" in name]  # no temporary left


@pytest.mark.parametrize("mode", [0o664, 0o640, 0o604], ids=lambda mode: f"mode-{mode:03o}")
@pytest.mark.parametrize("writer", list(WRITERS))
def test_a_replaced_file_keeps_its_mode(tmp_path, umask, capsys, writer, mode):
    umask(0o022)
    paths = WRITERS[writer](tmp_path / "out")
    for path in paths:
        path.chmod(mode)
    umask(0o077)  # the umask applies to new files only
    WRITERS[writer](tmp_path / "out")
    for path in paths:
        assert oct(path.stat().st_mode & 0o777) == oct(mode), path.name


def test_a_umask_that_denies_the_owner_still_writes(tmp_path, umask):
    """With umask 0277 open() makes a read-only file but writes it; so does the atomic write."""
    umask(0o277)
    atomic_write_text(tmp_path / "a.txt", "written\n")
    assert (tmp_path / "a.txt").read_text() == "written\n"
    assert oct((tmp_path / "a.txt").stat().st_mode & 0o777) == oct(0o400)


# ---------------------------------------------------------------------------------------------
# Sizes refused before allocating, with an estimate that is honest about the peak.

@pytest.mark.parametrize("build, fragment", [
    (lambda: gridworld.random_mazes(5, 10**9, seed=0), "random_mazes(side=5, n_tasks=1000000000) would need"),
    (lambda: generators.garnet(10, 4, 2, 10**10, seed=0),
     "garnet(n_states=10, n_actions=4, branching=2, n_tasks=10000000000) would need"),
    (lambda: generators.garnet(10**10, 4, 5, 1, seed=0),
     "garnet(n_states=10000000000, n_actions=4, branching=5, n_tasks=1) would need"),
    (lambda: baselines.mixing_matrix(10**6), f"mixing_matrix(1000000), a dense 1000000×1000000 matrix would need "
                                             f"{8 * 10**12 / 2**40:.3g} TiB"),
    (lambda: federated_npg(ipmd.MultiTaskMDP(np.ones((1, 1, 1)), np.zeros((10**6, 1, 1)), 0.5, [1.0]), 1, 1.0),
     "a dense 1000000×1000000 matrix would need"),
], ids=["maze-tasks", "garnet-tasks", "garnet-states", "mixing-matrix", "federated-npg-agents"])
def test_a_problem_too_large_for_memory_is_refused_with_the_estimate(build, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment) + r".*more than this machine's"):
        build()


UNITS = {"B": 1, "KiB": 2**10, "MiB": 2**20, "GiB": 2**30}


@pytest.mark.parametrize("build", [
    lambda: gridworld.random_mazes(30, 40, seed=0),
    lambda: gridworld.random_mazes(60, 1, seed=0, slip=0.1),
    lambda: generators.garnet(300, 4, 10, 5, seed=0),
    lambda: generators.garnet(100, 4, 3, 80, seed=0),
    lambda: baselines.mixing_matrix(600),
], ids=["maze-many-tasks", "maze-slip", "garnet-branching", "garnet-many-tasks", "mixing-matrix"])
def test_the_estimate_covers_the_peak_measured(monkeypatch, build):
    """The estimate is at least the peak numpy allocates while building (tracemalloc), and within
    twice it: refused early means refused for a reason."""
    tracemalloc.start()
    build()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    monkeypatch.setenv("IPMD_MEMORY_LIMIT", "1")
    with pytest.raises(ValueError, match="would need") as caught:
        build()
    number, unit = re.search(r"would need ([\d.]+) (B|KiB|MiB|GiB)", str(caught.value)).groups()
    estimate = float(number) * UNITS[unit]
    assert peak <= estimate * 1.005 <= 2 * peak * 1.005, (peak, estimate)


# ---------------------------------------------------------------------------------------------
# Small defects: flags, seeds, steps and tables checked by name, or a correct result.

def simulator_reset(seed):
    return sampling.Simulator(chain(), 0).reset(seed=seed)


SEEDED = {
    "ipmd": lambda seed: ipmd.ipmd(two_tasks(), 3, 1.0, order="random", seed=seed),
    "aggregated_ipmd": lambda seed: ipmd.aggregated_ipmd(two_tasks(), 3, 1.0, order="random", seed=seed),
    "actor_critic": lambda seed: ipmd.actor_critic(chain(), 5, 0.5, seed=seed),
    "random_mazes": lambda seed: gridworld.random_mazes(3, 1, seed=seed),
    "garnet": lambda seed: generators.garnet(4, 2, 2, 1, seed=seed),
    "Simulator": lambda seed: sampling.Simulator(chain(), 0, seed=seed),
    "Simulator.reset": simulator_reset,
    "monte_carlo_q": lambda seed: sampling.monte_carlo_q(chain(), np.full((3, 2), 0.5), 0, 600, seed=seed),
    "td_q": lambda seed: sampling.td_q(chain(), np.full((3, 2), 0.5), 0, 100, seed=seed),
}


@pytest.mark.parametrize("name", list(SEEDED))
def test_a_negative_seed_is_refused_by_name(name):
    with pytest.raises(ValueError, match=re.escape("seed must be a non-negative integer, got -1")):
        SEEDED[name](-1)


@pytest.mark.parametrize("seed", [True, 1.5, "3", [1, 2]], ids=["bool", "float", "str", "list"])
@pytest.mark.parametrize("name", ["ipmd", "random_mazes", "td_q"])
def test_a_seed_that_is_not_an_integer_is_refused_by_name(name, seed):
    with pytest.raises(TypeError, match="seed must be a non-negative integer, a numpy.random.Generator or None"):
        SEEDED[name](seed)


def test_numpy_integer_seeds_and_generators_are_seeds():
    runs = [ipmd.ipmd(two_tasks(), 20, 1.0, order="random", seed=seed) for seed in (7, np.int64(7), np.uint32(7))]
    for run in runs[1:]:
        np.testing.assert_array_equal(run.tasks, runs[0].tasks)
    # a Generator is the stream itself: the same draws as the integer seed builds
    np.testing.assert_array_equal(
        ipmd.ipmd(two_tasks(), 20, 1.0, order="random", seed=np.random.default_rng(7)).tasks, runs[0].tasks)
    assert len(set(runs[0].tasks.tolist())) == 2  # the order is random, not constant


@pytest.mark.parametrize("call, error, fragment", [
    (lambda: gridworld.random_mazes(3, 1, seed=0, continuing="False"), TypeError,
     "continuing must be a bool, got 'False'"),
    (lambda: gridworld.random_mazes(3, 1, seed=0, continuing=1), TypeError, "continuing must be a bool, got 1"),
    (lambda: gridworld.thesis_tasks(continuing="False"), TypeError, "continuing must be a bool, got 'False'"),
    (lambda: parse_tasks("maze:side=3,tasks=1,continuing=2", 0.9), SpecError, "continuing must be 0 or 1, got '2'"),
    (lambda: parse_tasks("maze:side=3,tasks=1,continuing=yes", 0.9), SpecError, "continuing must be int"),
    (lambda: gridworld.random_mazes(3, 1, seed=0, rho=np.ones(9) / 9), ValueError, "rho must be 'start' or 'uniform'"),
    (lambda: federated_npg(two_tasks(), 20, 1e308), ValueError, "step 1e+308 is too large for federated_npg"),
    (lambda: federated_npg(chain(), 10**6, 1e295), ValueError, "is too large for federated_npg"),
    (lambda: federated_npg(two_tasks(), 5, 1.0, graph=np.eye(2)), TypeError, "graph must be one of"),
    (lambda: baselines.mixing_matrix(3, graph=np.eye(3)), TypeError, "graph must be one of ('ring', 'complete')"),
    (lambda: baselines.mixing_matrix(3, graph="star"), ValueError, "graph must be one of ('ring', 'complete')"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=np.nan), ValueError, "q0 must have shape (1, 2)"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=[[np.nan, 0.0]]), ValueError, "q0 must be finite"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=[[1e308, -1e308]]), ValueError,
     "q0 must be at most 1e300 in magnitude"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=[["1", "2"]]), TypeError,
     "q0 must be an array of real numbers"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=[[True, False]]), TypeError,
     "q0 must be an array of real numbers, got dtype bool"),
    (lambda: sampling.td_q(two_tasks(), [[0.5, 0.5]], 0, 100, q0=[[1j, 0]]), TypeError,
     "q0 must be an array of real numbers, got dtype complex"),
    (lambda: task_sequence("random", 2, 5, 0), TypeError, "rng must be a numpy.random.Generator, got int"),
    (lambda: task_sequence("cyclic", 0, 5, np.random.default_rng(0)), ValueError, "n_tasks must be >= 1"),
], ids=["continuing-str", "continuing-int", "thesis-continuing-str", "spec-continuing-2", "spec-continuing-yes",
        "rho-array", "federated-step-1e308", "federated-step-times-rounds", "federated-graph-array",
        "mixing-graph-array", "mixing-graph-name", "q0-nan-scalar", "q0-nan", "q0-overflows", "q0-strings", "q0-bools",
        "q0-complex",
        "order-rng-int", "order-no-tasks"])
def test_a_bad_argument_is_refused_by_name(call, error, fragment):
    with pytest.raises(error, match=re.escape(fragment)):
        call()


@pytest.mark.parametrize("flag, goal_goes_to", [(1, 0), (0, 8)])
def test_the_spec_strings_continuing_flag_still_builds_the_maze(flag, goal_goes_to):
    """``continuing=1`` sends the goal (state 8 of a 3×3 grid) back to the start (state 0) under
    every action; ``continuing=0`` keeps it absorbing: read from P, by the definition."""
    mdp = parse_tasks(f"maze:side=3,tasks=1,continuing={flag},seed=0", 0.9)
    rows = mdp.P.toarray()[8 * 4:9 * 4]
    np.testing.assert_array_equal(rows, np.eye(9)[[goal_goes_to] * 4])
    python = gridworld.random_mazes(3, 1, continuing=bool(flag), gamma=0.9, seed=0)
    np.testing.assert_array_equal(python.P.toarray(), mdp.P.toarray())


def test_a_very_large_federated_step_gives_finite_values_and_pmds():
    """α = 10²⁸⁰ is allowed (α·N·q_max·(2K + 1) < 10³⁰⁰): the objectives are finite and none is
    above f*, and on the complete graph they are centralised PMD's with the same constant step
    (a second method: one policy, the summed Q)."""
    mdp = chain()
    optimum = ipmd.optimal_objective(mdp)
    for graph in ("ring", "complete"):
        run = federated_npg(mdp, 6, 1e280, graph=graph)
        assert np.all(np.isfinite(run.objective)) and np.all(run.objective <= optimum + 1e-9), graph
    np.testing.assert_allclose(run.objective, ipmd.pmd(mdp, 6, 1e280).objective, rtol=0, atol=1e-9)
    assert federated_npg(mdp, 1, 1e295).objective.shape == (1,)  # K = 1: 3·10²⁹⁶ is within the bound
