"""Property-based tests (Hypothesis) of every way a value enters: each flag of ``train``,
``--reward-option`` for every option of every registered method, ``--env-option`` for every
option of each env kind, and each key of a sweep file. A wrong-typed, out-of-range or
non-finite value is one ``error:`` line and exit status 2, and leaves no directory."""

from __future__ import annotations

import math
import string
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from noisy_agents.cli import config_flags, main
from noisy_agents.config import CHOICES, FLOAT_RANGES, MAX_SEED, POSITIVE_INTS, TrainConfig
from noisy_agents.envs import resolved_env_options
from noisy_agents.rewards import REWARDS, reward_class

#: Few examples per property, many properties: the whole file stays within a minute or two.
EXAMPLES = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,  # CI sees the same examples on every run
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
#: One game, one scenario and the physics world: the kinds of env there are.
ENVS = ("Pong", "Doom/Basic", "Billiard")
#: A small run of every method, so that a value that is wrongly accepted fails fast.
SMALL = ["--env", "Pong", "--num-envs", "2", "--rollout-steps", "32", "--steps", "64",
         "--no-progress", "--torch-threads", "1"]  # fmt: skip

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
WORDS = st.text(alphabet=string.ascii_letters, min_size=1, max_size=8)
NOT_NUMBERS = st.one_of(st.booleans(), st.none(), WORDS, st.lists(st.integers(), max_size=2))
FRACTIONS = st.floats(allow_nan=False, allow_infinity=False).filter(lambda x: not x.is_integer())


def wrong_typed(default: Any) -> st.SearchStrategy[Any]:
    """Values that an option whose default is ``default`` never takes."""
    if isinstance(default, bool):
        return st.one_of(st.integers(), st.floats(), st.none(), WORDS)
    if isinstance(default, int):
        # A float is no integer, even with no fraction (3.0): checks.is_integer.
        return st.one_of(NOT_NUMBERS, NON_FINITE, st.floats())
    if isinstance(default, float):
        return st.one_of(NOT_NUMBERS, NON_FINITE)
    if isinstance(default, str):
        return st.one_of(st.booleans(), st.integers(), st.floats(), st.none())
    return st.one_of(st.booleans(), st.integers(), st.floats(), st.none())  # a tuple


