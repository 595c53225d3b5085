r"""Lagrangian constrained RL on ``info["cost"]``: PPO-Lagrangian and SAC-Lagrangian.

The constrained problem of safe RL (Altman 1999; Ray et al. 2019, "Benchmarking
Safe Exploration in Deep Reinforcement Learning", Sec. 2 and 5):

.. math::

    \max_\pi J_r(\pi) \quad \text{s.t.} \quad J_c(\pi) = \mathbb{E}_\pi\Big[\sum_t c_t\Big] \le d,

with ``c_t = info["cost"]`` of each step as the env reports it (``1.0`` on a
step that ends outside the constraint set, the textbook's ``h(x) < 0``; behind
a shield, the cost of the executed, filtered step) and the **cost limit d in
expected cost per episode** (undiscounted: for these envs, violating steps per
episode; ``d = 0`` asks for none). Its Lagrangian ``L(pi, lambda) = J_r -
lambda (J_c - d)`` is solved by descent-ascent: the policy ascends ``L`` for
the current multiplier and the multiplier follows projected gradient ascent on
``J_c - d``,

.. math::

    \lambda \leftarrow \max\big(0,\; \lambda + \eta\,(\hat J_c - d)\big),

``\hat J_c`` the mean cost of the training episodes that ended since the last
update (none ended: no update), ``eta`` the hyperparameter ``lambda_lr`` and the
start ``lagrangian_multiplier_init`` (OmniSafe's names; Stooke et al. 2020's PID
form is not implemented). The multiplier rises while episodes cost more than
``d`` and falls back to exactly 0 once they cost less.

* :class:`PPOLagrangian` (Ray et al.'s PPO-Lagrangian, OmniSafe's ``PPOLag``):
  a separate cost value network ``V_c`` (the policy's value-net layout) fitted
  to the cost's TD(lambda) returns, GAE on the cost for ``A_c`` (SB3's own
  :meth:`~stable_baselines3.common.buffers.RolloutBuffer.compute_returns_and_advantage`
  on the costs), and PPO's clipped surrogate on ``(A_r - lambda A_c) / (1 +
  lambda)``, so the policy loss is ``-(A_r - lambda A_c) / (1 + lambda)`` times
  the clipped ratio. As in OmniSafe, ``A_r`` is standardised and ``A_c`` centred
  over the rollout before they are combined (``normalize_advantage``).
* :class:`SACLagrangian` (OmniSafe's ``SACLag``): one cost Q-critic ``Q_c`` with
  a Polyak target, fitted to ``c + gamma (1 - done) Q_c'(s', a')`` with ``a' ~
  pi(s')`` (no entropy term: the cost is not softened), and the actor loss
  ``alpha log pi(a|s) - min_i Q_r,i(s, a) + lambda Q_c(s, a)``, ``a ~ pi(s)``.

Both are SB3 subclasses: SB3's ``train`` runs unchanged and the cost enters
through the advantages (PPO) or one extra gradient term (SAC), so the algorithms
keep every SB3 option. They save and load as SB3 models (the cost critic, its
optimiser and the multiplier are in ``model.zip``). The multiplier is logged as
``train/lagrange_multiplier`` (SB3 logger, TensorBoard), and
:class:`LagrangeLog` writes every update to ``lagrangian.csv`` of a run folder.
"""

from __future__ import annotations

import copy
import csv
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.preprocessing import preprocess_obs
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import MaybeCallback
from stable_baselines3.common.utils import obs_as_tensor, polyak_update, update_learning_rate
from stable_baselines3.common.vec_env import VecNormalize

from safe_envs.errors import ConfigurationError, check_range
from train.buffers import ExecutedActionReplayBuffer

__all__ = [
    "LAGRANGE_FIELDS",
    "CostReplayBuffer",
    "ExecutedActionCostReplayBuffer",
    "LagrangeLog",
    "PPOLagrangian",
    "SACLagrangian",
    "update_multiplier",
]

#: the columns of ``lagrangian.csv``: one row per multiplier update
LAGRANGE_FIELDS = ["timestep", "episodes", "episode_cost", "cost_limit", "lagrange_multiplier"]


def update_multiplier(value: float, episode_cost: float, cost_limit: float, lr: float) -> float:
    """One projected gradient-ascent step ``max(0, lambda + lr (J_c - d))``."""
    return max(0.0, value + lr * (episode_cost - cost_limit))


