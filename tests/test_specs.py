"""The one parser of problem and step strings (ipmd.problems.specs), shared by the command line,
the sweeps and the notebooks."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ipmd
from ipmd import generators, gridworld, steps
from ipmd.problems.specs import SEED_PLACEHOLDER, SpecError, TaskSpec, parse_step, parse_task_spec, parse_tasks


@pytest.mark.parametrize("text, family, parameters", [
    ("thesis", "thesis", {}),
    ("thesis-continuing:n=2", "thesis-continuing", {"n": 2}),
    ("union", "union", {}),
    ("maze:side=8,tasks=3,seed=4,density=0.1,rho=uniform", "maze",
     {"side": 8, "tasks": 3, "seed": 4, "density": 0.1, "rho": "uniform"}),
    ("garnet:states=50,actions=3,branching=4,tasks=2", "garnet",
     {"states": 50, "actions": 3, "branching": 4, "tasks": 2}),
    ("maze:side=8,tasks=3,seed={seed}", "maze", {"side": 8, "tasks": 3, "seed": SEED_PLACEHOLDER}),
])
def test_a_string_parses_to_its_family_and_typed_parameters(text, family, parameters):
    spec = parse_task_spec(text)
    assert spec == TaskSpec(family, parameters)
    assert str(spec) == text


def test_a_parsed_string_builds_what_the_generators_build():
    np.testing.assert_array_equal(parse_tasks("maze:side=6,tasks=2,seed=3", 0.9).R,
                                  gridworld.random_mazes(6, 2, seed=3, gamma=0.9).R)
    built = parse_tasks("garnet:states=30,actions=3,branching=2,tasks=2,seed=5", 0.8)
    expected = generators.garnet(30, 3, branching=2, n_tasks=2, seed=5, gamma=0.8)
    np.testing.assert_array_equal(built.R, expected.R)
    assert (built.P != expected.P).nnz == 0
    assert parse_tasks("thesis:n=3", 0.99).n_tasks == 3
    assert ipmd.objective(parse_tasks("thesis", 0.99), ipmd.uniform_policy(gridworld.thesis_tasks(0.99))) == \
        ipmd.objective(gridworld.thesis_tasks(0.99), ipmd.uniform_policy(gridworld.thesis_tasks(0.99)))


@pytest.mark.parametrize("text, message", [
    ("mars", "tasks must be one of thesis"),
    ("maze:side=5,tasks=2,side=6", "tasks maze: side is given twice"),
    ("maze:side=5", "tasks maze needs side= and tasks="),
    ("maze:side=5,tasks=2,colour=3", "expected KEY=VALUE with KEY in side, tasks"),
    ("maze:side=x,tasks=2", "tasks maze: side must be int, got 'x'"),
    ("garnet:states=10", "tasks garnet needs states=, actions=, branching= and tasks="),
    ("thesis:n=7", "tasks thesis:n=N needs N in 1..6"),
    ("thesis:n=", "tasks thesis:n=N needs N in 1..6"),
])
def test_a_bad_string_is_a_value_error_that_says_what_was_expected(text, message):
    with pytest.raises(SpecError, match=message) as error:
        parse_task_spec(text)
    assert isinstance(error.value, ValueError)


def test_an_unsubstituted_seed_is_refused_when_building():
    with pytest.raises(SpecError, match=r"substitute the seed for \{seed\}"):
        parse_tasks("maze:side=5,tasks=2,seed={seed}", 0.9)


def test_non_strings_are_type_errors():
    with pytest.raises(TypeError, match="tasks must be a str"):
        parse_task_spec(3)
    with pytest.raises(TypeError, match="step must be a str"):
        parse_step(0.5, 2)


@pytest.mark.parametrize("text, expected", [
    ("theorem", steps.theorem(6)),
    ("thesis", steps.thesis_code(6)),
    ("thesis:1", steps.thesis_code(1)),
    ("constant:0.5", steps.constant(0.5)),
    ("geometric:1,0.9", steps.geometric(1.0, 0.9)),
])
def test_step_strings_name_the_schedules(text, expected):
    k = np.arange(50)
    np.testing.assert_array_equal(parse_step(text, 6)(k), expected(k))


def test_theorem_takes_tau_when_given():
    np.testing.assert_array_equal(parse_step("theorem", 6, tau=12)(np.arange(9)), steps.theorem(12)(np.arange(9)))


@pytest.mark.parametrize("text, message", [("bogus", "step must be theorem, thesis"),
                                           ("constant:-1", "step constant:-1: alpha must be finite and > 0"),
                                           ("geometric:1", "step must be theorem")])
def test_bad_step_strings(text, message):
    with pytest.raises(SpecError, match=message):
        parse_step(text, 6)


@given(side=st.integers(2, 10**6), tasks=st.integers(1, 99), seed=st.integers(0, 2**63))
def test_maze_strings_round_trip(side, tasks, seed):
    text = f"maze:side={side},tasks={tasks},seed={seed}"
    assert str(parse_task_spec(text)) == text
    assert parse_task_spec(text).parameters == {"side": side, "tasks": tasks, "seed": seed}