def refused(argv: list[str], made: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``argv``; assert one error line, exit status 2 and no ``made``; the line."""
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exit_:  # argparse's own checks exit from the parser
        code = exit_.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith("error: "), (argv, err)
    assert not made.exists(), argv
    return err[0]


def options_of_every_method() -> list[tuple[str, str, Any]]:
    return [
        (method, key, default)
        for method in REWARDS
        for key, default in reward_class(method).Options.defaults().items()
        if key != "precision"  # set by --precision, whose checks are the flag's
    ]


@pytest.mark.parametrize(("method", "key", "default"), options_of_every_method())
@EXAMPLES
@given(data=st.data())
def test_a_wrong_typed_reward_option_is_refused(method, key, default, data, tmp_path, capsys):
    value = data.draw(wrong_typed(default))
    run_dir = tmp_path / "run"
    argv = ["train", *SMALL, "--method", method, "--reward-option", f"{key}={value!r}"]
    assert key in refused([*argv, "--run-dir", str(run_dir)], run_dir, capsys)


def options_of_every_env() -> list[tuple[str, str, Any]]:
    return [
        (env, key, default)
        for env in ENVS
        for key, default in resolved_env_options(env, {}).items()
        if default is not None  # no type to be wrong against
    ]


@pytest.mark.parametrize(("env", "key", "default"), options_of_every_env())
@EXAMPLES
@given(data=st.data())
def test_a_wrong_typed_env_option_is_refused(env, key, default, data, tmp_path, capsys):
    value = data.draw(wrong_typed(default))
    run_dir = tmp_path / "run"
    argv = ["train", *SMALL, "--env", env, "--method", "ppo", "--env-option", f"{key}={value!r}"]
    assert key in refused([*argv, "--run-dir", str(run_dir)], run_dir, capsys)


def bad_values_of(name: str) -> st.SearchStrategy[Any]:
    """Values of the ``TrainConfig`` field ``name`` that no run takes: of another type, out
    of its range or not finite."""
    default = getattr(TrainConfig(), name)
    if name in POSITIVE_INTS:
        return st.one_of(wrong_typed(default), st.integers(max_value=0))
    if name == "seed":
        return st.one_of(
            wrong_typed(default), st.integers(max_value=-1), st.integers(min_value=MAX_SEED + 1)
        )
    if name == "keep_checkpoints":
        return st.one_of(wrong_typed(default), st.integers(max_value=-1))
    if name == "torch_threads":
        return st.one_of(wrong_typed(default), st.integers(max_value=-1))
    for field, low, high, low_open in FLOAT_RANGES:
        if field == name:
            below = st.floats(max_value=low, exclude_max=not low_open, allow_nan=False)
            above = st.floats(min_value=high, exclude_min=True) if math.isfinite(high) else below
            return st.one_of(wrong_typed(default), below, above)
    if name in CHOICES:
        return st.one_of(wrong_typed(default), WORDS.filter(lambda w: w not in CHOICES[name]))
    if name in ("env", "method"):
        return st.one_of(wrong_typed(default), WORDS.map(lambda w: f"NoSuch{w}"))
    return wrong_typed(default)  # the booleans


def flag_text(value: Any) -> str:
    """How a value is written on the command line."""
    return str(value) if isinstance(value, str | int | float) else repr(value)


TRAIN_FLAGS = [f.name for f in config_flags() if f.name != "run_dir"]


@pytest.mark.parametrize("name", TRAIN_FLAGS)
@EXAMPLES
@given(data=st.data())
def test_a_bad_train_flag_is_refused(name, data, tmp_path, capsys):
    value = data.draw(bad_values_of(name))
    run_dir = tmp_path / "run"
    flag = "--" + name.replace("_", "-")
    refused(
        ["train", *SMALL, f"{flag}={flag_text(value)}", "--run-dir", str(run_dir)], run_dir, capsys
    )


SWEEP_KEYS = [f.name for f in config_flags() if f.name not in ("run_dir", "env", "method", "seed")]


@pytest.mark.parametrize("name", SWEEP_KEYS)
@EXAMPLES
@given(data=st.data())
def test_a_bad_sweep_train_key_is_refused(name, data, tmp_path, capsys):
    value = data.draw(bad_values_of(name))
    train = {"steps": 64, "num_envs": 2, "rollout_steps": 32, name: value}
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({"envs": ["Pong"], "methods": ["ppo"], "train": train}))
    out = tmp_path / "out"
    refused(["sweep", str(sweep), "--out", str(out)], out, capsys)


SWEEP_LISTS = {
    "envs": WORDS.map(lambda w: f"NoSuch{w}"),
    "methods": WORDS.map(lambda w: f"no-such-{w}"),
    "seeds": st.one_of(st.integers(max_value=-1), st.integers(min_value=MAX_SEED + 1)),
}


@pytest.mark.parametrize("key", SWEEP_LISTS)
@EXAMPLES
@given(data=st.data())
def test_a_bad_sweep_list_is_refused(key, data, tmp_path, capsys):
    """``envs``, ``methods`` and ``seeds``: a value of the wrong kind, a list holding one, or
    a list holding a name or seed that does not exist."""
    item = data.draw(st.one_of(SWEEP_LISTS[key], st.booleans(), st.none(), st.floats()))
    value = data.draw(st.sampled_from([item, [item], {"a": item}]))
    spec: dict[str, Any] = {"envs": ["Pong"], "methods": ["ppo"], "seeds": [0]}
    spec[key] = value
    spec["train"] = {"steps": 64, "num_envs": 2, "rollout_steps": 32}
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump(spec))
    out = tmp_path / "out"
    refused(["sweep", str(sweep), "--out", str(out)], out, capsys)