def _step_cost(info: dict[str, Any]) -> float:
    try:
        return float(info["cost"])
    except KeyError:
        raise ConfigurationError(
            "a Lagrangian algorithm needs info['cost'] from every step; this env's info has "
            f"only {sorted(info)}"
        ) from None


class _LagrangianMixin:
    """The multiplier, the episode costs it is updated on, and their bookkeeping."""

    cost_limit: float
    lambda_lr: float
    lagrange_multiplier: float
    num_timesteps: int
    logger: Any

    def _check_lagrange(self, cost_limit: float, init: float, lr: float) -> None:
        self.cost_limit = check_range("cost_limit", cost_limit, 0.0)
        self.lagrange_multiplier = check_range("lagrangian_multiplier_init", init, 0.0)
        self.lagrangian_multiplier_init = self.lagrange_multiplier
        self.lambda_lr = check_range("lambda_lr", lr, 0.0)
        self._reset_episode_costs()

    def _reset_episode_costs(self) -> None:
        self._episode_costs: list[float] = []  # ended since the last multiplier update
        self._running_costs: np.ndarray | None = None
        self.lagrange_updates: list[dict[str, float]] = []  # what LagrangeLog writes

    def _track_costs(self, costs: np.ndarray, dones: np.ndarray) -> None:
        if self._running_costs is None or self._running_costs.shape != costs.shape:
            self._running_costs = np.zeros_like(costs)
        self._running_costs += costs
        for i in np.flatnonzero(dones):
            self._episode_costs.append(float(self._running_costs[i]))
            self._running_costs[i] = 0.0

    def _update_lagrange_multiplier(self) -> None:
        """The ascent step on the episodes that ended since the last one (none: no step)."""
        if self._episode_costs:
            mean = float(np.mean(self._episode_costs))
            self.lagrange_multiplier = update_multiplier(
                self.lagrange_multiplier, mean, self.cost_limit, self.lambda_lr
            )
            self.lagrange_updates.append(
                {
                    "timestep": int(self.num_timesteps),
                    "episodes": len(self._episode_costs),
                    "episode_cost": mean,
                    "cost_limit": self.cost_limit,
                    "lagrange_multiplier": self.lagrange_multiplier,
                }
            )
            self.logger.record("rollout/ep_cost_mean", mean)
            self._episode_costs = []
        self.logger.record("train/lagrange_multiplier", self.lagrange_multiplier)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),  # type: ignore[misc]
            "_episode_costs",
            "_running_costs",
            "lagrange_updates",
        ]

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """The user's callbacks after :class:`_CostHook`, which reads each step's cost."""
        inner = super()._init_callback(callback, progress_bar)  # type: ignore[misc]
        hook = CallbackList([_CostHook(), inner])
        hook.init_callback(self)  # type: ignore[arg-type]
        return hook


class _CostHook(BaseCallback):
    """Read ``info["cost"]`` of every training step (SB3 hands callbacks the step's locals)."""

    def _on_step(self) -> bool:
        model: Any = self.model
        costs = np.array([_step_cost(info) for info in self.locals["infos"]], dtype=np.float64)
        dones = np.asarray(self.locals["dones"])
        model._track_costs(costs, dones)
        if isinstance(model, PPOLagrangian):
            model._record_step_cost(self.locals, costs)
        return True

    def _on_rollout_end(self) -> None:
        if isinstance(self.model, PPOLagrangian):
            self.model._finish_cost_rollout(self.locals)


class _CostValueNet(th.nn.Module):
    """``V_c(s)``: an MLP on the (preprocessed, flattened) observation."""

    def __init__(self, observation_space: Any, net_arch: list[int], activation_fn: Any) -> None:
        super().__init__()
        self.observation_space = observation_space
        n_in = int(np.prod(observation_space.shape))
        self.net = th.nn.Sequential(*create_mlp(n_in, 1, net_arch, activation_fn))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        x: Any = preprocess_obs(obs, self.observation_space)
        x = x.float()
        return self.net(x.reshape(x.shape[0], -1))


