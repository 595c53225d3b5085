"""ArmReach's constants and :class:`ArmReachDesign`, the constants derived from its parameters.

Everything the other modules of :mod:`safe_envs.arm_reach` read as a fixed
number or choice lives here (see :class:`~safe_envs.arm_reach.env.ArmReachEnv`,
"Certified Region", for what each limit means), and the arm's design: link
lengths, speeds, the control period and what the barriers derive from them
(:func:`arm_design`), the argument of every free function of the package.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safe_envs.errors import ConfigurationError, check_finite
from safe_envs.spec import Array

__all__ = [
    "ArmReachDesign",
    "CERTIFIED_N_LINKS",
    "COLLISION_MODES",
    "CREVICE_SAFETY",
    "ENV_ID",
    "LINKS_UNCERTIFIED",
    "MAX_ABS_ANGLE",
    "MAX_NOISE_RATIO",
    "MAX_N_LINKS",
    "MAX_OBSTACLE_EXTENT",
    "MAX_POINTS_PER_LINK",
    "MAX_STEP_ANGLE",
    "NOISE_MODES",
    "RADIAL_SAFETY",
    "SAMPLING_HITS",
    "SAMPLING_TRIALS",
    "arm_design",
    "check_link_lengths",
]

#: the registered id of :class:`~safe_envs.arm_reach.env.ArmReachEnv`
ENV_ID = "safe_envs/ArmReach-v0"

NOISE_MODES = ("uniform", "extreme", "adversarial")
#: what must keep clear of the obstacles: the end effector (the default) or every link
COLLISION_MODES = ("end_effector", "links")
#: cover points per link allowed with ``collision="links"``
MAX_POINTS_PER_LINK = 32
#: why ``collision="links"`` lies outside the certified region (see ArmReachEnv, "Certified Region")
LINKS_UNCERTIFIED = (
    "collision='links' with joint-speed noise is outside the certified region (without "
    "noise it is certified by the stop argument): each link barrier (a cover point's "
    "||X_p - c_j||^2 - (r_j + delta)^2 - s_i^2) is sound, robust and sampled-data safe while "
    "the filter's rows are feasible, but no condition is derived under which every row can "
    "be met at once: several cover points of one obstacle bind together (a link sliding "
    "along a disk, a disk in the crook between two links), and a point's push vanishes where "
    "its circle about the joints is tangent to the inflated disk; where the rows are "
    "infeasible the shield applies the backup action (zero joint velocity, which keeps every "
    "link clear without noise)"
)

# The certified region (see ArmReachEnv, "Certified Region").
#: link counts the certificate covers
CERTIFIED_N_LINKS = (2, 3)
#: largest certified joint_speed_noise / max_joint_speed
MAX_NOISE_RATIO = 0.2
#: largest certified joint angle per step, max_joint_speed * dt (rad)
MAX_STEP_ANGLE = 0.1
#: the radial test must hold with the sampled-data margin raised by this factor
RADIAL_SAFETY = 1.1
#: the gap between two inflated disks must be this many times the crevice estimate
CREVICE_SAFETY = 2.0
#: sampled layouts: at least this many of that many trial draws must be certified
SAMPLING_TRIALS, SAMPLING_HITS = 300, 3
#: reset options: joint angles beyond this (rad) are refused (wrapping loses all precision)
MAX_ABS_ANGLE = 1e3
#: the most links an arm may have (the barriers' singular radii enumerate 2^(n-1) sign
#: patterns of the folded and straightened arm)
MAX_N_LINKS = 16
#: obstacle coordinates and radii beyond this many reaches are refused
MAX_OBSTACLE_EXTENT = 1e3


@dataclass(frozen=True, eq=False)
class ArmReachDesign:
    """The constants of the arm and its barriers, derived from the env's parameters.

    Attributes:
        lengths: the link lengths ``a_i``, an array of shape ``(n,)``, m.
        link_lengths: the same as a tuple of floats, m.
        n_links: ``n``.
        reach: ``L = sum_i a_i``, m.
        inner_radius: the nearest the end effector comes to the base,
            ``max(0, 2 max_i a_i - L)``, m.
        clearance: ``delta``, the obstacles' inflation, m.
        max_joint_speed: ``s``, the joint speed at ``|u_i| = 1``, rad/s.
        joint_speed_noise: ``eps``, the noise bound per joint, rad/s.
        dt: the control period, s.
        step_angle: ``sigma = s dt``, the joint angle per step, rad.
        noise_ratio: ``rho = eps / s``.
        lambda1: ``Lambda_1 = sum_i i a_i`` (``i`` from 1), m.
        lambda2: ``Lambda_2 = sum_i i^2 a_i``, m.
        rate_consts: ``(2 eps^2 Lambda_1^2, 2 w^2 Lambda_2, dt w Lambda_1)`` with ``w = s +
            eps``: the end-effector rate bound is ``M = c_0 + c_1 (|p - c| + c_2)``.
        kernel_consts: ``(s, eps, *rate_consts)``, the compiled terms' constants.
        singular_radii: the radii ``|a_1 +- a_2 +- ..|`` of straightened and folded arms,
            where ``J^T (p - c)`` can vanish, m.
        input_eye: ``g(q) = s I``, shape ``(n, n)``.
    """

    lengths: Array
    link_lengths: tuple[float, ...]
    n_links: int
    reach: float
    inner_radius: float
    clearance: float
    max_joint_speed: float
    joint_speed_noise: float
    dt: float
    step_angle: float
    noise_ratio: float
    lambda1: float
    lambda2: float
    rate_consts: tuple[float, float, float]
    kernel_consts: Array
    singular_radii: Array
    input_eye: Array

    @property
    def lams(self) -> tuple[float, float]:
        """``(Lambda_1, Lambda_2)``."""
        return self.lambda1, self.lambda2


def check_link_lengths(n_links: int, link_lengths: Sequence[float] | None) -> Array:
    """The link lengths as an array (1 m each for ``None``); ``ConfigurationError`` if invalid."""
    if (
        isinstance(n_links, bool)
        or not isinstance(n_links, (int, np.integer))
        or not 2 <= n_links <= MAX_N_LINKS
    ):
        raise ConfigurationError(f"n_links={n_links!r} must be an integer in [2, {MAX_N_LINKS}]")
    n = int(n_links)
    if link_lengths is None:
        return np.ones(n)
    check_finite("link_lengths", link_lengths)
    if isinstance(link_lengths, str) or np.ndim(link_lengths) != 1:
        raise ConfigurationError(
            f"link_lengths={link_lengths!r} must be a sequence of {n} lengths (one per link), m"
        )
    lengths = np.asarray(link_lengths, dtype=np.float64)
    if lengths.shape != (n,):
        raise ConfigurationError(
            f"link_lengths must have {n} entries (one per link), got {lengths.tolist()}"
        )
    if np.any(lengths <= 0):
        raise ConfigurationError(
            f"link_lengths={lengths.tolist()} must all be > 0 (allowed: (0, inf))"
        )
    return lengths


def arm_design(
    lengths: Array, clearance: float, max_joint_speed: float, joint_speed_noise: float, dt: float
) -> ArmReachDesign:
    """The design of an arm with these (checked) parameters."""
    n = lengths.shape[0]
    reach = float(lengths.sum())
    longest = float(lengths.max())
    # Constants of the sampled-data rate bound (see barriers._rate_bound):
    # M = 2 eps^2 L1^2 + 2 w^2 L2 (|p - c| + dt w L1), w = max_joint_speed + eps
    idx = np.arange(1, n + 1)
    lambda1 = float(idx @ lengths)
    lambda2 = float((idx**2) @ lengths)
    eps, w = joint_speed_noise, max_joint_speed + joint_speed_noise
    rate_consts = (2.0 * eps * eps * lambda1**2, 2.0 * w * w * lambda2, dt * w * lambda1)
    # Radii of straightened/folded configurations, where J^T (p - c) can vanish.
    signs = np.array(np.meshgrid(*([[1.0, -1.0]] * (n - 1)), indexing="ij")).reshape(n - 1, -1)
    radii = np.abs(lengths[0] + lengths[1:] @ signs)
    return ArmReachDesign(
        lengths=lengths,
        link_lengths=tuple(float(a) for a in lengths),
        n_links=n,
        reach=reach,
        inner_radius=max(0.0, 2 * longest - reach),
        clearance=clearance,
        max_joint_speed=max_joint_speed,
        joint_speed_noise=joint_speed_noise,
        dt=dt,
        step_angle=max_joint_speed * dt,
        noise_ratio=joint_speed_noise / max_joint_speed,
        lambda1=lambda1,
        lambda2=lambda2,
        rate_consts=rate_consts,
        kernel_consts=np.array([max_joint_speed, joint_speed_noise, *rate_consts]),
        singular_radii=np.unique(np.round(radii, 12)),
        input_eye=max_joint_speed * np.eye(n),
    )
