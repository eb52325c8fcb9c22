"""Sweep files: which ``pbrl-gym train`` runs a sweep holds (envs x algorithms x seeds x overrides).

A sweep file is TOML (read with :mod:`tomllib`) or YAML (``.yaml``/``.yml``, read with PyYAML's
safe loader, with ``3e-4`` read as a float as in YAML 1.2); the TOML layout::

    seeds = [0, 1]                  # every trial is run once per seed
    algos = ["pebble", "star"]      # pbrl-gym train --algo names
    baseline = "sac-true"           # pbrl-gym report divides scores by its mean, per task

    [flags]                         # pbrl-gym train flags of every trial
    steps = 2000
    hidden = 32

    [[tasks]]                       # one table per env; train flags here override [flags]
    env = "Pendulum-v1"
    max_feedback = 40
    extra_algos = ["sac-true"]      # run on this task besides `algos` (`algos` replaces them)

    [[overrides]]                   # optional: the trials of `algos` once per entry
    name = "eta0.3"                 # method "star+eta0.3"
    algos = ["star"]                # default: every algorithm but the baseline
    eta = 0.3

and the same in YAML::

    seeds: [0, 1]
    algos: [pebble, star]
    flags: {steps: 2000, hidden: 32}
    tasks:
      - {env: Pendulum-v1, max_feedback: 40, extra_algos: [sac-true]}

Flag names are the ``pbrl-gym train`` flags without the dashes, with ``_`` or ``-``
(``segment_length`` or ``segment-length``): the run's options and the preference settings
(:class:`pbrl_gym.PreferenceConfig` names, e.g. ``max_feedback``). Preference settings go only to
trials of preference-based algorithms (a ``sac-true`` trial trains on the true reward and gets
none of them), and agent settings only to algorithms whose agent config has them (``eta`` to the
STAR agents; see :func:`pbrl_gym.sweep.plan.agent_settings_of`). ``env``, ``algo``, ``seed``
and ``out`` come from the file's structure and the sweep's ``--out``; ``resume`` and
``progress`` are the sweep's own.

An override applies to the algorithms its ``algos`` names, by default to every algorithm but the
``baseline`` (which normalises the scores, so it keeps its name and settings; an override whose
``algos`` lists it is refused). An algorithm that some override applies to runs once per such
override (``star+eta0.3``), and not without one; an algorithm that none applies to runs once, as
itself. ``seeds`` defaults to ``[0]``; ``baseline``
defaults to ``sac-true`` where a task runs it, and to none (raw scores) where none does. A YAML
mapping that gives a key twice is refused, as TOML refuses it; task and override names may not
start with ``.``.

Example:
    >>> spec = parse_sweep({"seeds": [0, 1], "algos": ["pebble"],
    ...                     "tasks": [{"env": "Pendulum-v1", "steps": 500}]})
    >>> [(t.env, t.flags["steps"]) for t in spec.tasks], spec.seeds
    ([('Pendulum-v1', 500)], (0, 1))
"""

from __future__ import annotations

import dataclasses
import os
import re
import tomllib
import typing
from dataclasses import dataclass, field
from typing import Any

from pbrl_gym.config import PreferenceConfig
from pbrl_gym.errors import ConfigError

__all__ = [
    "SweepSpec",
    "TaskSpec",
    "Override",
    "load_sweep",
    "parse_sweep",
    "preference_flags",
    "train_flags",
]

TOP_KEYS = ("name", "seeds", "algos", "baseline", "flags", "tasks", "overrides")
TASK_KEYS = ("env", "name", "algos", "extra_algos")
OVERRIDE_KEYS = ("name", "algos")
#: TrainSpec fields a sweep sets itself (from its structure) or never passes on.
RESERVED_FLAGS = ("env", "algo", "seed", "out", "progress")


def _flag_types(cls: type, skip: tuple[str, ...]) -> dict[str, tuple[type, ...]]:
    hints = typing.get_type_hints(cls)
    out: dict[str, tuple[type, ...]] = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        hint = hints[f.name]
        if typing.get_origin(hint) is tuple:
            out[f.name] = (list,)  # TOML arrays, e.g. reward_hidden_sizes = [64, 64]
            continue
        types = tuple(t for t in typing.get_args(hint) if t is not type(None))
        out[f.name] = types or (hint,)
    return out


def train_flags() -> dict[str, tuple[type, ...]]:
    """``pbrl-gym train`` flag name -> the Python types its value may have: the run's own
    options (TrainSpec fields), the preference settings (PreferenceConfig fields) and the agent
    settings (``agents.spec.AGENT_SETTINGS``)."""
    from agents.spec import AGENT_SETTINGS, TrainSpec

    agent = {}
    for name, (cls, _) in AGENT_SETTINGS.items():
        agent[name] = _flag_types(cls, ())[name]
    return {
        **_flag_types(TrainSpec, RESERVED_FLAGS + ("preference", "agent")),
        **_flag_types(PreferenceConfig, ()),
        **agent,
    }


