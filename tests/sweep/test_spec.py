from __future__ import annotations

import pytest

from pbrl_gym.errors import ConfigError
from pbrl_gym.sweep import load_sweep, parse_sweep

BASE = {"seeds": [0, 1], "algos": ["pebble"], "tasks": [{"env": "Pendulum-v1"}]}


def test_example_file_parses():
    spec = load_sweep("examples/sweep.toml")
    assert [t.env for t in spec.tasks] == ["InvertedDoublePendulum-v5", "InvertedPendulum-v5"]
    assert spec.seeds == (0, 1) and spec.baseline == "sac-true"
    assert spec.tasks[0].algos == ("sac-true", "star")
    assert spec.tasks[0].flags["steps"] == 800 and spec.tasks[0].flags["rerun"] is False
    assert spec.tasks[0].flags["max_feedback"] == 20


def test_task_flags_override_common_ones_and_dashes_are_accepted():
    spec = parse_sweep({**BASE, "flags": {"steps": 100, "segment-length": 10},
                        "tasks": [{"env": "Pendulum-v1", "steps": 200}]})  # fmt: skip
    assert spec.tasks[0].flags == {"steps": 200, "segment_length": 10}


def test_algos_and_extra_algos_per_task():
    spec = parse_sweep({**BASE, "tasks": [
        {"env": "Pendulum-v1", "extra_algos": ["star-sac"]},
        {"env": "InvertedPendulum-v5", "algos": ["sac-true"]}]})  # fmt: skip
    assert spec.tasks[0].algos == ("pebble", "star-sac")
    assert spec.tasks[1].algos == ("sac-true",)


def test_int_is_accepted_for_a_float_flag():
    spec = parse_sweep({**BASE, "flags": {"eta": 1}})
    assert spec.tasks[0].flags["eta"] == 1.0 and isinstance(spec.tasks[0].flags["eta"], float)


def test_unknown_top_level_key_names_the_allowed_ones():
    with pytest.raises(
        ConfigError,
        match=r"unknown key 'seed' in the top level; expected one "
        r"of \['algos', 'baseline', 'flags'",
    ):
        parse_sweep({**BASE, "seed": 3})


def test_unknown_flag_names_the_flag_and_the_train_flags():
    with pytest.raises(
        ConfigError,
        match=r"unknown key 'stepz' in \[flags\]; expected one of "
        r"\[.*'steps'.*\] \(the pbrl-gym train flags",
    ):
        parse_sweep({**BASE, "flags": {"stepz": 3}})


def test_unknown_task_key_lists_task_keys_too():
    with pytest.raises(
        ConfigError,
        match=r"unknown key 'algo_list' in \[\[tasks\]\] #1; "
        r"expected one of \['algos', 'env', 'extra_algos'",
    ):
        parse_sweep({**BASE, "tasks": [{"env": "Pendulum-v1", "algo_list": []}]})


@pytest.mark.parametrize("flag", ["seed", "out", "algo", "progress"])
def test_reserved_flags_are_refused(flag):
    with pytest.raises(ConfigError, match=rf"flag '{flag}' in \[flags\] is set by the sweep"):
        parse_sweep({**BASE, "flags": {flag: 1}})


def test_preference_settings_are_flags_too():
    spec = parse_sweep({**BASE, "flags": {"max_feedback": 50, "reward_hidden_sizes": [64, 64]}})
    assert spec.tasks[0].flags == {"max_feedback": 50, "reward_hidden_sizes": [64, 64]}
    with pytest.raises(
        ConfigError,
        match=r"'reward_hidden_sizes' in \[flags\] expected list "
        r"of ints; got \[64, 'a'\]",
    ):
        parse_sweep({**BASE, "flags": {"reward_hidden_sizes": [64, "a"]}})


def test_wrong_value_type():
    with pytest.raises(ConfigError, match=r"flag 'steps' in \[flags\] expected int; got '10' "):
        parse_sweep({**BASE, "flags": {"steps": "10"}})
    with pytest.raises(ConfigError, match=r"flag 'steps' in \[flags\] expected int; got True"):
        parse_sweep({**BASE, "flags": {"steps": True}})


def test_unknown_algorithm():
    with pytest.raises(
        ConfigError,
        match=r"unknown algorithm 'pebbel' in `algos`; expected "
        r"one of \[.*'pebble'",
    ):
        parse_sweep({**BASE, "algos": ["pebbel"]})


