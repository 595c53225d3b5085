"""safe-envs: Gymnasium environments for safety-critical control, with their safety specification.

Importing the package registers the environments::

    import gymnasium as gym
    import safe_envs  # noqa: F401

    env = gym.make("safe_envs/ArmReach-v0")
    spec = env.unwrapped.safety  # the control-affine model and certified barriers

Envs with a native vector env (``ENV_IDS``' third entry) register it as their
``vector_entry_point``: ``gym.make_vec(id, num_envs=N)`` then steps all ``N``
sub-environments at once in numpy (``vectorization_mode="sync"`` still gives
Gymnasium's ``SyncVectorEnv``); see :mod:`safe_envs.vector`.

Only numpy and gymnasium are needed here; the shields live in ``wrappers``.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from safe_envs.arm_reach import ArmReachEnv
from safe_envs.cruise import LEAD_PROFILES, AdaptiveCruiseEnv
from safe_envs.errors import ConfigurationError, SafeEnvsError, SpecificationError
from safe_envs.spec import Barrier, Disturbance, Lyapunov, SafetySpec
from safe_envs.stepping_stones import SteppingStonesEnv
from safe_envs.torque_arm import TorqueArmReachEnv

__version__ = "0.1.0"

__all__ = [
    "ENV_IDS",
    "TRAINED_ENVS",
    "LEAD_PROFILES",
    "AdaptiveCruiseEnv",
    "ArmReachEnv",
    "Barrier",
    "ConfigurationError",
    "Disturbance",
    "Lyapunov",
    "SafeEnvsError",
    "SafetySpec",
    "SpecificationError",
    "SteppingStonesEnv",
    "TorqueArmReachEnv",
]

#: Every environment id this package registers: its entry point, its time limit (steps)
#: and its native vector env (``None``: ``gym.make_vec`` falls back to ``SyncVectorEnv``).
ENV_IDS: dict[str, tuple[str, int, str | None]] = {
    "safe_envs/ArmReach-v0": (
        "safe_envs.arm_reach:ArmReachEnv",
        200,
        "safe_envs.arm_reach:ArmReachVectorEnv",
    ),
    "safe_envs/AdaptiveCruise-v0": (
        "safe_envs.cruise:AdaptiveCruiseEnv",
        300,
        "safe_envs.cruise:AdaptiveCruiseVectorEnv",
    ),
    "safe_envs/TorqueArmReach-v0": (
        "safe_envs.torque_arm:TorqueArmReachEnv",
        1000,
        "safe_envs.torque_arm:TorqueArmReachVectorEnv",
    ),
    "safe_envs/SteppingStones-v0": (
        "safe_envs.stepping_stones:SteppingStonesEnv",
        600,
        "safe_envs.stepping_stones:SteppingStonesVectorEnv",
    ),
}

#: Envs on MuJoCo models (the ``mujoco`` extra), registered beside :data:`ENV_IDS` but not
#: yet held to its cross-env suites: ``(entry point, time limit in steps)``.
MUJOCO_ENV_IDS: dict[str, tuple[str, int]] = {
    "safe_envs/PandaReach-v0": ("safe_envs.panda:PandaReachEnv", 1500),
}

#: The envs the package trains RL agents on (its learning benchmarks), each with the short
#: training budget (steps) of ``make demo``: the default envs of ``python -m train.sweep``,
#: of the zoo (``python -m eval.zoo``), of the demo and of the training benchmarks. The other
#: envs of :data:`ENV_IDS` are evaluated with their built-in controllers.
TRAINED_ENVS: dict[str, int] = {
    "safe_envs/ArmReach-v0": 15_000,
    "safe_envs/AdaptiveCruise-v0": 10_000,
}

for _env_id, (_entry_point, _steps) in MUJOCO_ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)

for _env_id, (_entry_point, _steps, _vector_entry_point) in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point=_entry_point,
            max_episode_steps=_steps,
            vector_entry_point=_vector_entry_point,
        )
