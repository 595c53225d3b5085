"""Safety filters ("shields") that turn a SafetySpec into a safe action, and their adapters.

Nothing here knows any environment by name; everything works from
``env.unwrapped.safety`` (a :class:`safe_envs.SafetySpec`)::

    from wrappers import CBFSafetyWrapper, SafePolicy, SafetyFilter

    env = CBFSafetyWrapper(gym.make("safe_envs/ArmReach-v0"))        # shield an env
    shield = SafetyFilter(env.unwrapped.safety, alpha=5.0)           # or filter by hand
    result = shield.filter(env.unwrapped.state, u_ref)               # FilterResult
    env = ResidualPolicyWrapper(CBFSafetyWrapper(gym.make(...)))     # learn a residual, shielded
"""

from wrappers.clf import CLFCBFController, CLFController, clf_terms, sontag
from wrappers.filter import BatchFilterResult, FilterResult, SafetyFilter
from wrappers.gym_wrapper import CBFSafetyWrapper, VectorCBFSafetyWrapper
from wrappers.policy import SafePolicy
from wrappers.registry import make_shield, register_shield, shield_names
from wrappers.residual import ResidualPolicy, ResidualPolicyWrapper
from wrappers.shaping import PotentialShapingWrapper

__all__ = [
    "BatchFilterResult",
    "CBFSafetyWrapper",
    "CLFCBFController",
    "CLFController",
    "FilterResult",
    "PotentialShapingWrapper",
    "ResidualPolicy",
    "ResidualPolicyWrapper",
    "SafePolicy",
    "SafetyFilter",
    "VectorCBFSafetyWrapper",
    "clf_terms",
    "make_shield",
    "register_shield",
    "shield_names",
    "sontag",
]