def test_seeds_and_tasks_are_checked():
    with pytest.raises(ConfigError, match=r"`seeds` expected a non-empty list of ints"):
        parse_sweep({**BASE, "seeds": []})
    with pytest.raises(ConfigError, match=r"`seeds` expected distinct seeds; got \[1, 1\]"):
        parse_sweep({**BASE, "seeds": [1, 1]})
    with pytest.raises(ConfigError, match=r"expected at least one \[\[tasks\]\] table"):
        parse_sweep({**BASE, "tasks": []})
    with pytest.raises(ConfigError, match=r"task name 'Pendulum-v1' appears twice"):
        parse_sweep({**BASE, "tasks": [{"env": "Pendulum-v1"}, {"env": "Pendulum-v1"}]})


def test_override_needs_a_name(tmp_path):
    with pytest.raises(
        ConfigError, match=r"\[\[overrides\]\] #1 `name` expected a string without ./."
    ):
        parse_sweep({**BASE, "overrides": [{"eta": 0.3}]})


def test_a_file_that_is_not_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("seeds = [0,\n")
    with pytest.raises(ConfigError, match=r"load_sweep\('.*bad.toml'\): expected a TOML file"):
        load_sweep(path)


def test_the_yaml_example_plans_what_the_toml_example_plans():
    assert load_sweep("examples/sweep.yaml") == load_sweep("examples/sweep.toml")


def test_yaml_reads_exponent_floats_as_floats(tmp_path):
    path = tmp_path / "s.yml"
    path.write_text("seeds: [0]\nalgos: [star]\nflags: {reward_lr: 3e-4, eta: 1e-1}\n"
                    "tasks:\n  - env: Pendulum-v1\n")  # fmt: skip
    flags = load_sweep(path).tasks[0].flags
    assert flags["reward_lr"] == pytest.approx(3e-4) and flags["eta"] == pytest.approx(0.1)


@pytest.mark.parametrize(
    "text, match",
    [
        ("- env: Pendulum-v1\n", r"expected a table \(mapping\) .* at the top level; got list"),
        (
            "tasks: [Pendulum-v1]\n",
            r"\[\[tasks\]\] #1 expected a table of key = value pairs; "
            r"got 'Pendulum-v1'",
        ),  # fmt: skip
        ("flags: [steps]\ntasks: [{env: Pendulum-v1}]\n", r"\[flags\] expected a table"),
        (
            "algos: [star]\ntasks: [{env: Pendulum-v1}]\noverrides: {eta: 1}\n",
            r"`overrides` expected a list",
        ),
        (
            "algos: [star]\ntasks: [{env: Pendulum-v1}]\noverrides: [3]\n",
            r"\[\[overrides\]\] #1 expected a table",
        ),
        ("tasks: [{env: 5}]\n", r"\[\[tasks\]\] #1 expected an `env` string; got \{'env': 5\}"),
        ("tasks: [\n", r"expected a YAML file"),
    ],
)
def test_yaml_files_that_are_not_sweep_tables_get_clear_errors(tmp_path, text, match):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_sweep(path)


def test_a_missing_file_names_the_path(tmp_path):
    with pytest.raises(ConfigError, match=r"load_sweep\('.*nope.toml'\): no such file"):
        load_sweep(tmp_path / "nope.toml")


@pytest.mark.parametrize("name", [2024, "../../escape", ""])
def test_task_and_override_names_must_be_one_folder_name(name):
    with pytest.raises(ConfigError, match=r"#1 `name` expected a string without '/' \(it names"):
        parse_sweep({**BASE, "tasks": [{"env": "Pendulum-v1", "name": name}]})
    with pytest.raises(ConfigError, match=r"\[\[overrides\]\] #1 `name` expected a string"):
        parse_sweep({**BASE, "overrides": [{"name": name, "eta": 0.3}]})


def test_a_single_tasks_table_is_named_as_such():
    with pytest.raises(ConfigError, match=r"got one table .* \(written \[tasks\]\?\)"):
        parse_sweep({**BASE, "tasks": {"env": "Pendulum-v1"}})


def test_an_override_applies_to_every_algorithm_but_the_baseline_unless_it_names_them():
    overrides = [{"name": "b64", "batch": 64}, {"name": "eta0.3", "algos": ["star"], "eta": 0.3}]
    algos = ["sac-true", "pebble", "star"]
    spec = parse_sweep({"algos": algos, "tasks": [{"env": "Pendulum-v1"}], "overrides": overrides})
    b64, eta = spec.overrides
    assert spec.baseline == "sac-true" and b64.algos is None and eta.algos == ("star",)
    assert [b64.applies_to(a, "sac-true") for a in ("sac-true", "pebble", "star")] == [
        False, True, True]  # fmt: skip
    assert [eta.applies_to(a, "sac-true") for a in ("sac-true", "pebble", "star")] == [
        False, False, True]  # fmt: skip


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ([{"name": "a"}, {"name": "a", "eta": 0.5}], r"override name 'a' appears twice"),
        (
            [{"name": "a", "algos": ["star"]}],
            r"#1 `algos` expected algorithms the tasks run, from \['pebble'\]; got \['star'\]",
        ),
        ([{"name": "a", "algos": []}], r"#1 `algos` expected algorithms the tasks run"),
        ([{"name": "a", "algos": "pebble"}], r"#1 `algos` expected a list of strings"),
    ],
)
def test_override_names_and_algorithms_are_checked(overrides, match):
    with pytest.raises(ConfigError, match=match):
        parse_sweep({**BASE, "overrides": overrides})


