"""What a training run is: :class:`TrainSpec`, the algorithm table and how a spec becomes the
agent's and the env's configuration.

A :class:`TrainSpec` holds the run's own options and, in ``preference``, the
:class:`pbrl_gym.PreferenceConfig` settings the user set (by their PreferenceConfig names); every
other preference setting comes from the algorithm (:data:`ALGOS`) and PreferenceConfig's defaults.
An option that the chosen algorithm would ignore is a :class:`~pbrl_gym.ConfigError` saying why.

Example:
    >>> spec = TrainSpec(env="Pendulum-v1", steps=20_000, preference={"max_feedback": 50})
    >>> preference_config(spec).max_feedback, preference_config(spec).margin
    (50, 0.05)
    >>> preference_config(TrainSpec(algo="pebble")).margin
    0.0
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, fields, replace
from typing import Any

import gymnasium as gym
import numpy as np

from agents import registry
from agents.agent_config import AgentConfig
from agents.agent_flags import flag, with_discount, with_noise, with_star
from agents.conservative import STARConfig
from agents.discrete_config import DQNConfig
from agents.star import SAC_VARIANT
from agents.surf import SURF_PREFERENCE
from agents.td3 import TD3Config
from pbrl_gym.config import PreferenceConfig, check_names
from pbrl_gym.errors import ConfigError

__all__ = [
    "ALGOS",
    "Algo",
    "TrainSpec",
    "agent_config",
    "preference_config",
    "resolve",
    "saved_spec",
    "schedule_for",
]

SPEC_FORMAT = 3
"""Version of the ``config.json`` layout; runs of another version cannot be resumed."""


@dataclass(frozen=True)
class Algo:
    """One ``--algo`` name: which agent it trains and which preference settings it fixes."""

    agent: str
    """Registered agent for Box action spaces."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """Fields of the agent's config that differ from its defaults."""
    preference: dict[str, Any] | None = field(default_factory=dict)
    """PreferenceConfig settings of the algorithm; None: trains on the true reward."""
    fixed: tuple[str, ...] = ()
    """Settings of ``preference`` that define the algorithm (a flag changing one is refused)."""
    discrete: str | None = None
    """Registered agent for Discrete action spaces (None: no discrete version)."""
    regularized: bool = False
    """Has STAR's policy regulariser (``--eta`` and ``--beta`` apply)."""
    own_queries: bool = False
    """Chooses its queries itself (QPA), so ``--sampler`` does not apply."""


ALGOS: dict[str, Algo] = {
    "star": Algo("star", discrete="star-discrete", regularized=True),
    "star-sac": Algo("star", dict(SAC_VARIANT), discrete="star-discrete", regularized=True),
    "star-no-pmr": Algo("star", preference={"margin": 0.0}, fixed=("margin",), regularized=True),
    "star-no-pr": Algo("star", {"star": None}),
    "star-no-both": Algo("star", {"star": None}, preference={"margin": 0.0}, fixed=("margin",)),
    "pebble": Algo("pebble", preference={"margin": 0.0}, discrete="pebble-discrete"),
    # SURF's semi-supervised reward learning (agents/surf.py; docs/agents-baselines.md)
    "surf": Algo("surf", preference=dict(SURF_PREFERENCE)),
    "mrn": Algo("mrn", preference={"margin": 0.0}),
    "qpa": Algo("qpa", preference={"margin": 0.0}, own_queries=True),
    "sac-true": Algo("sac-true", preference=None, discrete="dqn-true"),
    "td3-true": Algo("td3-true", preference=None, discrete="dqn-true"),
}
"""``--algo`` names. ``star-no-*`` are Table 3's ablations of ``star`` (same TD3 backbone);
``surf``, ``mrn`` and ``qpa`` are baselines on PEBBLE (``docs/agents-baselines.md``)."""