def agent_flags() -> frozenset[str]:
    """The flags that are agent settings (``agents.spec.AGENT_SETTINGS``: ``eta``, ``gamma``,
    ...)."""
    from agents.spec import AGENT_SETTINGS

    return frozenset(AGENT_SETTINGS)


def preference_flags() -> frozenset[str]:
    """The flags that are preference settings (PreferenceConfig fields)."""
    return frozenset(PreferenceConfig.field_names())


def _known_algos() -> list[str]:
    from agents import registry
    from agents.train import ALGOS

    return sorted(set(ALGOS) | set(registry.names()))


@dataclass(frozen=True)
class Override:
    """A named set of train flags; every trial of the sweep runs once per override."""

    name: str
    """Suffix of the method name (``star+NAME``) and of its trial folders."""
    flags: dict[str, Any] = field(default_factory=dict)
    """Train flags of the override (they win over the task's and the sweep's)."""
    algos: tuple[str, ...] | None = None
    """The algorithms it applies to; None: every algorithm but the sweep's baseline."""

    def applies_to(self, algo: str, baseline: str | None) -> bool:
        """Whether trials of ``algo`` run with this override."""
        if not self.name:  # the unnamed, empty override of a file without overrides
            return True
        return algo != baseline if self.algos is None else algo in self.algos


@dataclass(frozen=True)
class TaskSpec:
    """One env of the sweep with the algorithms run on it and its own train flags."""

    env: str
    """Env id (``pbrl-gym train --env``)."""
    name: str
    """Task name in folders and reports (default: the env id with ``/`` as ``_``)."""
    algos: tuple[str, ...]
    """Algorithms run on this task."""
    flags: dict[str, Any] = field(default_factory=dict)
    """Train flags: the sweep's ``[flags]`` updated by the task's own."""


@dataclass(frozen=True)
class SweepSpec:
    """A parsed, validated sweep file."""

    tasks: tuple[TaskSpec, ...]
    """Tasks (envs), in file order."""
    seeds: tuple[int, ...]
    """Seeds of every (task, algorithm, override)."""
    overrides: tuple[Override, ...] = (Override(""),)
    """Overrides; one unnamed, empty one when the file has none."""
    baseline: str | None = "sac-true"
    """Method whose per-task mean score divides every score in ``pbrl-gym report``."""
    name: str = "sweep"
    """Name of the sweep (reports' titles)."""

    def __post_init__(self) -> None:
        if not self.tasks or not self.seeds:
            raise ConfigError(
                f"SweepSpec: expected at least one task and one seed; got {len(self.tasks)} "
                f"tasks and seeds {list(self.seeds)}. Add [[tasks]] tables and a `seeds` list."
            )


def _check_keys(where: str, table: dict[str, Any], allowed: tuple[str, ...] | list[str]) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(
                f"sweep file: unknown key {key!r} in {where}; expected one of {sorted(allowed)}."
            )


def _check_flags(where: str, raw: dict[str, Any], also: tuple[str, ...] = ()) -> dict[str, Any]:
    """``raw`` with ``-`` in names replaced by ``_``, after checking names and value types;
    ``also`` names the keys besides train flags that ``where`` allows (for the message)."""
    known = train_flags()
    flags: dict[str, Any] = {}
    for key, value in raw.items():
        name = key.replace("-", "_")
        if name in RESERVED_FLAGS:
            raise ConfigError(
                f"sweep file: flag {key!r} in {where} is set by the sweep itself (env and algo "
                f"by [[tasks]] and `algos`, seed by `seeds`, out by --out, progress is off). "
                "Remove it."
            )
        if name not in known:
            keys = f"{sorted(also)} or " if also else ""
            raise ConfigError(
                f"sweep file: unknown key {key!r} in {where}; expected one of {keys}"
                f"{sorted(known)} (the pbrl-gym train flags without dashes)."
            )
        types = known[name]
        ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
        if not ok and float in types and isinstance(value, int) and not isinstance(value, bool):
            value, ok = float(value), True
        if ok and isinstance(value, list) and not all(type(v) is int for v in value):
            ok = False
        if not ok:
            expected = " or ".join("list of ints" if t is list else t.__name__ for t in types)
            raise ConfigError(
                f"sweep file: flag {key!r} in {where} expected {expected}; got "
                f"{value!r} ({type(value).__name__})."
            )
        flags[name] = value
    return flags