def test_the_baseline_is_a_planned_algorithm_and_defaults_to_sac_true_where_it_runs():
    assert parse_sweep(BASE).baseline is None  # no task runs sac-true: raw scores
    assert parse_sweep({**BASE, "algos": ["pebble", "sac-true"]}).baseline == "sac-true"
    with pytest.raises(ConfigError, match=r"`baseline` 'sac_true' is not an algorithm of any "
                                          r"task; expected one of \['pebble'\]"):  # fmt: skip
        parse_sweep({**BASE, "baseline": "sac_true"})


def test_the_docs_sweep_file_plans(tmp_path):
    import re
    import tomllib

    from pbrl_gym.sweep import plan_trials

    text = open("docs/sweeps.md", encoding="utf-8").read()
    block = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    trials = plan_trials(parse_sweep(tomllib.loads(block)), tmp_path)
    assert sorted({t.method for t in trials}) == ["pebble", "sac-true", "star+eta0.3"]


@pytest.mark.parametrize("name", [".pend", "..", "."])
def test_names_starting_with_a_dot_are_refused(name):
    with pytest.raises(ConfigError, match=r"#1 `name` expected a name that does not start with "
                                          rf"'\.' .*; got '\{name}'"):  # fmt: skip
        parse_sweep({**BASE, "tasks": [{"env": "Pendulum-v1", "name": name}]})
    with pytest.raises(ConfigError, match=r"\[\[overrides\]\] #1 `name` expected a name that"):
        parse_sweep({**BASE, "overrides": [{"name": name, "eta": 0.3}]})


def test_an_override_of_the_baseline_is_refused():
    with pytest.raises(
        ConfigError,
        match=r"\[\[overrides\]\] #1 `algos` lists the baseline 'sac-true', so every sac-true "
        r"trial would run as sac-true\+small and none as sac-true itself.*Remove 'sac-true' "
        r"from this `algos`",
    ):
        parse_sweep({"algos": ["sac-true", "star"], "tasks": [{"env": "Pendulum-v1"}],
                     "overrides": [{"name": "small", "algos": ["sac-true", "star"],
                                    "hidden": 16}]})  # fmt: skip
    # with raw scores (no baseline) an override may name any algorithm
    spec = parse_sweep(
        {
            "algos": ["sac-true", "star"],
            "baseline": "star",
            "tasks": [{"env": "Pendulum-v1"}],
            "overrides": [{"name": "small", "algos": ["sac-true"], "hidden": 16}],
        }
    )
    assert spec.baseline == "star"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("algos: [star]\nflags: {steps: 300, hidden: 16, steps: 30000}\n"
         "tasks: [{env: Pendulum-v1}]\n",
         r"duplicate key 'steps' at line 2, column 33 \(first at line 2\)"),
        ("algos: [star]\ntasks:\n  - env: Pendulum-v1\n    max_feedback: 10\n"
         "    max_feedback: 1000\n",
         r"duplicate key 'max_feedback' at line 5, column 5 \(first at line 4\)"),
        ("seeds: [0]\nalgos: [star]\ntasks: [{env: Pendulum-v1}]\nseeds: [1]\n",
         r"duplicate key 'seeds' at line 4, column 1 \(first at line 1\)"),
    ],
)  # fmt: skip
def test_yaml_duplicate_keys_are_refused_as_in_toml(tmp_path, text, match):
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"load_sweep\('.*dup.yaml'\): " + match):
        load_sweep(path)


def test_yaml_merge_keys_may_be_overridden(tmp_path):
    path = tmp_path / "merge.yaml"
    path.write_text("algos: [star]\nbase: &b {steps: 300, hidden: 16}\n"
                    "tasks: [{env: Pendulum-v1, <<: *b, steps: 400}]\n")  # fmt: skip
    with pytest.raises(ConfigError, match=r"unknown key 'base' in the top level"):
        load_sweep(path)  # merged and overridden without a duplicate-key error