AGENT_SETTINGS: dict[str, tuple[type, str]] = {
    "seed_steps": (AgentConfig, "uniformly random steps (unset: scaled with --steps)"),
    "pretrain_steps": (AgentConfig, "state-entropy pre-training steps (unset: scaled)"),
    "critic_warmup": (
        AgentConfig,
        "continuous learned-reward agents; default: half the stored "
        "transitions for star and star-no-*, 0 for the others",
    ),
    "eta": (STARConfig, "STAR, continuous and discrete"),
    "beta": (STARConfig, "continuous STAR"),
    "exploration_noise": (TD3Config, "TD3 backbones"),
    "pretrain_noise": (TD3Config, "TD3 backbones"),
    "final_noise": (TD3Config, "TD3 backbones"),
    "noise_exponent": (TD3Config, "TD3 backbones"),
    "gamma": (TD3Config, "every backbone"),
    "n_step": (
        TD3Config,
        "every backbone; STAR's Q_xi stays one-step; default: 3 on TD3 "
        "backbones, 1 on SAC backbones and the discrete agents",
    ),
    "double_q": (DQNConfig, "discrete agents"),
}
"""Agent settings ``pbrl-gym train`` takes by name: setting -> (the config class whose field of
that name documents it, which agents it applies to, and their defaults where agents differ).
Each is written into every config of the agent that has a field of that name (``gamma`` into
TD3's, SAC's or the DQN's config); one the agent would ignore is refused."""