def _str_list(where: str, value: Any) -> tuple[str, ...]:
    if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
        raise ConfigError(f"sweep file: {where} expected a list of strings; got {value!r}.")
    return tuple(value)


def _check_algos(where: str, algos: tuple[str, ...]) -> None:
    known = _known_algos()
    for algo in algos:
        if algo not in known:
            raise ConfigError(
                f"sweep file: unknown algorithm {algo!r} in {where}; expected one of {known}."
            )


def _check_folder_name(where: str, name: Any) -> None:
    """A name that becomes one folder below the sweep's ``--out``."""
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        raise ConfigError(
            f"sweep file: {where} expected a string without '/' (it names a folder under "
            f"--out); got {name!r}."
        )
    if name.startswith("."):
        raise ConfigError(
            f"sweep file: {where} expected a name that does not start with '.' (it names a "
            f"folder under --out, and hidden folders are not reported); got {name!r}."
        )


def _table(where: str, raw: Any) -> dict[str, Any]:
    """``raw`` if it is a table with string keys (TOML always gives one; YAML may not)."""
    if not (isinstance(raw, dict) and all(isinstance(k, str) for k in raw)):
        raise ConfigError(
            f"sweep file: {where} expected a table of key = value pairs; got {raw!r}."
        )
    return raw


def parse_sweep(data: dict[str, Any]) -> SweepSpec:
    """Validate a sweep file's parsed content (see the module docs for the layout).

    Raises:
        ConfigError: Unknown keys or train flags (the message names the key and the allowed
            ones), values of the wrong type, unknown algorithms, no tasks or no seeds, a task
            or override name that is not one folder name (or starts with ``.``), or an
            override whose ``algos`` lists the baseline.
    """
    if not isinstance(data, dict):
        raise ConfigError(
            f"sweep file: expected a table (mapping) of {sorted(TOP_KEYS)} at the top level; "
            f"got {type(data).__name__}."
        )
    _check_keys("the top level", data, TOP_KEYS)
    seeds = data.get("seeds", [0])
    if not (isinstance(seeds, list) and seeds and all(type(s) is int for s in seeds)):
        raise ConfigError(f"sweep file: `seeds` expected a non-empty list of ints; got {seeds!r}.")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"sweep file: `seeds` expected distinct seeds; got {seeds!r}.")
    algos = _str_list("`algos`", data.get("algos", []))
    _check_algos("`algos`", algos)
    common = _check_flags("[flags]", _table("[flags]", data.get("flags", {})))
    tasks_raw = data.get("tasks", [])
    if isinstance(tasks_raw, dict):
        raise ConfigError(
            "sweep file: `tasks` expected a list of tables ([[tasks]] in TOML, a list in YAML); "
            f"got one table {tasks_raw!r} (written [tasks]?)."
        )
    if not isinstance(tasks_raw, list) or not tasks_raw:
        raise ConfigError(
            "sweep file: expected at least one [[tasks]] table with an `env` key; got none."
        )
    tasks, names = [], set()
    for i, raw in enumerate(tasks_raw):
        where = f"[[tasks]] #{i + 1}"
        raw = _table(where, raw)
        if not isinstance(raw.get("env"), str):
            raise ConfigError(f"sweep file: {where} expected an `env` string; got {raw!r}.")
        own = {k: v for k, v in raw.items() if k not in TASK_KEYS}
        flags = {**common, **_check_flags(where, own, also=TASK_KEYS)}
        task_algos = _str_list(f"{where} `algos`", raw.get("algos", list(algos)))
        task_algos += _str_list(f"{where} `extra_algos`", raw.get("extra_algos", []))
        _check_algos(where, task_algos)
        if not task_algos:
            raise ConfigError(f"sweep file: {where} ({raw['env']}) has no algorithms; set `algos`.")
        name = raw.get("name", raw["env"].replace("/", "_"))
        _check_folder_name(f"{where} `name`", name)
        if name in names:
            raise ConfigError(
                f"sweep file: task name {name!r} appears twice; give one of them a `name`."
            )
        names.add(name)
        tasks.append(TaskSpec(raw["env"], name, tuple(dict.fromkeys(task_algos)), flags))
    planned = {a for t in tasks for a in t.algos}
    baseline = data.get("baseline", "sac-true" if "sac-true" in planned else None)
    if baseline is not None and not isinstance(baseline, str):
        raise ConfigError(f"sweep file: `baseline` expected a method name; got {baseline!r}.")
    if baseline and baseline not in planned:
        raise ConfigError(
            f"sweep file: `baseline` {baseline!r} is not an algorithm of any task; expected one "
            f"of {sorted(planned)} (or remove the key)."
        )
    overrides = []
    overrides_raw = data.get("overrides", [])
    if not isinstance(overrides_raw, list):
        raise ConfigError(
            f"sweep file: `overrides` expected a list of tables; got {overrides_raw!r}."
        )
    for i, raw in enumerate(overrides_raw):
        where = f"[[overrides]] #{i + 1}"
        raw = _table(where, raw)
        name = raw.get("name")
        _check_folder_name(f"{where} `name`", name)
        if name in {o.name for o in overrides}:
            raise ConfigError(
                f"sweep file: override name {name!r} appears twice; expected one name per "
                "[[overrides]] table (it names the method and its folders)."
            )
        own = {k: v for k, v in raw.items() if k not in OVERRIDE_KEYS}
        flags = _check_flags(where, own, also=OVERRIDE_KEYS)
        applies = None
        if "algos" in raw:
            applies = _str_list(f"{where} `algos`", raw["algos"])
            unknown = sorted(set(applies) - planned)
            if not applies or unknown:
                raise ConfigError(
                    f"sweep file: {where} `algos` expected algorithms the tasks run, from "
                    f"{sorted(planned)}; got {list(applies)}."
                )
            if baseline and baseline in applies:
                raise ConfigError(
                    f"sweep file: {where} `algos` lists the baseline {baseline!r}, so every "
                    f"{baseline} trial would run as {baseline}+{name} and none as {baseline} "
                    "itself, leaving nothing to normalise the scores by; expected algorithms "
                    f"other than the baseline. Remove {baseline!r} from this `algos` (the "
                    "baseline keeps its name and settings), or set `baseline` to another "
                    "algorithm."
                )
        overrides.append(Override(name, flags, applies))
    return SweepSpec(
        tasks=tuple(tasks), seeds=tuple(seeds), overrides=tuple(overrides) or (Override(""),),
        baseline=baseline or None, name=str(data.get("name", "sweep")),
    )  # fmt: skip


