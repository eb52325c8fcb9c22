"""Short learning tests: `pbrl-gym train` at its defaults learns Pendulum-v1 from preferences.

Random actions score -1116 +- 333 per episode on the final evaluation's reset seeds
(18000-18009, 5 x 10 episodes), so a 10-episode mean above the threshold of -600 is 5 standard
errors above random, which an agent whose reward, critic or actor update is broken does not
reach. At these settings seeds 1-4 of PEBBLE and STAR-sac reach -111 to -134, while seed 0 gives
-1531 (PEBBLE) and -653 (STAR-sac) (docs/results.md, "Pendulum at the defaults"), so each
algorithm trains seeds 1 and 2 and passes when either learns. STAR runs on its SAC backbone
(``star-sac``), PEBBLE's.
"""

from __future__ import annotations

import json

import pytest

from agents.spec import TrainSpec
from agents.train import train

THRESHOLD = -600.0


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["star-sac", "pebble"])
def test_pendulum_from_preferences_beats_random(algo, tmp_path):
    returns = []
    for seed in (1, 2):
        out = tmp_path / f"seed-{seed}"
        spec = TrainSpec(
            env="Pendulum-v1", algo=algo, steps=8000, seed=seed, out=str(out),
            eval_episodes=10, rerun=False, progress=False,
        )  # fmt: skip
        result = train(spec)
        assert result["labels"] == 100  # the default label budget, all spent
        assert json.loads((out / "config.json").read_text())["agent_config"]["normalize_reward"]
        returns.append(result["eval/return_true"])
        if returns[-1] > THRESHOLD:
            break
    assert max(returns) > THRESHOLD, f"{algo}: true returns {returns} on seeds 1, 2"
