"""Neural networks of the agents: actors, critics and value nets of the continuous-control
agents, and the Q-networks of the discrete ones.

All actors work in the normalised action box ``[-1, 1]^act_dim``; agents map to and from the
environment's bounds (see :func:`agents.common.spaces.ActionScaler`).

Example:
    >>> import torch
    >>> q = TwinQ(obs_dim=3, act_dim=1, hidden_sizes=(32, 32))
    >>> q(torch.zeros(5, 3), torch.zeros(5, 1)).shape
    torch.Size([2, 5])
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from pbrl_gym.onednn import Linear

__all__ = [
    "ConvQNetwork",
    "QNetwork",
    "QNets",
    "mlp",
    "seeded_init",
    "TwinQ",
    "QNet",
    "ValueNet",
    "DeterministicActor",
    "TanhGaussianActor",
]


def mlp(in_dim: int, out_dim: int, hidden_sizes: Sequence[int]) -> nn.Sequential:
    """A ReLU multi-layer perceptron ``in_dim -> hidden_sizes... -> out_dim``.

    Its layers are :class:`pbrl_gym.onednn.Linear`: ``nn.Linear`` with the large CPU
    products on oneDNN."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden_sizes:
        layers += [Linear(last, width), nn.ReLU()]
        last = width
    layers.append(Linear(last, out_dim))
    return nn.Sequential(*layers)


class QNet(nn.Module):
    """A single state-action value network ``Q(s, a)``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden_sizes: Hidden layer widths.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, 1, hidden_sizes)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``obs: (B, obs_dim)``, ``act: (B, act_dim)`` -> ``(B,)``."""
        return self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)