@dataclass(frozen=True)
class TrainSpec:
    """Options of one training run (the ``pbrl-gym train`` flags)."""

    env: str = "HalfCheetah-v5"
    """Env id: Gymnasium, ``dm_control/<domain>-<task>-v0``, any ``pbrl_gym.suites.make`` id."""
    env_kwargs: str | None = None
    """Extra ``gym.make`` keyword arguments of the env, as a JSON object, e.g.
    ``'{"observation": "one_hot"}'`` for Sokoban's one-hot cells."""
    algo: str = "star"
    """One of the ``ALGOS`` names (star, star-sac, pebble, sac-true, td3-true, the star-no-*
    ablations) or any registered agent name."""
    steps: int = 30_000
    """Total env steps."""
    seed: int = 0
    """Seed of everything (agent, env resets, reward model, teacher)."""
    out: str | None = None
    """Output folder; unset: ``runs/<algo>-<env>-s<seed>``."""
    preference: dict[str, Any] = field(default_factory=dict)
    """PreferenceConfig settings given for this run (the ``--segment-length``, ``--margin``, ...
    flags), by name; the rest are the algorithm's."""
    agent: dict[str, Any] = field(default_factory=dict)
    """Agent settings given for this run (the ``--eta``, ``--gamma``, ... flags), by the names
    of :data:`AGENT_SETTINGS`; the rest are the agent config's defaults."""
    hidden: int | None = None
    """Hidden width (two layers) of every agent network (512 on Sokoban)."""
    batch: int | None = None
    """Batch size of every agent network."""
    paper_scale: bool = False
    """Use the paper's 2x1024 agent networks and batch 1024 (``--hidden`` / ``--batch`` given
    with it replace those sizes)."""
    eval_episodes: int = 5
    """Episodes of the final evaluation (true reward)."""
    eval_every: int | None = None
    """Steps between intermediate 1-episode evaluations and checkpoints; None: ``steps // 10``."""
    snapshot_every: int | None = None
    """Save the actor's weights every this many steps to ``DIR/snapshots/actor_STEP.pt``."""
    device: str = "cpu"
    """Torch device."""
    threads: int = 1
    """Torch CPU threads (1 is fastest for these small networks on a shared machine)."""
    teacher: str = "scripted"
    """Who labels the queries: ``scripted`` (B-Pref's rational teacher, from the true reward) or
    ``web`` (people, on a local web page whose URL is printed; see ``docs/labelling.md``)."""
    label_timeout: float = 600.0
    """``--teacher web``: seconds each feedback round waits for people before training goes on
    with the labels it has (the rest stay queued); 0: never wait (asynchronous)."""
    label_host: str = "127.0.0.1"
    """``--teacher web``: interface of the page (0.0.0.0 to label from another device)."""
    label_port: int = 0
    """``--teacher web``: port of the page; 0 picks a free one."""
    label_overlap: float = 0.0
    """``--teacher web``: share of pairs shown to two annotators, to measure agreement."""
    rerun: bool = True
    """Write a Rerun recording."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        self.make_kwargs()
        check_names(self.preference, "--preference settings: PreferenceConfig")
        unknown = sorted(set(self.agent) - set(AGENT_SETTINGS))
        if unknown:
            raise ConfigError(
                f"TrainSpec.agent: unknown setting(s) {unknown}; expected some of "
                f"{sorted(AGENT_SETTINGS)}"
            )
        if self.snapshot_every is not None and self.snapshot_every < 1:
            raise ConfigError(
                f"TrainSpec: expected snapshot_every >= 1 or None; got {self.snapshot_every}."
            )
        if self.teacher not in ("scripted", "web"):
            raise ConfigError(
                f"TrainSpec: expected teacher 'scripted' or 'web'; got {self.teacher!r}."
            )
        self._check_label_options()
        positive = {"hidden": self.hidden, "batch": self.batch, "eval_every": self.eval_every,
                    "threads": self.threads}  # fmt: skip
        for name, value in positive.items():
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 1):  # fmt: skip
                raise ConfigError(
                    f"TrainSpec: expected {name} >= 1"
                    f"{'' if name == 'threads' else ' or unset'}; got {name}={value!r}."
                )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"TrainSpec: expected seed >= 0; got seed={self.seed!r}.")
        if not re.fullmatch(r"cpu|cuda(:\d+)?|mps", self.device):
            raise ConfigError(
                f"TrainSpec: expected device 'cpu', 'cuda', 'cuda:N' or 'mps'; got {self.device!r}."
            )
        if self.steps < 1 or self.eval_episodes < 1:
            raise ConfigError(
                f"TrainSpec: expected steps >= 1, eval_episodes >= 1; got steps={self.steps}, "
                f"eval_episodes={self.eval_episodes}."
            )

    def _check_label_options(self) -> None:
        """The ``label_*`` options: in range, and given only with ``--teacher web``."""
        defaults = {f.name: f.default for f in fields(self) if f.name.startswith("label_")}
        changed = [n for n, d in defaults.items() if getattr(self, n) != d]
        if self.teacher != "web" and changed:
            flags = ", ".join(f"{flag(n)} {getattr(self, n)}" for n in changed)
            raise ConfigError(
                f"{flags}: the labelling page's options apply to --teacher web; this run's "
                f"teacher is {self.teacher!r}, so they would change nothing. Drop them, or add "
                "--teacher web."
            )
        t, port, overlap = self.label_timeout, self.label_port, self.label_overlap
        if not (math.isfinite(t) and t >= 0):
            raise ConfigError(f"TrainSpec: expected label_timeout >= 0 (seconds); got {t}.")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError(f"TrainSpec: expected label_port in [0, 65535]; got {port!r}.")
        if not 0.0 <= overlap <= 1.0:
            raise ConfigError(f"TrainSpec: expected label_overlap in [0, 1]; got {overlap}.")
        if not isinstance(self.label_host, str) or not self.label_host:
            raise ConfigError(
                f"TrainSpec: expected label_host a host name or address; got {self.label_host!r}."
            )

    @property
    def eval_interval(self) -> int:
        """:attr:`eval_every`, or ``steps // 10`` (at least 1) when unset."""
        return self.eval_every or max(self.steps // 10, 1)

    @property
    def out_dir(self) -> str:
        """:attr:`out`, or ``runs/<algo>-<env>-s<seed>`` when unset."""
        return self.out or f"runs/{self.algo}-{self.env.replace('/', '_')}-s{self.seed}"

    def make_kwargs(self) -> dict[str, Any]:
        """``env_kwargs`` parsed: the keyword arguments passed to ``gym.make``."""
        if self.env_kwargs is None:
            return {}
        try:
            kwargs = json.loads(self.env_kwargs)
        except json.JSONDecodeError:
            kwargs = None
        if not isinstance(kwargs, dict):
            raise ConfigError(
                f"--env-kwargs {self.env_kwargs!r}: expected a JSON object of gym.make keyword "
                'arguments, e.g. \'{"observation": "one_hot"}\'.'
            )
        return kwargs


def algo_of(spec: TrainSpec) -> Algo:
    """The :class:`Algo` of ``spec.algo``. A registered agent that is the discrete version of an
    :data:`ALGOS` entry (``pebble-discrete`` of ``pebble``) has that entry's preference
    settings; any other registered agent outside :data:`ALGOS` learns from preferences with the
    default settings unless its config says ``learned_reward=False``."""
    if spec.algo in ALGOS:
        return ALGOS[spec.algo]
    if spec.algo not in registry.names():
        known = sorted(set(ALGOS) | set(registry.names()))
        raise ConfigError(f"Unknown algorithm {spec.algo!r}; expected one of {known}.")
    parent = next((a for a in ALGOS.values() if a.discrete == spec.algo), None)
    if parent is not None:  # the first entry: star before star-sac, sac-true before td3-true
        return Algo(spec.algo, preference=parent.preference, fixed=parent.fixed,
                    regularized=parent.regularized, own_queries=parent.own_queries)  # fmt: skip
    cls = registry.get(spec.algo)
    learned = getattr(cls.default_config(), "learned_reward", True)
    return Algo(spec.algo, preference={} if learned else None)


def preference_config(spec: TrainSpec) -> PreferenceConfig | None:
    """The run's preference settings: the algorithm's, then the spec's; None for a run on the
    true reward.

    Raises:
        ConfigError: A setting given for a true-reward algorithm, one the algorithm fixes, or
            ``max_feedback=0`` (no labels) for a learned-reward one.
    """
    algo = algo_of(spec)
    given = dict(spec.preference)
    if algo.preference is None:
        if spec.teacher == "web":
            raise ConfigError(
                f"--teacher web: --algo {spec.algo} trains on the true reward and asks no "
                "preferences. Drop --teacher web, or pick a learned-reward algorithm."
            )
        if given:
            flags = ", ".join(flag(k) for k in given)
            raise ConfigError(
                f"{flags}: --algo {spec.algo} trains on the env's true reward, so preference "
                "settings would change nothing. Drop them, or pick a preference-based algorithm."
            )
        return None
    for name in algo.fixed:
        if name in given:
            raise ConfigError(
                f"{flag(name)}={given[name]}: --algo {spec.algo} is defined by {name}="
                f"{algo.preference[name]} (it is an ablation); use --algo star to set it."
            )
    if algo.own_queries and "sampler" in given:
        raise ConfigError(
            f"--sampler {given['sampler']}: --algo {spec.algo} chooses its queries itself (from "
            "the most recent episodes), so the env's sampler would change nothing. Drop it."
        )
    if given.get("max_feedback") == 0:
        raise ConfigError(
            f"--max-feedback 0: --algo {spec.algo} learns its reward from labels, and with none "
            "it would train on an untrained reward; expected >= 1 (or --algo sac-true for the "
            "true reward)."
        )
    # The agent runs the feedback schedule; the env asks only when the agent says so, and its
    # "recent" sampler looks back one interval of that schedule.
    every = given.pop("feedback_every", None) or schedule_for(spec.steps)["feedback_every"]
    settings = {**algo.preference, **given}
    if settings.get("sampler") == "recent" and settings.get("recent_window") is None:
        settings["recent_window"] = every
    return PreferenceConfig(**settings)


def schedule_for(steps: int) -> dict[str, int]:
    """PEBBLE's schedule scaled to a budget: 1000 random + 9000 pre-training steps and feedback
    every 5000 steps at 100k steps and beyond, proportionally less for smaller budgets.

    Example:
        >>> schedule_for(100_000)
        {'seed_steps': 1000, 'pretrain_steps': 9000, 'feedback_every': 5000}
        >>> schedule_for(20_000)
        {'seed_steps': 1000, 'pretrain_steps': 1000, 'feedback_every': 1000}
    """
    seed_steps = int(np.clip(steps // 20, 50, 1000))
    pretrain = int(np.clip(steps // 10 - seed_steps, 0, 9000))
    every = int(np.clip(steps // 20, 50, 5000))
    return {"seed_steps": seed_steps, "pretrain_steps": pretrain, "feedback_every": every}


def resolve(spec: TrainSpec, action_space: gym.Space) -> tuple[str, dict[str, Any]]:
    """The registered agent name and config overrides for ``spec`` on ``action_space``.

    Raises:
        ConfigError: No version of the algorithm for the action space.
    """
    algo = algo_of(spec)
    discrete = isinstance(action_space, gym.spaces.Discrete)
    name, overrides = algo.agent, dict(algo.overrides)
    if discrete and spec.algo in ALGOS:
        if algo.discrete is None:
            raise ConfigError(
                f"--algo {spec.algo}: no Discrete-action version; the env's action space "
                f"is {action_space}. Use one of "
                f"{sorted(k for k, v in ALGOS.items() if v.discrete)} or "
                f"{registry.algos_for('discrete')}."
            )
        name, overrides = algo.discrete, {}
    kind = "discrete" if discrete else "box"
    if kind not in getattr(registry.get(name), "action_space_kinds", (kind,)):
        raise ConfigError(
            f"--algo {spec.algo} ({name}) does not support {kind} actions "
            f"({action_space}); choose one of {registry.algos_for(kind)}."
        )
    return name, overrides


def agent_config(cls: type, spec: TrainSpec, overrides: dict[str, Any]) -> Any:
    """``cls.default_config()`` with the algorithm's overrides, the scaled schedule and every
    agent flag of ``spec`` applied.

    Raises:
        ConfigError: A flag the agent would ignore, with the reason.
    """
    cfg = cls.default_config()
    names = {f.name for f in fields(cfg)}
    sched = schedule_for(spec.steps)
    given = {
        "seed_steps": spec.agent.get("seed_steps"),
        "pretrain_steps": spec.agent.get("pretrain_steps"),
        "feedback_every": spec.preference.get("feedback_every"),
    }
    sched.update({k: v for k, v in given.items() if v is not None})
    if not getattr(cfg, "learned_reward", True):
        for name in ("pretrain_steps", "critic_warmup"):
            if spec.agent.get(name) is not None:
                raise ConfigError(
                    f"{flag(name)}={spec.agent[name]}: --algo {spec.algo} trains on the true "
                    "reward from the start, with no state-entropy pre-training and no first "
                    "feedback round, so the flag would change nothing. Drop it."
                )
        sched["pretrain_steps"] = 0
    upd = {k: v for k, v in {**sched, **overrides}.items() if k in names}
    if "queries_per_feedback" in names and "queries_per_feedback" in spec.preference:
        upd["queries_per_feedback"] = spec.preference["queries_per_feedback"]
    warmup = spec.agent.get("critic_warmup")
    if warmup is not None:
        if "critic_warmup" not in names:
            raise ConfigError(
                f"--critic-warmup={warmup}: applies to the continuous off-policy "
                f"agents (STAR, PEBBLE, ...); {cls.__name__} has no critic warm-up. Drop it."
            )
        upd["critic_warmup"] = warmup
    cfg = replace(cfg, **upd)
    cfg = with_star(cfg, spec, names)
    cfg = with_noise(cfg, spec)
    cfg = with_discount(cfg, spec)
    if spec.paper_scale and hasattr(cfg, "paper_scale"):
        cfg = cfg.paper_scale()
    if (spec.hidden or spec.batch) and hasattr(cfg, "scaled"):
        backbone = getattr(cfg, "td3", None) or cfg.dqn
        hidden = (spec.hidden,) * 2 if spec.hidden else backbone.hidden_sizes
        cfg = cfg.scaled(hidden, spec.batch or backbone.batch_size)
    return cfg


def saved_spec(config: dict[str, Any]) -> TrainSpec:
    """The :class:`TrainSpec` of a run, from the ``config.json`` it wrote (parsed).

    Raises:
        ConfigError: A ``config.json`` of another layout version.
    """
    version = config.get("format")
    if version != SPEC_FORMAT:
        raise ConfigError(
            f"config.json has layout version {version!r}; this pbrl-gym writes and resumes "
            f"version {SPEC_FORMAT}. Start the run again (or resume it with the pbrl-gym "
            "version that wrote it)."
        )
    values = dict(config["spec"])
    if values.get("teacher", "scripted") != "web":  # an earlier version kept them; unused
        defaults = {f.name: f.default for f in fields(TrainSpec) if f.name.startswith("label_")}
        values.update({k: d for k, d in defaults.items() if k in values})
    try:
        return TrainSpec(**values)
    except TypeError as exc:  # a field this version does not have
        raise ConfigError(
            f"config.json's spec does not fit this pbrl-gym's TrainSpec ({exc}); start the run "
            "again, or resume it with the pbrl-gym version that wrote it."
        ) from exc
