"""A batched ensemble of reward networks trained from pairwise preferences.

Every member is an MLP ``[obs, act, absorbing] -> tanh(.)`` in ``[-1, 1]``; the members are one
:class:`~pbrl_gym.ensemble.EnsembleMLP` (stacked weight tensors with a leading member dimension,
one forward or backward pass for the whole ensemble, never a Python loop over members).

* Input normalisation (``PreferenceConfig.normalize_inputs``): every *unbounded* input feature
  (:attr:`~pbrl_gym.spaces.FeatureEncoder.unbounded`) is standardised by the mean and standard
  deviation (floored at ``1e-2``) of the labelled steps, refitted at each :meth:`RewardModel.train`
  call. Bounded features (images in ``[0, 1]``, one-hot codes) are left as they are.
* State-only rewards (``action_inputs=False``): the action features are multiplied by zero after
  normalisation, so the learned reward is a function of the observation only.
* SURF's options: ``crop_steps`` (temporal cropping) and ``pseudo_label_threshold`` (confident
  predictions on unlabelled pairs become labels, :func:`~pbrl_gym.losses.pseudo_label_loss`).
* Termination: a segment that reaches a terminal state is padded with an *absorbing state*
  (all-zero observation and action, absorbing flag 1) whose reward the model learns like any
  other step. Rewards handed to agents are the learned reward *minus the absorbing state's
  learned reward* (:meth:`RewardModel.predict`), so "the episode ended" is worth exactly 0.

See ``docs/reward-model.md`` and ``docs/termination.md`` for why.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pbrl_gym.config import PreferenceConfig
from pbrl_gym.ensemble import EnsembleMLP
from pbrl_gym.errors import ConfigError, FeedbackError, NonFiniteError, SpaceError, StoreError
from pbrl_gym.inference import EnsembleInference
from pbrl_gym.losses import pmr_loss, pseudo_label_loss
from pbrl_gym.pairs import PairBatch, step_features
from pbrl_gym.spaces import FeatureEncoder

__all__ = ["RewardModel", "step_features"]


_STD_FLOOR = 1e-2


class RewardModel:
    """The learned reward ``r_hat``: a reward ensemble, its optimiser, and fast inference.

    Before the first :meth:`train` call the predictions are those of the randomly initialised
    networks (shifted by the absorbing reward as for trained ones); they are never the true reward.

    Args:
        encoder: Turns raw observations/actions into features.
        config: The reward-ensemble settings of a :class:`~pbrl_gym.PreferenceConfig`
            (``ensemble_size``, ``reward_hidden_sizes``, ``margin``, ``reward_lr``, ...).
        seed: Seed of initial weights and batch shuffling.

    Example:
        >>> import gymnasium as gym
        >>> enc = FeatureEncoder(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Discrete(2))
        >>> cfg = PreferenceConfig(ensemble_size=2, reward_hidden_sizes=(8,))
        >>> model = RewardModel(enc, cfg, seed=0)
        >>> model.predict(np.zeros((4, 3)), np.array([0, 1, 0, 1])).shape
        (4,)
    """

    def __init__(
        self,
        encoder: FeatureEncoder,
        config: PreferenceConfig | None = None,
        seed: int | None = None,
    ) -> None:
        self.encoder = encoder
        self.config = config or PreferenceConfig()
        self.in_dim = encoder.obs_dim + encoder.act_dim + 1
        self._gen = torch.Generator().manual_seed(
            int(seed) if seed is not None else int(np.random.SeedSequence().entropy % 2**63)
        )
        self.net = EnsembleMLP(
            self.in_dim, self.config.reward_hidden_sizes, self.config.ensemble_size, self._gen
        )
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.config.reward_lr)
        self.num_updates = 0
        self.input_mean = np.zeros(self.in_dim, np.float32)
        """Per-feature shift of the inputs (zeros until the first normalised training call)."""
        self.input_std = np.ones(self.in_dim, np.float32)
        """Per-feature scale of the inputs (ones until the first normalised training call)."""
        self._input_mask = np.ones(self.in_dim, np.float32)
        if not self.config.action_inputs:
            self._input_mask[encoder.obs_dim : encoder.obs_dim + encoder.act_dim] = 0.0
        self._refresh_cache()

    # ------------------------------------------------------------------ inference
    def _refresh_cache(self) -> None:
        """Copy weights and input statistics to the NumPy inference path."""
        with torch.no_grad():
            w = [w.detach().numpy().copy() for w in self.net.weights]
            b = [b.detach().numpy().copy() for b in self.net.biases]
        self._inference = EnsembleInference(w, b, self.input_mean, self.input_std, self._input_mask)
        self._absorbing_reward = self._inference.absorbing_reward  # (M,)

    def _members_np(self, x: np.ndarray) -> np.ndarray:
        """``x: (N, D)`` float32 -> raw member rewards ``(M, N)``."""
        return self._inference.members(x)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw member rewards of unnormalised features ``x: (M, N, D)`` or ``(N, D)``.

        Absorbing steps stay at zero normalised features (and flag 1), as they are unnormalised.
        """
        z = (x - torch.from_numpy(self.input_mean)) / torch.from_numpy(self.input_std)
        z = z * torch.from_numpy(self._input_mask)
        flag = x[..., -1:]
        return self.net(torch.cat((z[..., :-1] * (1.0 - flag), flag), dim=-1))

    def _fit_normalizer(self, x0: torch.Tensor, x1: torch.Tensor) -> None:
        """Set the input statistics from the non-absorbing steps of segments ``x0``, ``x1``."""
        x = torch.cat((x0, x1)).reshape(-1, self.in_dim)
        x = x[x[:, -1] == 0]
        if x.shape[0] < 2:
            return
        keep = torch.from_numpy(np.append(self.encoder.unbounded, False))  # not the flag
        mean = torch.where(keep, x.mean(0), 0.0)
        std = torch.where(keep, x.std(0).clamp_min(_STD_FLOOR), 1.0)
        self.input_mean = mean.numpy().astype(np.float32)
        self.input_std = std.numpy().astype(np.float32)

    @property
    def absorbing_reward(self) -> np.ndarray:
        """``(M,)`` raw learned reward of the absorbing state for each member."""
        return self._absorbing_reward.copy()

    def member_rewards(self, x: np.ndarray) -> np.ndarray:
        """Shifted rewards of each member for step features ``x: (N, D)`` -> ``(M, N)``."""
        return self._inference.member_rewards(np.asarray(x, dtype=np.float32))

    def reference_member_rewards(self, x: np.ndarray) -> np.ndarray:
        """Shifted member rewards of step features ``x: (N, D)`` by the torch model -> ``(M, N)``.

        The reference that the NumPy path (:meth:`member_rewards`) reproduces to float32 rounding.
        """
        absorbing = torch.zeros(1, self.in_dim)
        absorbing[0, -1] = 1.0
        with torch.inference_mode():
            r = self._forward(torch.from_numpy(np.asarray(x, dtype=np.float32)))
            return (r - self._forward(absorbing)).numpy()

    def predict_features(
        self, obs_feat: np.ndarray, act_feat: np.ndarray, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Learned reward from encoded features ``(B, obs_dim)``, ``(B, act_dim)`` -> ``(B,)``."""
        if obs_feat.shape[0] == 1 and not return_std:
            return np.array([self._inference.step_reward(obs_feat[0], act_feat[0])], np.float32)
        return self._inference.mean_rewards(obs_feat, act_feat, return_std)

    def step_reward(self, obs_feat: np.ndarray, act_feat: np.ndarray) -> float:
        """Learned reward of one step from its features ``(obs_dim,)``, ``(act_dim,)``.

        The wrappers' per-step path (:meth:`~pbrl_gym.inference.EnsembleInference.step_reward`).
        """
        return self._inference.step_reward(obs_feat, act_feat)

    def pair_rewards(self, batch: PairBatch) -> tuple[np.ndarray, np.ndarray]:
        """Learned reward (ensemble mean) of every step of both segments of a query batch.

        Args:
            batch: A :class:`~pbrl_gym.PairBatch` (its arrays are already encoded features,
                so use this rather than :meth:`relabel`, which takes raw observations).

        Returns:
            ``(r0, r1)``, each ``(n, T)`` float32; absorbing steps get 0 (the absorbing
            state's reward).
        """
        x0, x1 = batch.features()
        n, t, d = x0.shape
        r0 = self.member_rewards(x0.reshape(n * t, d)).mean(0).reshape(n, t)
        r1 = self.member_rewards(x1.reshape(n * t, d)).mean(0).reshape(n, t)
        return r0.astype(np.float32), r1.astype(np.float32)

    def predict(
        self, obs: Any, act: Any, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Learned reward (ensemble mean) of a batch of raw observations and actions.

        Args:
            obs: ``(B, *obs_shape)`` (or a dict of such arrays for Dict spaces, ``(B,)`` ints for
                Discrete).
            act: ``(B, *act_shape)`` or ``(B,)`` ints for Discrete actions.
            return_std: Also return the ensemble standard deviation.

        Returns:
            ``(B,)`` float32 rewards, or ``(mean, std)``.
        """
        o, a = self._encode_pairs(obs, act, "predict")
        return self.predict_features(o, a, return_std)

    def relabel(self, obs: Any, act: Any, chunk_size: int = 1024) -> np.ndarray:
        """Learned rewards for a whole replay buffer, in chunks (multi-threaded BLAS).

        Args:
            obs: ``(N, *obs_shape)`` raw observations (dict of arrays for Dict spaces).
            act: ``(N, *act_shape)`` raw actions.
            chunk_size: Transitions per forward pass.

        Returns:
            ``(N,)`` float32 learned rewards, equal to :meth:`predict` up to float rounding.
        """
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise SpaceError(f"RewardModel.relabel: expected chunk_size >= 1; got {chunk_size!r}")
        o, a = self._encode_pairs(obs, act, "relabel")
        return self._inference.relabel(o, a, chunk_size)

    def _encode_pairs(self, obs: Any, act: Any, who: str) -> tuple[np.ndarray, np.ndarray]:
        o, a = self.encoder.encode_obs(obs), self.encoder.encode_act(act)
        if o.shape[0] != a.shape[0]:
            raise SpaceError(
                f"RewardModel.{who}: expected as many actions as observations; got "
                f"{o.shape[0]} observations and {a.shape[0]} actions"
            )
        return o, a

    # ------------------------------------------------------------------ training
    @torch.enable_grad()
    def train(
        self,
        pairs: PairBatch,
        epochs: int | None = None,
        unlabelled: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict[str, float]:
        """Fit the ensemble to labelled preference pairs with the PMR loss (Eq. (6)).

        Each member draws its own permutation of the pairs every epoch; all members step together
        in one batched pass. Training stops early once an epoch's accuracy exceeds
        ``config.early_stop_accuracy``. With ``config.normalize_inputs`` the input statistics
        are first refitted to the non-absorbing steps of ``pairs``. With ``config.crop_steps``
        every segment is temporally cropped at each step; with ``config.pseudo_label_threshold``
        each step also trains on a batch of ``unlabelled`` pairs, each member on its own
        confident predictions of the whole segments (SURF).

        Args:
            pairs: Labelled pairs (no NaN label).
            epochs: Overrides ``config.reward_updates``.
            unlabelled: ``(x0, x1)``, each ``(U, T, D)``: step features of unlabelled segment
                pairs for pseudo-labelling. Required when ``config.pseudo_label_threshold`` is
                set; ignored otherwise.

        Returns:
            ``loss`` (mean per member, last epoch), ``accuracy`` (training accuracy on decided
            labels, last epoch) and ``epochs`` run; when pseudo-labelling, also
            ``pseudo_labelled``, the share of unlabelled pairs that got a label in the last epoch.

        Raises:
            FeedbackError: (a ``ValueError``) No pairs, an unlabelled pair, or misshapen
                ``unlabelled`` pairs.
            ConfigError: (a ``ValueError``) ``crop_steps`` not shorter than the segments, or
                no ``unlabelled`` pairs while ``config.pseudo_label_threshold`` is set.
        """
        n = len(pairs)
        if n == 0:
            raise FeedbackError("RewardModel.train needs at least one preference pair; got 0")
        if np.isnan(pairs.labels).any():
            raise FeedbackError(
                "RewardModel.train: every pair needs a label; got "
                f"{int(np.isnan(pairs.labels).sum())} unlabelled (NaN) of {n}"
            )
        x0, x1 = (torch.from_numpy(x) for x in pairs.features())
        labels = torch.from_numpy(pairs.labels.astype(np.float32))
        cfg = self.config
        m = cfg.ensemble_size
        epochs = cfg.reward_updates if epochs is None else int(epochs)
        t = x0.shape[1]
        if cfg.crop_steps >= t:
            raise ConfigError(
                f"RewardModel.train: crop_steps={cfg.crop_steps} leaves nothing of segments of "
                f"{t} steps; use crop_steps < {t}"
            )
        semi = cfg.pseudo_label_threshold is not None
        if semi:
            u0, u1 = self._check_unlabelled(unlabelled, t)
        loss_sum = acc_sum = kept_sum = 0.0
        ran = 0
        if cfg.normalize_inputs:
            self._fit_normalizer(x0, x1)
        self.net.train()
        for epoch in range(epochs):
            perm = torch.argsort(torch.rand(m, n, generator=self._gen), dim=1)
            loss_sum = kept_sum = 0.0
            correct_sum = 0.0
            decided = 0.0
            batches = 0
            for start in range(0, n, cfg.reward_batch_size):
                idx = perm[:, start : start + cfg.reward_batch_size]  # (M, b)
                s0, s1 = self._step_rewards(x0[idx]), self._step_rewards(x1[idx])
                r0, r1 = self._cropped_returns(s0), self._cropped_returns(s1)
                loss, info = pmr_loss(r0, r1, labels[idx], cfg.margin)
                total = loss
                if semi:
                    u_loss, kept = self._pseudo_label_step(u0, u1)
                    total = loss + cfg.pseudo_label_weight * u_loss
                    kept_sum += kept
                self.optimizer.zero_grad(set_to_none=True)
                (total * m).backward()
                self.optimizer.step()
                loss_sum += float(loss.detach())
                c = info["correct"]
                valid = ~torch.isnan(c)
                correct_sum += float(c[valid].sum())
                decided += float(valid.sum())
                batches += 1
                self.num_updates += 1
            loss_sum /= batches
            acc_sum = correct_sum / decided if decided else float("nan")
            ran = epoch + 1
            if (
                cfg.early_stop_accuracy is not None
                and decided
                and acc_sum > cfg.early_stop_accuracy
            ):
                break
        self.net.eval()
        self._refresh_cache()
        out = {"loss": loss_sum, "accuracy": acc_sum, "epochs": float(ran)}
        if semi:
            out["pseudo_labelled"] = kept_sum / batches
        return out

    def _step_rewards(self, x: torch.Tensor) -> torch.Tensor:
        """Member rewards of every step of segments ``x: (M, b, T, D)`` -> ``(M, b, T)``."""
        m, b, t, d = x.shape
        return self._forward(x.reshape(m, b * t, d)).reshape(m, b, t)

    def _cropped_returns(self, steps: torch.Tensor) -> torch.Tensor:
        """Segment returns ``(M, b)`` of step rewards ``(M, b, T)``; with ``config.crop_steps``
        each segment is summed over its own random window of ``T - crop_steps`` steps."""
        if self.config.crop_steps:
            steps = steps * self._crop_mask(*steps.shape)
        return steps.sum(-1)

    def _crop_mask(self, m: int, b: int, t: int) -> torch.Tensor:
        """``(M, b, T)`` 0/1 mask of a ``T - crop_steps`` window at a random offset per row."""
        crop = self.config.crop_steps
        offset = torch.randint(0, crop + 1, (m, b, 1), generator=self._gen)
        steps = torch.arange(t)
        return ((steps >= offset) & (steps < offset + (t - crop))).float()

    def _pseudo_label_step(self, u0: torch.Tensor, u1: torch.Tensor) -> tuple[torch.Tensor, float]:
        """Pseudo-label loss of one random batch of unlabelled pairs, and the share kept."""
        cfg = self.config
        m = cfg.ensemble_size
        pick = torch.randint(0, u0.shape[0], (m, cfg.unlabelled_batch_size), generator=self._gen)
        s0, s1 = self._step_rewards(u0[pick]), self._step_rewards(u1[pick])
        r0, r1 = self._cropped_returns(s0), self._cropped_returns(s1)
        teacher = s1.sum(-1) - s0.sum(-1)  # labels from the whole segments
        loss, info = pseudo_label_loss(r0, r1, teacher, cfg.pseudo_label_threshold)
        return loss, float(info["kept"].mean())

    def _check_unlabelled(
        self, unlabelled: tuple[np.ndarray, np.ndarray] | None, t: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if unlabelled is None:
            raise ConfigError(
                "RewardModel.train: config.pseudo_label_threshold is set, so it needs "
                "unlabelled=(x0, x1) segment pairs to pseudo-label; got None"
            )
        u0, u1 = (torch.as_tensor(np.asarray(u, np.float32)) for u in unlabelled)
        want = (t, self.in_dim)
        if u0.dim() != 3 or u0.shape != u1.shape or tuple(u0.shape[1:]) != want or not len(u0):
            raise FeedbackError(
                f"RewardModel.train: unlabelled pairs must be two (U, {t}, {self.in_dim}) "
                f"tensors with U >= 1; got shapes {tuple(u0.shape)} and {tuple(u1.shape)}"
            )
        return u0, u1

    def differentiable_reward(self, x: torch.Tensor) -> torch.Tensor:
        """Ensemble-mean learned reward of step features ``x: (N, D)`` -> ``(N,)``, with
        gradients to the ensemble's weights (for losses outside :meth:`train`, such as MRN's
        outer loss); equal to :meth:`predict_features` up to float rounding."""
        absorbing = torch.zeros(1, self.in_dim, dtype=x.dtype)
        absorbing[0, -1] = 1.0
        return (self._forward(x) - self._forward(absorbing)).mean(0)

    def step_on(self, loss: torch.Tensor) -> float:
        """One optimiser step of the ensemble on an external differentiable ``loss`` (e.g.
        built from :meth:`differentiable_reward`), then the inference cache is refreshed.

        Returns:
            The norm of ``loss``'s gradient over all the ensemble's weights.

        Raises:
            NonFiniteError: (a ``FloatingPointError``) If the loss or its gradient holds NaN
                or inf; the weights are left unchanged (a step would turn every learned reward
                into NaN).
        """
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grads = [p.grad for p in self.net.parameters() if p.grad is not None]
        norms = torch.stack(torch._foreach_norm(grads)) if grads else torch.zeros(1)
        if not (torch.isfinite(loss).all() and torch.isfinite(norms).all()):
            self.optimizer.zero_grad(set_to_none=True)
            raise NonFiniteError(
                f"RewardModel.step_on: expected a finite loss and gradient; got loss "
                f"{float(loss.detach().sum())} and non-finite gradients in "
                f"{int((~torch.isfinite(norms)).sum())} of {len(grads)} weight tensors. The "
                "reward model is left unchanged."
            )
        self.optimizer.step()
        self.num_updates += 1
        self._refresh_cache()
        return float(torch.linalg.vector_norm(norms))

    @torch.no_grad()
    def pair_probabilities(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """Each member's ``P[sigma1 > sigma0]`` for segments ``(N, T, D)`` -> ``(M, N)``."""
        n, t, d = x0.shape
        r0 = self._members_np(x0.reshape(n * t, d)).reshape(-1, n, t).sum(-1)
        r1 = self._members_np(x1.reshape(n * t, d)).reshape(-1, n, t).sum(-1)
        return 0.5 * (1.0 + np.tanh(0.5 * (r1 - r0)))  # the logistic function, no overflow

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Weights, input statistics, optimiser state, generator state and update count."""
        return {
            "net": self.net.state_dict(),
            "input_mean": self.input_mean.copy(),
            "input_std": self.input_std.copy(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self._gen.get_state(),
            "num_updates": self.num_updates,
            "action_inputs": bool(self.config.action_inputs),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        Raises:
            StoreError: If the saved networks have other shapes (another env's features, or
                another ensemble size or width), or were trained with other ``action_inputs``.
        """
        mine = {k: tuple(v.shape) for k, v in self.net.state_dict().items()}
        saved = {k: tuple(v.shape) for k, v in state["net"].items()}
        if saved != mine:
            raise StoreError(
                f"RewardModel.load_state_dict: the saved ensemble's weights have shapes {saved}; "
                f"this model's are {mine} ({self.in_dim} features per step, "
                f"{self.config.ensemble_size} members, hidden {self.config.reward_hidden_sizes})."
                " Load it into an env with the same spaces and reward settings."
            )
        saved_inputs = state.get("action_inputs", self.config.action_inputs)  # older states
        if bool(saved_inputs) != bool(self.config.action_inputs):
            raise StoreError(
                f"RewardModel.load_state_dict: the saved model was trained with "
                f"action_inputs={saved_inputs}; this one has action_inputs="
                f"{self.config.action_inputs}, and would read the actions differently. Load it "
                "with the same action_inputs."
            )
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._gen.set_state(state["generator"])
        self.num_updates = int(state["num_updates"])
        self.input_mean = np.asarray(state["input_mean"], np.float32).copy()
        self.input_std = np.asarray(state["input_std"], np.float32).copy()
        self._refresh_cache()