class TwinQ(nn.Module):
    """The two critics ``Q_theta_1, Q_theta_2`` of TD3 and SAC (Eq. (4) of the STAR paper).

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden_sizes: Hidden layer widths of each critic.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.q1 = QNet(obs_dim, act_dim, hidden_sizes)
        self.q2 = QNet(obs_dim, act_dim, hidden_sizes)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``obs: (B, obs_dim)``, ``act: (B, act_dim)`` -> both critics, ``(2, B)``."""
        return torch.stack([self.q1(obs, act), self.q2(obs, act)])

    def min(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """The clipped double-Q estimate ``min_j Q_j(s, a)``, shape ``(B,)``."""
        return self.forward(obs, act).min(dim=0).values


class ValueNet(nn.Module):
    """A state value network ``V(s)``.

    Args:
        obs_dim: Observation size.
        hidden_sizes: Hidden layer widths.
    """

    def __init__(self, obs_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 1, hidden_sizes)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs: (B, obs_dim)`` -> ``(B,)``."""
        return self.net(obs).squeeze(-1)


class DeterministicActor(nn.Module):
    """TD3's deterministic policy ``pi_phi(s) = tanh(f(s))`` in ``[-1, 1]^act_dim``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden_sizes: Hidden layer widths.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, hidden_sizes)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs: (B, obs_dim)`` -> action ``(B, act_dim)``."""
        return torch.tanh(self.net(obs))


class TanhGaussianActor(nn.Module):
    """SAC's squashed Gaussian policy ``a = tanh(mu(s) + sigma(s) * z)``, ``z ~ N(0, I)``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        hidden_sizes: Hidden layer widths.
        log_std_bounds: Range the log standard deviation is squashed into.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int],
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
    ) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 2 * act_dim, hidden_sizes)
        self.log_std_bounds = log_std_bounds

    def forward(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample with the reparameterisation trick.

        Args:
            obs: ``(B, obs_dim)``.
            generator: Torch generator for the noise (explicit seeding).

        Returns:
            ``(action, log_prob, mean_action)`` with shapes ``(B, act_dim)``, ``(B,)``,
            ``(B, act_dim)``; ``log_prob`` includes the tanh change of variables.
        """
        mu, log_std = self.net(obs).chunk(2, dim=-1)
        lo, hi = self.log_std_bounds
        log_std = lo + 0.5 * (hi - lo) * (torch.tanh(log_std) + 1.0)
        std = log_std.exp()
        z = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        pre = mu + std * z
        action = torch.tanh(pre)
        log_prob = (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        # log(1 - tanh(x)^2) = 2 (log 2 - x - softplus(-2x)), numerically stable.
        log_prob = log_prob - (2 * (math.log(2) - pre - nn.functional.softplus(-2 * pre))).sum(-1)
        return action, log_prob, torch.tanh(mu)


def seeded_init(seed: int):
    """Context manager: build networks under ``torch.manual_seed(seed)`` without touching the
    caller's global RNG state (the state is forked and restored on exit).

    Example:
        >>> with seeded_init(0):
        ...     net = mlp(2, 1, (4,))
    """
    import contextlib

    @contextlib.contextmanager
    def _ctx():
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            yield

    return _ctx()


class QNetwork(nn.Module):
    """ReLU MLP ``Q(s, .)``: ``(B, obs_dim) -> (B, num_actions)``.

    Args:
        obs_dim: Length of an encoded observation.
        num_actions: Number of discrete actions.
        hidden_sizes: Hidden layer widths.

    Example:
        >>> QNetwork(3, 2, (8,))(torch.zeros(5, 3)).shape
        torch.Size([5, 2])
    """

    def __init__(self, obs_dim: int, num_actions: int, hidden_sizes: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, num_actions, hidden_sizes)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs: (B, obs_dim)`` -> ``(B, num_actions)``."""
        return self.net(obs)


class ConvQNetwork(nn.Module):
    """CNN ``Q(s, .)`` for ``(H, W, C)`` image observations passed flattened.

    3x3 same-padding convolutions (``channels``, default 32 then 64), then ReLU layers of
    ``hidden_sizes`` (default one of 256) on the flattened feature map; the input is the encoded
    observation ``(B, H * W * C)`` reshaped to ``(B, C, H, W)``.

    Args:
        image_shape: ``(H, W, C)`` of one observation.
        num_actions: Number of discrete actions.
        channels: Output channels of each convolution.
        hidden_sizes: Widths of the fully connected layers after them.

    Example:
        >>> ConvQNetwork((5, 5, 3), 8)(torch.zeros(2, 75)).shape
        torch.Size([2, 8])
        >>> ConvQNetwork((5, 5, 3), 8, channels=(16, 16, 16), hidden_sizes=())(
        ...     torch.zeros(2, 75)).shape
        torch.Size([2, 8])
    """

    def __init__(
        self,
        image_shape: Sequence[int],
        num_actions: int,
        channels: Sequence[int] = (32, 64),
        hidden_sizes: Sequence[int] = (256,),
    ) -> None:
        super().__init__()
        h, w, c = (int(x) for x in image_shape)
        self.image_shape = (h, w, c)
        layers: list[nn.Module] = []
        last = c
        for width in channels:
            layers += [nn.Conv2d(last, int(width), 3, padding=1), nn.ReLU()]
            last = int(width)
        layers.append(nn.Flatten())
        last *= h * w
        for width in hidden_sizes:
            layers += [Linear(last, int(width)), nn.ReLU()]
            last = int(width)
        layers.append(Linear(last, num_actions))
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs: (B, H * W * C)`` -> ``(B, num_actions)``."""
        x = obs.reshape(obs.shape[0], *self.image_shape).permute(0, 3, 1, 2)
        return self.net(x)


@dataclass
class QNets:
    """The online network Q_theta and its target copy.

    Example:
        >>> nets = QNets.build(2, 3, (8,), seed=0)
        >>> nets.q(torch.zeros(1, 2)).shape
        torch.Size([1, 3])
    """

    q: nn.Module
    target: nn.Module

    @classmethod
    def build(
        cls,
        obs_dim: int,
        num_actions: int,
        hidden_sizes: Sequence[int],
        seed: int,
        image_shape: Sequence[int] | None = None,
        conv: tuple[Sequence[int], Sequence[int]] = ((32, 64), (256,)),
    ) -> QNets:
        """Fresh networks, initialised from ``seed`` (the global torch RNG is left untouched).

        Args:
            obs_dim: Length of an encoded observation.
            num_actions: Number of discrete actions.
            hidden_sizes: Hidden widths of the MLP (unused by the CNN).
            seed: Initialisation seed.
            image_shape: ``(H, W, C)`` to build a :class:`ConvQNetwork` instead of an MLP.
            conv: The CNN's ``(channels, hidden_sizes)``.
        """
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            if image_shape is None:
                q: nn.Module = QNetwork(obs_dim, num_actions, hidden_sizes)
            else:
                q = ConvQNetwork(image_shape, num_actions, *conv)
        target = copy.deepcopy(q)
        for p in target.parameters():
            p.requires_grad_(False)
        return cls(q, target)
