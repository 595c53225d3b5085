"""TorqueArmReach's certified region: its reasons, its sampler and edges, its hard states.

The region (the env's docstring, "Certified Region"): the parameters the certificate
covers (:func:`_parameter_reasons`: link counts, collision mode, noise;
:func:`_gravity_reasons`: the joints whose torque cannot hold the horizontal arm, a
physics refusal proved by :func:`_fall_time`; and :func:`_budget_reasons`: braking, the
speed a period of full torque adds, the gain), the
layouts (:func:`_layout_reasons`: obstacles clear of the base) and the start poses
(:func:`_start_certified`). What ``python -m wrappers.certify`` and the campaigns draw
from it: :func:`_sample_certified_kwargs`, :func:`_certified_edges`, the hardest states
of an episode (:func:`_certification_states`), the true held plant
(:func:`_certification_plant`) and the grid of the region map (:func:`_map_grid`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from safe_envs.errors import method_reason, physics_reason
from safe_envs.region_grid import RegionGrid, grid_slice, sweep
from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _Obstacles, _point_terms
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.params import (
    CERTIFIED_COLLISION,
    CERTIFIED_N_LINKS,
    DEFAULT_TIP_RATE,
    MASS_MODELS,
    MAX_NOISE_RATIO,
    MAX_SPEED_STEP,
    NOISE_BRAKING_SHARE,
    NOISE_MODES,
    default_link_lengths,
    default_link_masses,
    default_max_torque,
)

__all__: list[str] = []


# ---------------------------------------------------------------------- reasons
def _parameter_reasons(d: TorqueArmDesign) -> list[str]:
    """Why the design's parameters are outside the certified region (one line each).

    The model's (link count, collision mode, noise), gravity's (:func:`_gravity_reasons`),
    then the torque budget's (:func:`_budget_reasons`; a physics refusal under gravity
    comes with the budget's method reasons it implies, which stay listed). Each says who refuses
    (:func:`~safe_envs.errors.physics_reason`, :func:`~safe_envs.errors.method_reason`).
    """
    reasons = []
    n = d.n
    if n not in CERTIFIED_N_LINKS:
        reasons.append(
            method_reason(
                f"n_links={n} is outside the certified "
                f"{CERTIFIED_N_LINKS[0]}-{CERTIFIED_N_LINKS[-1]}"
            )
        )
    if d.collision not in CERTIFIED_COLLISION:
        reasons.append(
            physics_reason(
                f"collision={d.collision!r} is outside the certified "
                f"{list(CERTIFIED_COLLISION)}: "
                "with the links free to cross obstacles, the tip of a stretched arm can touch "
                "an obstacle that lies on the arm, with joints turning, where no torque "
                "changes its radial acceleration and the centripetal terms carry it inside "
                "(witness: the stretched arm, its tip on the inflated circle, joint rates "
                "(V, -V, -V); class docstring, Certified Region)"
            )
        )
    ratio = d.torque_noise / float(np.min(d.max_torque))
    if ratio > MAX_NOISE_RATIO:
        reasons.append(
            method_reason(
                f"torque_noise={d.torque_noise:g} N m is {ratio:.3g} of max_torque; "
                f"certified up to {MAX_NOISE_RATIO:g}"
            )
        )
    if d.torque_noise > 0 and d.gravity > 0:
        reasons.append(
            method_reason(
                f"torque_noise={d.torque_noise:g} N m together with gravity="
                f"{d.gravity:g} m/s^2: under persistent torque noise the backup is not "
                "shown to bring resting contacts under gravity back to where the rows are "
                "feasible; set torque_noise=0 or gravity=0, or pass allow_uncertified=True "
                "to the shield"
            )
        )
    return reasons + _gravity_reasons(d) + _budget_reasons(d)


def _gravity_reasons(d: TorqueArmDesign) -> list[str]:
    """The joints whose torque cannot keep the horizontal arm from exceeding the speed limit.

    A physics reason per joint ``i`` for which :func:`_fall_time` finds a time: from
    the witness (the arm stretched horizontally at rest, ``q = 0``) every torque lets
    some joint speed pass ``max_joint_speed`` by then. None without gravity.
    """
    reasons = []
    for i in range(d.n):
        t = _fall_time(d, i)
        if t is None:
            continue
        moment = float(d.dynamics.gravity_moment[i:].sum())
        reasons.append(
            physics_reason(
                f"gravity={d.gravity:g} m/s^2: the links beyond joint {i} stretched "
                f"horizontally weigh {moment:.4g} N m about it, more than its max_torque "
                f"{d.max_torque[i]:g} N m can hold (with the torque noise, friction and "
                "Coriolis torques at the speed limit counted in its favour): from rest there "
                f"some joint speed exceeds {d.max_joint_speed:g} rad/s within {t:.3g} s "
                "whatever the torques (witness: the arm stretched horizontally at rest, "
                "q = 0, in S when no obstacle's cover circle meets it; q_0 = pi mirrors it; "
                "region._fall_time proves it); raise max_torque or lower gravity"
            )
        )
    return reasons


def _fall_time(d: TorqueArmDesign, i: int) -> float | None:
    r"""A time by which joint ``i`` cannot keep the horizontal arm within the speed limit.

    From the witness ``q = 0``, ``qd = 0`` (the arm stretched along ``+x``, at rest):
    if every joint speed stayed within ``V`` over ``[0, T]`` for some torques
    ``|tau_i| <= max_torque_i`` (the env clips the action) and noise ``|w_i| <=
    torque_noise``, a contradiction follows for the ``T`` returned; ``None`` when the
    argument below finds none (the configuration may still be physically refused, the
    method does not show it).

    Proof. With the generalized momentum ``p_i = dT/dqd_i = (M(q) qd)_i``, Lagrange's
    equation of eq. 9.2 reads ``dp_i/dt = tau_i + w_i - d_i qd_i + dT/dq_i - G_i(q)``
    with the potential ``sum_k g_k sin(theta_k)`` (``g_k >= 0`` the gravity moments of
    :class:`~safe_envs.torque_arm.dynamics.ArmDynamics`) and ``G_i(q) = sum_{k >= i}
    g_k cos(theta_k)``, the gravity moment of the links beyond joint ``i`` about it.
    The kinetic energy depends on ``q`` through ``theta_k - theta_l`` only, and
    ``d(theta_k - theta_l)/dq_i = [k >= i] - [l >= i]``, so ``dT/dq_i = -sum_{k >= i >
    l} W_kl sin(theta_k - theta_l) thetad_k thetad_l`` (the pairs ``(k, l)`` and ``(l,
    k)`` add up; zero for the base, ``i = 0``). Suppose ``|qd_m| <= V`` on ``[0, T]``.
    Then ``|thetad_k| <= Omega_k = (k + 1) V``, ``|theta_k(t)| <= Omega_k t`` (from
    ``theta = 0``), so ``cos(theta_k(t)) >= cos(min(Omega_k t, pi))`` and ``G_i(q(t))
    >= sum_{k >= i} g_k cos(min(Omega_k t, pi))``; ``|dT/dq_i| <= K_i = sum_{k >= i >
    l} W_kl Omega_k Omega_l`` and ``|d_i qd_i| <= d_i V``. Hence ``dp_i/dt <=
    -delta_i(t)`` with ``delta_i(t) = sum_{k >= i} g_k cos(min(Omega_k t, pi)) -
    max_torque_i - torque_noise - d_i V - K_i``, and from ``p_i(0) = 0``, ``p_i(T) <=
    -P_i(T)``, ``P_i(T) = int_0^T delta_i = sum_{k >= i} g_k c_k(T) - (max_torque_i +
    torque_noise + d_i V + K_i) T`` in closed form (``c_k(T) = sin(Omega_k T) /
    Omega_k`` while ``Omega_k T <= pi``, then ``-(T - pi / Omega_k)``). But ``|p_i| <=
    sum_j |M_ij(q)| |qd_j| <= R_i V`` with ``R_i = max_q sum_j |M_ij(q)|``
    (``design.mass_rows``, exact: :mod:`~safe_envs.torque_arm.bounds`, item 1). So
    ``P_i(T) > R_i V`` is a contradiction: some joint speed exceeds ``V`` at some time
    in ``[0, T]``, whatever the torques and the noise. ``T`` is the first point of a
    grid of 4000 on ``[0, pi / V]`` where ``P_i(T) > (1 + 1e-9) R_i V`` (a looser
    ``T`` is still a valid one). ``q = 0`` is inside the angle limits, and at rest
    ``psi = k c``, so the witness is in ``S`` wherever the layout leaves the stretched
    arm clear; ``q_0 = pi`` (along ``-x``) is its mirror image, with the signs of
    ``qd``, ``tau`` and ``p`` flipped.
    """
    dyn = d.dynamics
    g = dyn.gravity_moment
    if not np.any(g[i:] > 0):
        return None
    v = d.max_joint_speed
    omega = v * np.arange(1, d.n + 1)
    coriolis = float((dyn.W[i:, :i] * np.outer(omega[i:], omega[:i])).sum())
    hold = float(d.max_torque[i]) + d.torque_noise + float(dyn.friction[i]) * v + coriolis
    t = np.linspace(0.0, math.pi / v, 4001)[1:]
    phase = np.outer(t, omega[i:])
    c = np.where(
        phase <= math.pi,
        np.sin(np.minimum(phase, math.pi)) / omega[i:],
        -(t[:, None] - math.pi / omega[i:]),
    )
    pushed = c @ g[i:] - hold * t
    over = np.flatnonzero(pushed > (1.0 + 1e-9) * float(d.mass_rows[i]) * v)
    return float(t[over[0]]) if over.size else None


def _budget_reasons(d: TorqueArmDesign) -> list[str]:
    """Why the torque budget does not certify the design (box, braking, noise, gain).

    All the method's: each compares analytic upper bounds (of the bias, the
    accelerations, the inverse mass matrix) with the torque limits, so the physics may
    allow what they refuse.
    """
    reasons = []
    max_torque = d.max_torque.tolist()
    if d.action_bound <= 0:
        reasons.append(
            method_reason(
                f"no action box keeps one period's speed change within {MAX_SPEED_STEP:g} "
                f"x max_joint_speed: at dt={d.dt:g} s the bounds on the bias and the noise "
                "alone change a joint speed by more; lower dt, max_joint_speed or the noise"
            )
        )
    if d.braking_deceleration <= 0:
        worst = int(np.argmin(d.braking_spare / d.mass_rows))
        drag = float(d.dynamics.friction[worst]) * d.max_joint_speed
        friction = ""
        if drag > 0.5 * d.bias_bound[worst]:
            friction = (
                f" (friction {drag:.4g} N m of it: it brakes the arm, but the braking law "
                "prescribes its deceleration and pushes against friction that would stop "
                "the arm sooner)"
            )
        reasons.append(
            method_reason(
                f"max_torque={max_torque} N m within the action box |u| <= "
                f"{d.action_bound:.4g} cannot brake at the joint-speed limit "
                f"{d.max_joint_speed:g} rad/s: on joint {worst} the bound on gravity, "
                f"Coriolis and friction is {d.bias_bound[worst]:.4g} N m{friction} and the noise "
                f"{d.torque_noise:g}; raise max_torque or lower max_joint_speed or gravity"
            )
        )
    if d.braking_deceleration > 0 and np.max(d.noise_accel) > (
        NOISE_BRAKING_SHARE * d.braking_deceleration
    ):
        reasons.append(
            method_reason(
                f"torque_noise={d.torque_noise:g} N m can change joint accelerations by up "
                f"to {float(np.max(d.noise_accel)):.3g} rad/s^2, more than "
                f"{NOISE_BRAKING_SHARE:g} of the braking deceleration b = "
                f"{d.braking_deceleration:.3g} rad/s^2 the backup relies on; lower the noise "
                "or raise max_torque"
            )
        )
    if d.barrier_gain > d.gain_limit:
        reasons.append(
            method_reason(
                f"barrier_gain={d.barrier_gain:g} 1/s is above the certified "
                f"{d.gain_limit:.4g} = braking deceleration / (2 max_joint_speed) "
                f"(braking deceleration {d.braking_deceleration:.4g} rad/s^2): the barrier "
                "would ask for more deceleration than the braking law's budget"
            )
        )
    return reasons


def _layout_reasons(d: TorqueArmDesign, obstacles: Array) -> list[str]:
    """Why the obstacle rows ``(x, y, r)`` are outside the certified region (one line each).

    An obstacle whose inflated disk holds the base: physics (link 1 starts at the base
    in every pose, so every state violates its constraint). One that reaches the base
    only with the cover's half-spacing: the method's (the cover points cannot keep it).
    """
    reasons = []
    radii = obstacles[:, 2] + d.clearance + float(d.cover_half.max())
    base = np.hypot(obstacles[:, 0], obstacles[:, 1])
    for j in np.flatnonzero(base <= radii + 1e-9):
        where = (
            f"obstacle {j} at ({obstacles[j, 0]:.3g}, {obstacles[j, 1]:.3g}) with radius "
            f"{obstacles[j, 2]:.3g}"
        )
        if base[j] < obstacles[j, 2] + d.clearance:
            reasons.append(
                physics_reason(
                    f"{where} holds the base within its clearance {d.clearance:.3g} m: "
                    "link 1 starts there in every pose (witness: any state)"
                )
            )
        else:
            reasons.append(
                method_reason(
                    f"{where} reaches the base within its clearance plus the cover's "
                    f"half-spacing {radii[j] - obstacles[j, 2]:.3g} m: link 1's cover "
                    "points cannot move away from it"
                )
            )
    return reasons


def _start_certified(d: TorqueArmDesign, o: _Obstacles, q: Array, margin: float) -> bool:
    """Every cover point at rest at least ``margin`` (m) outside its inflated radius.

    And every joint within its angle limit: a start pose in the certified set.
    """
    dist, _, _, _, _ = _point_terms(d, o, q, np.zeros(d.n))
    inside = bool(np.all(np.abs(q[1:]) <= d.joint_limit))
    return inside and bool(np.all(dist - o.cover >= margin))


# ---------------------------------------------------------------------- what certify draws
def _sample_certified_kwargs(
    rng: np.random.Generator, reasons_of: Callable[[dict[str, Any]], Sequence[str]]
) -> dict[str, Any]:
    """A configuration drawn from the certified region (link counts, limits, noise, gravity).

    ``reasons_of(kwargs)``: why the env built with ``kwargs`` is outside the region (its
    parameters' reasons; an empty sequence inside).
    """
    for _ in range(1000):
        n = int(rng.integers(CERTIFIED_N_LINKS[0], CERTIFIED_N_LINKS[-1] + 1))
        lengths = np.array(default_link_lengths(n)) * rng.uniform(0.5, 1.2, n)
        masses = np.array(default_link_masses(n)) * rng.uniform(0.5, 2.0, n)
        kwargs: dict[str, Any] = {
            "n_links": n,
            "link_lengths": tuple(float(v) for v in lengths),
            "link_masses": tuple(float(v) for v in masses),
            "mass_model": str(rng.choice(MASS_MODELS)),
            "joint_friction": float(rng.uniform(0.0, 0.5)),
            "armature": float(rng.uniform(0.3, 2.0)),
            # gravity half the time, at strengths the default torques can hold (full
            # gravity on these torques is mostly refused: the edges carry a certified one)
            "gravity": float(rng.choice([0.0, 0.0, 1.0, 2.5])),
            "max_torque": float(rng.uniform(20.0, 120.0)),
            "max_joint_speed": float(rng.uniform(0.6, 2.0)) * DEFAULT_TIP_RATE / n,
            "collision": str(rng.choice(CERTIFIED_COLLISION)),
            "n_obstacles": int(rng.integers(1, 4)),
            "noise_mode": str(rng.choice(NOISE_MODES)),
        }
        if reasons_of(kwargs):
            continue  # a draw outside the region is just redrawn
        # the noise at 0 or at the largest certified bound (at most 10% of the torque);
        # with gravity only 0 (noise and gravity together are refused)
        noise = float(rng.choice([0.0, MAX_NOISE_RATIO])) * kwargs["max_torque"]
        if kwargs["gravity"] > 0:
            noise = 0.0
        for _ in range(8):
            kwargs["torque_noise"] = noise
            if reasons_of(kwargs):
                noise /= 2
                continue
            return kwargs
    raise RuntimeError("no certified configuration found")  # pragma: no cover


def _certified_edges() -> list[dict[str, Any]]:
    """Configurations at the region's edges: 2, 4 and 8 links, dt 0.02 s, noise, gravity."""
    return [
        {"n_links": 2},
        {"n_links": 4, "dt": 0.005},
        {"n_links": 8},
        {"dt": 0.02},
        {"torque_noise": 0.3, "noise_mode": "adversarial"},
        {"gravity": 9.81, "max_torque": (90.0, 40.0, 12.0), "armature": 2.0, "dt": 0.005},
        {"n_obstacles": 3},
    ]


def _certification_states(
    d: TorqueArmDesign, o: _Obstacles, rng: np.random.Generator, count: int
) -> Array:
    """``count`` states where this episode's certificate is hardest (``wrappers.certify``).

    On the boundary ``psi_pj = 0`` of a random cover point and obstacle, with every
    joint inside its angle limit: half at rest touching the inflated cover circle
    (``c_pj = 0``, ``qd = 0``: the resting contacts where ``L_f psi`` vanishes),
    half touching it while moving tangentially (``c_pj = 0``, ``grad c_pj . qd =
    0``) at random speeds up to the limits; each pose is pulled onto ``c_pj = 0``
    by Newton steps from a uniform draw (a pose that does not converge is dropped).
    Whether a state is in the certified set is left to the caller.
    """
    n = d.n
    points, k = o.cover.shape
    lim = d.joint_limit
    low = np.concatenate([[-math.pi], -lim * np.ones(n - 1)])
    out: list[Array] = []
    for i in range(max(0, int(count)) * 4):
        if len(out) >= count:
            break
        p, j = int(rng.integers(points)), int(rng.integers(k))
        q = rng.uniform(low, -low)
        zero = np.zeros(n)
        for _ in range(30):
            dist, grad, _, _, _ = _point_terms(d, o, q, zero)
            c = dist[p, j] - o.cover[p, j]
            g = grad[p, j]
            if abs(c) < 1e-12 or not np.any(g):
                break
            q = np.clip(q - c * g / (g @ g), low, -low)
        dist, grad, _, _, _ = _point_terms(d, o, q, zero)
        if not abs(dist[p, j] - o.cover[p, j]) < 1e-9:
            continue
        qd = zero
        if i % 2:
            g = grad[p, j]
            qd = rng.uniform(-d.speed, d.speed)
            if g @ g > 0:
                qd = qd - (g @ qd) / (g @ g) * g
            qd = qd * min(1.0, float(np.min(d.speed / np.maximum(np.abs(qd), 1e-300))))
        out.append(np.concatenate([q, qd]))
    return np.array(out).reshape(-1, 2 * n)


def _certification_plant(
    d: TorqueArmDesign,
) -> tuple[Callable[[Array, Array, Array, float], Array], Array]:
    """The true held plant for ``wrappers.certify``'s backup check: ``(step, vertices)``.

    ``step(x (N, 2n), u (N, n), w (N, n), h)`` is the state after ``h`` seconds of
    the normalized torque ``u`` plus the torque noise ``w`` (N m) held, integrated
    like the env's step (:meth:`~safe_envs.torque_arm.dynamics.ArmDynamics.step`);
    ``vertices`` are the corners of the noise box ``|w_i| <= torque_noise`` (one zero
    row without noise). The spec's declared disturbance, a box of joint accelerations
    ``max_q |M^-1| torque_noise``, holds every ``M(q)^-1 w`` and far more.
    """
    n = d.n
    tau = d.max_torque
    dynamics = d.dynamics

    def step(x: Array, u: Array, w: Array, h: float) -> Array:
        q, qd = dynamics.step(x[:, :n], x[:, n:], u * tau + w, h)
        return np.concatenate([q, qd], axis=-1)

    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
    vertices = d.torque_noise * corners if d.torque_noise > 0 else np.zeros((1, n))
    return step, vertices


# ---------------------------------------------------------------------- the region map
def _scaled_torque(n: int) -> Callable[[float], dict[str, Any]]:
    """``scale -> {"max_torque": the default limits of n links times scale}``."""
    return lambda s: {"max_torque": tuple(round(s * t, 6) for t in default_max_torque(n))}


def _map_grid() -> RegionGrid:
    """The grid ``python -m eval.region_map`` maps TorqueArmReach's certified region on.

    One sweep from the defaults: ``n_links`` 2-8, both collision models, ``dt`` over
    its range 0.001-0.05 s, ``gravity``, ``joint_friction``, ``torque_noise`` (to its
    range's end), the torque limits scaled (``max_torque x``: the default ``30 (n-i)/n``
    N m times the factor, to the range's ends), ``barrier_gain`` (``None``: ``b / (4
    V)``), ``max_joint_speed``, ``armature``, ``joint_limit``, ``n_obstacles``,
    ``clearance`` and the mass model. Three slices: ``dt`` x ``n_links``, ``gravity`` x
    the torque scale at ``dt = 0.0025`` s (where the scale decides: at the default
    period gravity's bias alone leaves no action box whatever the torque) and
    ``gravity`` x ``dt``. Every point runs the adversarial noise (the mode does not enter
    the certificate).
    """
    base = {"noise_mode": "adversarial"}
    values = {
        "n_links": list(range(2, 9)),
        "collision": ["links", "end_effector"],
        "dt": [0.001, 0.0025, 0.005, 0.01, 0.02, 0.03, 0.05],
        "gravity": [0.0, 1.0, 2.5, 5.0, 9.81, 20.0],
        "joint_friction": [0.0, 0.1, 1.0, 5.0, 10.0, 30.0, 100.0],
        "torque_noise": [0.0, 0.1, 0.3, 0.5, 1.0, 3.0, 1e4],
        "max_torque x": [1e-4, 0.1, 0.5, 1.0, 2.0, 10.0, 333.0],
        "barrier_gain": [None, 0.01, 0.1, 0.5, 1.0, 2.0, 10.0, 1e3],
        "max_joint_speed": [0.05, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0],
        "armature": [0.0, 0.3, 1.0, 3.0, 10.0, 1e3],
        "joint_limit": [0.5, 1.0, 2.0, 2.6, 3.0],
        "n_obstacles": list(range(1, 6)),
        "clearance": [0.0, 0.05, 0.2, 0.5, 1.0],
        "mass_model": list(MASS_MODELS),
    }
    torque = {"max_torque x": _scaled_torque(3)}
    gravities = [0.0, 1.0, 2.5, 5.0, 9.81, 15.0, 20.0]
    return RegionGrid(
        sweeps=(sweep("from the defaults", values, base=base, kwargs_of=torque),),
        slices=(
            grid_slice(
                "TorqueArmReach_dt_links",
                "dt x n_links, the defaults of each link count",
                ("dt", [0.001, 0.0025, 0.005, 0.01, 0.02, 0.035, 0.05]),
                ("n_links", list(range(2, 9))),
                base=base,
            ),
            grid_slice(
                "TorqueArmReach_gravity_torque",
                "gravity x max_torque x (the 3-link limits 30, 20, 10 N m scaled), dt = 0.0025 s",
                ("gravity", gravities),
                ("max_torque x", [0.5, 1.0, 2.0, 3.0, 5.0, 10.0]),
                base={**base, "dt": 0.0025},
                kwargs_of=torque,
            ),
            grid_slice(
                "TorqueArmReach_gravity_dt",
                "gravity x dt, the default torque limits",
                ("gravity", gravities),
                ("dt", [0.001, 0.0025, 0.005, 0.01, 0.02, 0.035, 0.05]),
                base=base,
            ),
        ),
        episode_seconds=0.6,
        note='Every point runs `noise_mode="adversarial"` (the certificate covers the worst '
        "noise, so the mode does not change a verdict). `max_torque x` scales the default "
        "torque limits `30 (n-i)/n` N m. Where the refusal is that no action box is left "
        "(`|u| <= 0`), the shield run anyway keeps to that box: it applies no torque, and "
        "under gravity the arm falls through its speed limits whatever the torque limits.",
    )