class PPOLagrangian(_LagrangianMixin, PPO):
    """PPO-Lagrangian: PPO on ``(A_r - lambda A_c) / (1 + lambda)`` with a cost critic.

    Args (besides :class:`stable_baselines3.PPO`'s):
        cost_limit: ``d``, expected cost per episode (``>= 0``).
        lagrangian_multiplier_init: ``lambda`` at the start (``>= 0``).
        lambda_lr: ``eta`` of the multiplier's ascent step, once per rollout.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = 0.0,
        lagrangian_multiplier_init: float = 0.001,
        lambda_lr: float = 0.035,
        **kwargs: Any,
    ) -> None:
        self._check_lagrange(cost_limit, lagrangian_multiplier_init, lambda_lr)
        super().__init__(policy, env, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        arch = self.policy.net_arch
        vf_arch = list(arch.get("vf", [64, 64]) if isinstance(arch, dict) else arch)
        self.cost_value_net = _CostValueNet(
            self.observation_space, vf_arch, self.policy.activation_fn
        ).to(self.device)
        self.cost_optimizer = th.optim.Adam(
            self.cost_value_net.parameters(), lr=self.lr_schedule(1)
        )
        shape = (self.n_steps, self.n_envs)
        self._rollout_costs = np.zeros(shape, dtype=np.float32)
        self._rollout_cost_values = np.zeros(shape, dtype=np.float32)
        self._cost_advantages = np.zeros(shape, dtype=np.float32)
        self._cost_returns = np.zeros(shape, dtype=np.float32)

    def cost_value(self, obs: th.Tensor) -> th.Tensor:
        """``V_c(obs)``, shape ``(batch,)``."""
        return self.cost_value_net(obs).flatten()

    def _record_step_cost(self, local: dict[str, Any], costs: np.ndarray) -> None:
        """Store this step's cost and ``V_c(s_t)``; a time-limit end bootstraps ``V_c`` too."""
        pos = local["rollout_buffer"].pos
        infos, dones = local["infos"], local["dones"]
        costs = costs.copy()
        with th.no_grad():
            values = self.cost_value(local["obs_tensor"]).cpu().numpy()
            for i, done in enumerate(dones):  # as SB3 bootstraps the reward
                # (https://github.com/DLR-RM/stable-baselines3/issues/633)
                terminal = infos[i].get("terminal_observation")
                if done and terminal is not None and infos[i].get("TimeLimit.truncated", False):
                    obs = self.policy.obs_to_tensor(terminal)[0]
                    costs[i] += self.gamma * float(self.cost_value(obs)[0])  # type: ignore[arg-type]
        self._rollout_costs[pos] = costs
        self._rollout_cost_values[pos] = values

    def _finish_cost_rollout(self, local: dict[str, Any]) -> None:
        """GAE on the cost: SB3's own computation on a copy of the buffer holding the costs."""
        buffer = local["rollout_buffer"]
        with th.no_grad():
            last = self.cost_value(obs_as_tensor(local["new_obs"], self.device))  # type: ignore[arg-type]
        cost_buffer = copy.copy(buffer)  # shares episode_starts; the arrays below are its own
        cost_buffer.rewards = self._rollout_costs.copy()
        cost_buffer.values = self._rollout_cost_values.copy()
        cost_buffer.advantages = np.zeros_like(self._rollout_costs)
        cost_buffer.compute_returns_and_advantage(last_values=last, dones=local["dones"])
        self._cost_advantages = cost_buffer.advantages
        self._cost_returns = cost_buffer.returns

    def train(self) -> None:
        """Multiplier step, PPO on the combined advantage, then the cost critic's fit."""
        self._update_lagrange_multiplier()
        lam = self.lagrange_multiplier
        buffer = self.rollout_buffer
        adv_r, adv_c = buffer.advantages, self._cost_advantages
        if self.normalize_advantage and adv_r.size > 1:
            adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
            adv_c = adv_c - adv_c.mean()
        buffer.advantages = ((adv_r - lam * adv_c) / (1.0 + lam)).astype(np.float32)
        normalize, self.normalize_advantage = self.normalize_advantage, False  # done above
        try:
            super().train()
        finally:
            self.normalize_advantage = normalize
        self._train_cost_value()

    def _train_cost_value(self) -> None:
        """``n_epochs`` passes of minibatch MSE on the cost returns (SB3's buffer order)."""
        buffer = self.rollout_buffer
        # SB3's get() (in PPO.train) flattened the buffer to (n_steps * n_envs, ...), env-major
        flat = (
            buffer.observations
            if buffer.generator_ready
            else buffer.swap_and_flatten(buffer.observations)
        )
        obs = th.as_tensor(flat, device=self.device)
        target = th.as_tensor(buffer.swap_and_flatten(self._cost_returns), device=self.device)
        target = target.flatten()
        update_learning_rate(
            self.cost_optimizer, self.lr_schedule(self._current_progress_remaining)
        )
        losses = []
        for _ in range(self.n_epochs):
            for batch in th.randperm(len(target)).split(self.batch_size):
                loss = F.mse_loss(self.cost_value(obs[batch]), target[batch])
                self.cost_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.cost_value_net.parameters(), self.max_grad_norm)
                self.cost_optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "cost_value_net", "cost_optimizer"], variables

    def _excluded_save_params(self) -> list[str]:
        rollout = ["_rollout_costs", "_rollout_cost_values", "_cost_advantages", "_cost_returns"]
        return [*super()._excluded_save_params(), *rollout]