def _refuse_duplicate_keys(loader: Any, node: Any) -> None:
    """Refuse a YAML mapping that names a key twice (PyYAML keeps the last; TOML refuses)."""
    seen: dict[Any, Any] = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *anchor` may be overridden
            continue
        key = loader.construct_object(key_node)
        try:
            first = seen.setdefault(key, key_node.start_mark)
        except TypeError:  # an unhashable key: PyYAML's own error names it
            continue
        if first is not key_node.start_mark:
            raise ConfigError(
                f"duplicate key {key!r} at line {key_node.start_mark.line + 1}, column "
                f"{key_node.start_mark.column + 1} (first at line {first.line + 1}); expected "
                "each key once in a mapping. Keep one of them."
            )


def _yaml_loader() -> type:
    """PyYAML's safe loader, reading ``3e-4`` and ``1e6`` as floats (YAML 1.2's rule; PyYAML's
    YAML 1.1 rule wants a dot, ``3.0e-4``, and otherwise gives a string)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            _refuse_duplicate_keys(self, node)
            return super().construct_mapping(node, deep=deep)

    float_re = re.compile(
        r"""^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?  # 1.5, 1., 1.5e-3
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?                          # .5
        |[0-9][0-9_]*[eE][-+]?[0-9]+                             # 3e-4, 1e6
        |\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$""",
        re.X,
    )
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", float_re, list("-+0123456789."))
    return Loader


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep file: TOML, or YAML when its name ends in ``.yaml``/``.yml``.

    Raises:
        ConfigError: A missing file, a file that does not parse, a YAML mapping with a key
            given twice (named with its line), or any error of :func:`parse_sweep`.
    """
    name = os.fspath(path)
    is_yaml = name.lower().endswith((".yaml", ".yml"))
    if not os.path.isfile(name):
        raise ConfigError(
            f"load_sweep({name!r}): no such file; expected a TOML (or .yaml) sweep file, e.g. "
            "examples/sweep.toml."
        )
    with open(name, "rb") as f:
        raw = f.read()
    if is_yaml:
        try:
            import yaml
        except ImportError:
            raise ConfigError(
                f"load_sweep({name!r}): YAML sweep files need PyYAML, in the sweep extra "
                "(pip install -e '.[sweep]' in the pbrl-gym checkout), or write the file as TOML."
            ) from None
        try:
            data = yaml.load(raw.decode("utf-8"), Loader=_yaml_loader())  # noqa: S506
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ConfigError(f"load_sweep({name!r}): expected a YAML file; {exc}.") from None
        except ConfigError as exc:  # a duplicate key
            raise ConfigError(f"load_sweep({name!r}): {exc}") from None
    else:
        try:
            data = tomllib.loads(raw.decode("utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise ConfigError(
                f"load_sweep({name!r}): expected a TOML file (or a .yaml/.yml name for YAML); "
                f"{exc}."
            ) from None
    return parse_sweep(data)
