"""The agent flags of ``pbrl-gym train`` that live inside an agent's sub-configs: STAR's
``--eta`` / ``--beta``, the TD3 exploration noises, and the discount settings. Each refuses a
flag that the chosen agent would ignore, with the reason.

Example:
    >>> from agents.spec import TrainSpec
    >>> from agents.td3 import TD3Config
    >>> from agents.agent_config import AgentConfig
    >>> cfg = with_discount(AgentConfig(td3=TD3Config()), TrainSpec(agent={"gamma": 0.9}))
    >>> cfg.td3.gamma
    0.9
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from pbrl_gym.errors import ConfigError

if TYPE_CHECKING:
    from agents.spec import TrainSpec

__all__ = ["flag", "with_discount", "with_noise", "with_star"]


def flag(name: str) -> str:
    """The command-line flag of a setting: ``"n_step"`` -> ``"--n-step"``."""
    return "--" + name.replace("_", "-")


def with_star(cfg: Any, spec: TrainSpec, names: set[str]) -> Any:
    """Apply ``--eta`` / ``--beta``; refused for an agent without STAR's regulariser."""
    eta, beta = spec.agent.get("eta"), spec.agent.get("beta")
    if eta is None and beta is None:
        return cfg
    star = getattr(cfg, "star", None)
    if star is not None:
        return replace(cfg, star=replace(
            star, eta=star.eta if eta is None else eta, beta=star.beta if beta is None else beta,
        ))  # fmt: skip
    if "eta" in names and getattr(cfg, "eta", 0) > 0:  # discrete STAR: Eq. (12)'s weight
        if beta is not None:
            raise ConfigError(
                f"--beta={beta}: the soft-maximum temperature applies to continuous STAR "
                "only; discrete agents back up a hard in-sample max (Eq. 11). Drop --beta."
            )
        return replace(cfg, eta=eta) if eta is not None else cfg
    given = "--eta" if eta is not None else "--beta"
    raise ConfigError(
        f"{given}: --algo {spec.algo} has no STAR policy regularisation "
        f"({'that is what it ablates' if spec.algo.startswith('star-no-') else 'it is not STAR'}),"
        " so the flag would change nothing. Drop it, or use --algo star."
    )


def with_noise(cfg: Any, spec: TrainSpec) -> Any:
    """Apply ``--exploration-noise`` / ``--pretrain-noise`` / ``--final-noise`` /
    ``--noise-exponent``; they exist for TD3 backbones only."""
    names = ("exploration_noise", "pretrain_noise", "final_noise", "noise_exponent")
    noise = {k: spec.agent[k] for k in names if spec.agent.get(k) is not None}
    if not noise:
        return cfg
    if getattr(cfg, "backbone", None) != "td3":
        flags = ", ".join(f"{flag(k)}={v}" for k, v in noise.items())
        raise ConfigError(
            f"{flags}: exploration noise applies to TD3-backbone algorithms (star, star-no-pmr, "
            f"star-no-pr, star-no-both, td3-true); --algo {spec.algo} explores by other means "
            "(SAC's entropy, epsilon-greedy). Drop the flag or pick a TD3-backbone algorithm."
        )
    if "pretrain_noise" in noise and not (cfg.learned_reward and cfg.pretrain_steps > 0):
        raise ConfigError(
            f"--pretrain-noise={noise['pretrain_noise']}: this run has no state-entropy "
            f"pre-training (--algo {spec.algo}, pretrain_steps={cfg.pretrain_steps}), so the flag "
            "would change nothing. Drop it, or pick a learned-reward algorithm with "
            "--pretrain-steps > 0."
        )
    if "final_noise" in noise and not cfg.learned_reward:
        raise ConfigError(
            f"--final-noise={noise['final_noise']}: --algo {spec.algo} trains on the true reward "
            "and has no label budget to spend, so the flag would change nothing. Drop it, or pick "
            "a learned-reward algorithm."
        )
    return replace(cfg, td3=replace(cfg.td3, **noise))


def with_discount(cfg: Any, spec: TrainSpec) -> Any:
    """Apply ``--gamma`` and ``--n-step`` (every backbone) and ``--double-q`` (DQN-based agents
    only)."""
    gamma, n_step, double_q = (spec.agent.get(k) for k in ("gamma", "n_step", "double_q"))
    if double_q and not hasattr(cfg, "dqn"):
        raise ConfigError(
            f"--double-q: Double DQN targets apply to the discrete agents (Discrete action "
            f"spaces); --algo {spec.algo} on this env is an actor-critic whose critics already "
            "take the minimum of two Q estimates. Drop --double-q."
        )
    changes: dict[str, Any] = {}
    for name in ("td3", "sac", "dqn"):
        sub = getattr(cfg, name, None)
        if sub is None:
            continue
        upd: dict[str, Any] = {} if gamma is None else {"gamma": gamma}
        if double_q is not None and name == "dqn":
            upd["double_q"] = bool(double_q)
        if n_step is not None:
            upd["n_step"] = n_step
        if upd:
            changes[name] = replace(sub, **upd)
    return replace(cfg, **changes) if changes else cfg