class CostReplayBuffer(ReplayBuffer):
    """A replay buffer that also stores each transition's ``info["cost"]``.

    :meth:`sample` returns SB3's samples and keeps the batch and its costs in
    ``last_sample`` and ``last_costs`` (shape ``(batch, 1)``), the batch SAC's
    gradient step is using.
    """

    def __init__(self, buffer_size: int, observation_space: Any, action_space: Any,
                 *args: Any, **kwargs: Any) -> None:  # fmt: skip
        super().__init__(buffer_size, observation_space, action_space, *args, **kwargs)
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.last_sample: Any = None
        self.last_costs: th.Tensor | None = None

    def add(self, obs: Any, next_obs: Any, action: Any, reward: Any, done: Any,
            infos: list[dict[str, Any]]) -> None:  # fmt: skip
        """Store the transition and its cost."""
        self.costs[self.pos] = np.array([_step_cost(info) for info in infos], dtype=np.float32)
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> Any:
        # SB3 draws the env index of each sample inside _get_samples (its first random draw);
        # the same draw is replayed from the same generator state for the costs
        state = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)
        after = np.random.get_state()
        np.random.set_state(state)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        np.random.set_state(after)
        self.last_sample = samples
        self.last_costs = self.to_torch(self.costs[batch_inds, env_indices].reshape(-1, 1))
        return samples


class ExecutedActionCostReplayBuffer(ExecutedActionReplayBuffer, CostReplayBuffer):
    """:class:`~train.buffers.ExecutedActionReplayBuffer` with the costs.

    What ``sac_lag`` uses with the shield option ``buffer_action:executed``.
    """


class SACLagrangian(_LagrangianMixin, SAC):
    """SAC-Lagrangian: the actor loss ``alpha log pi - Q_r + lambda Q_c``, a cost Q-critic.

    SB3's :meth:`SAC.train` runs unchanged; before each of its actor steps a
    pre-step hook on the actor's optimiser fits ``Q_c`` on the same replay
    batch, then adds the gradient of ``lambda Q_c(s, a)``, ``a ~ pi(s)`` (a
    fresh reparameterised sample), to the actor's gradient of SAC's loss: the
    actor steps on the gradient of ``alpha log pi - Q_r + lambda Q_c``.

    Args (besides :class:`stable_baselines3.SAC`'s):
        cost_limit: ``d``, expected cost per episode (``>= 0``).
        lagrangian_multiplier_init: ``lambda`` at the start (``>= 0``).
        lambda_lr: ``eta`` of the multiplier's ascent step, taken at the first
            gradient step after one or more training episodes end.
    """

    def __init__(
        self,
        policy: Any,
        env: Any,
        cost_limit: float = 0.0,
        lagrangian_multiplier_init: float = 0.001,
        lambda_lr: float = 0.035,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        **kwargs: Any,
    ) -> None:
        self._check_lagrange(cost_limit, lagrangian_multiplier_init, lambda_lr)
        if replay_buffer_class is None:
            replay_buffer_class = CostReplayBuffer
        elif replay_buffer_class is ExecutedActionReplayBuffer:
            replay_buffer_class = ExecutedActionCostReplayBuffer
        elif not issubclass(replay_buffer_class, CostReplayBuffer):
            raise ConfigurationError(
                f"sac_lag needs a replay buffer that stores the cost (a CostReplayBuffer), "
                f"got {replay_buffer_class.__name__}"
            )
        super().__init__(policy, env, replay_buffer_class=replay_buffer_class, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        from stable_baselines3.common.policies import ContinuousCritic

        kwargs = self.policy._update_features_extractor(
            {**self.policy.critic_kwargs, "n_critics": 1}, None
        )
        self.cost_critic = ContinuousCritic(**kwargs).to(self.device)
        self.cost_critic_target = ContinuousCritic(**kwargs).to(self.device)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic_target.set_training_mode(False)
        self.cost_optimizer = th.optim.Adam(self.cost_critic.parameters(), lr=self.lr_schedule(1))
        self._cost_steps = 0
        self._cost_losses: list[float] = []
        self.actor.optimizer.register_step_pre_hook(self._cost_actor_term)

    def cost_q(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``Q_c(obs, a)`` with ``a`` in SB3's scaled ``[-1, 1]`` units, shape ``(batch, 1)``."""
        return self.cost_critic(obs, actions)[0]

    def _cost_actor_term(self, optimizer: Any, args: Any, kwargs: Any) -> None:
        """Fit ``Q_c`` on the actor step's batch, then add ``grad lambda Q_c(s, pi(s))``."""
        buffer: Any = self.replay_buffer
        data, costs = buffer.last_sample, buffer.last_costs
        if data is None:  # an actor step outside SAC.train (none in SB3)
            return
        with th.enable_grad():
            discounts = data.discounts if data.discounts is not None else self.gamma
            with th.no_grad():
                next_actions, _ = self.actor.action_log_prob(data.next_observations)
                next_q = self.cost_critic_target(data.next_observations, next_actions)[0]
                target = costs + (1 - data.dones) * discounts * next_q
            loss = F.mse_loss(self.cost_q(data.observations, data.actions), target)
            self.cost_optimizer.zero_grad()
            loss.backward()
            self.cost_optimizer.step()
            self._cost_losses.append(loss.item())
            if self.lagrange_multiplier > 0:
                actions_pi, _ = self.actor.action_log_prob(data.observations)
                term = self.lagrange_multiplier * self.cost_q(data.observations, actions_pi).mean()
                term.backward()  # accumulates into the actor's gradient of SAC's loss
                self.cost_optimizer.zero_grad()  # the cost critic is not trained by the actor
        self._cost_steps += 1
        if self._cost_steps % self.target_update_interval == 0:
            polyak_update(self.cost_critic.parameters(), self.cost_critic_target.parameters(),
                          self.tau)  # fmt: skip

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Multiplier step, then SAC's gradient steps (with the cost term and critic)."""
        self._update_lagrange_multiplier()
        update_learning_rate(
            self.cost_optimizer, self.lr_schedule(self._current_progress_remaining)
        )
        self._cost_losses = []
        super().train(gradient_steps, batch_size)
        if self._cost_losses:
            self.logger.record("train/cost_critic_loss", float(np.mean(self._cost_losses)))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "cost_critic", "cost_critic_target", "cost_optimizer"], variables

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_cost_losses"]


class LagrangeLog(BaseCallback):
    """Append each multiplier update of a Lagrangian model to ``<folder>/lagrangian.csv``."""

    def __init__(self, folder: Path) -> None:
        super().__init__(verbose=0)
        self.path = Path(folder) / "lagrangian.csv"
        self._written = 0
        self._file: Any = None
        self._writer: Any = None

    def _on_training_start(self) -> None:
        self._file = open(self.path, "w", newline="")  # closed when training ends
        self._writer = csv.DictWriter(self._file, fieldnames=LAGRANGE_FIELDS)
        self._writer.writeheader()

    def _on_step(self) -> bool:
        return True

    def _flush(self) -> None:
        updates = getattr(self.model, "lagrange_updates", [])
        for row in updates[self._written :]:
            self._writer.writerow(row)
        self._written = len(updates)
        self._file.flush()

    def _on_rollout_end(self) -> None:
        self._flush()

    def _on_training_end(self) -> None:
        self._flush()
        self._file.close()
