"""The walker's design: the linear inverted pendulum and the safe set's derived constants.

:class:`WalkerDesign` is frozen data (units in its attributes); :func:`walker_design` derives it
from checked parameters and a :class:`DesignChoice` (the free constants of the certificate's
construction). Everything else of the package is a function of ``(design, x)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from safe_envs.stepping_stones.params import (
    ALPHA_DT,
    CAPTURE_HEADROOM,
    CAPTURE_MARGIN,
    FLOOR_BLEND,
    FLOOR_CLEARANCE,
    PROGRESS_FRACTION,
    REACH_CLEARANCE,
    REAR_CLEARANCE,
    SLOPE_FRACTION,
)

__all__ = ["DesignChoice", "WalkerDesign", "lip_flow", "walker_design"]


# ---------------------------------------------------------------------- the LIP
def lip_flow(y: Any, v: Any, omega: float, t: Any) -> tuple[Any, Any]:
    """The LIP ``ydd = omega^2 y`` over time ``t`` in closed form.

    ``y(t) = y cosh(omega t) + (v / omega) sinh(omega t)``,
    ``v(t) = y omega sinh(omega t) + v cosh(omega t)`` (``omega = sqrt(g / z0)``).
    """
    c, s = np.cosh(omega * t), np.sinh(omega * t)
    return y * c + v / omega * s, y * omega * s + v * c


# ---------------------------------------------------------------------- the design
class DesignChoice(NamedTuple):
    """The free constants of the safe set's construction (the proof holds for any of them).

    Attributes:
        box_x: the share of ``swing_speed`` the certificate (and the shield) uses, in (0, 1].
        box_z: the share of ``lift_speed`` it uses, in (0, 1].
        target_width: ``w_c``, m: the walker aims at the last ``w_c`` of each safe interval
            (``inf``: the whole interval).
        progress_fraction: ``V`` as a share of the certified ``V_x``.
        slope_fraction: the circles' slope ``s`` as a share of ``V_z / L_max``.
        rear_clearance: how far behind the longest step the outer circle meets the plane, m.
    """

    box_x: float = 1.0
    box_z: float = 1.0
    target_width: float = math.inf
    progress_fraction: float = PROGRESS_FRACTION
    slope_fraction: float = SLOPE_FRACTION
    rear_clearance: float = REAR_CLEARANCE


#: the default construction: the whole speed box and safe interval, the constants of ``params``
DEFAULT_CHOICE = DesignChoice()


@dataclass(frozen=True)
class WalkerDesign:
    """The constants of the walker's safe set, derived from its parameters (see the env's docs).

    Attributes:
        omega: ``sqrt(g / z0)``, 1/s.
        vx: the swing foot's horizontal speed bound ``V_x`` the certificate uses, m/s:
            ``box_x swing_speed``.
        vz: its vertical speed bound ``V_z``, m/s: ``box_z lift_speed``.
        swing_speed: the swing foot's horizontal speed at ``|u_0| = 1``, m/s.
        lift_speed: its vertical speed at ``|u_1| = 1``, m/s.
        box_x: ``V_x / swing_speed``: the shield's bound on ``|u_0|``.
        box_z: ``V_z / lift_speed``: the shield's bound on ``|u_1|``.
        target_width: ``w_c``: the target is the last ``w_c`` of the safe interval, m.
        dt: the control period, s.
        alpha: the spec's linear class-K gain (``1 / dt``), 1/s.
        progress: ``V``, the design speed of the late capture barrier, m/s.
        lead_max: ``L_max = V (1 + omega e^{omega dt} dt / 2)``: the largest horizontal
            swing speed the timing barriers may demand, m/s.
        slope: ``s``, both circles' slope where they meet the landing plane (at most).
        margin: ``m``, the foot margin: the safe interval is the stone less ``m`` at each end.
        a_min: the nearest near end of a target from the stance foot, m.
        a_max: the farthest near end, m.
        w_lo: the shortest target ``b - a``, m.
        w_hi: the longest target, m.
        b_min: the nearest far end, m.
        b_max: the farthest far end (the longest step), m.
        rear: ``l_1 < 0``, where the outer circle meets the landing plane behind, m.
        outer_depth: ``d_1``, the depth of the outer circle's centre below the plane, m.
        inner_ratio: ``kappa``: the inner circle's centre lies ``kappa a`` below the plane.
        floor_depth: ``D_f = 2 stone_height``, the lowest a swing foot starts below the plane, m.
        floor_slope: ``k_f = s``: the floor rises at this slope behind the stance foot.
        floor_knee: ``x_k``: the floor reaches the plane there (``x_k <= 0``), m.
        floor_blend: ``delta``: over ``[x_k - delta, x_k]`` its slope falls from ``k_f`` to 0, m.
        floor_drop: ``beta``: ahead of the stance foot the floor falls as ``-beta x^2``, 1/m.
        domain_x: ``x_c = a_min / 2``: ahead of it the landing-domain constraint is ``z >= 0``.
        xi_lo: the early capture barrier's margin (and the backward capture limit), m.
        xi_hi: the late capture barrier's overshoot at the far end ``b``, m.
        reach: the forward capture limit (``leg_reach``), m.
        gap_min: the shortest gap, m.
        width_min: the narrowest stone, m.
        width_max: the widest stone, m.
        height: the stone tops' bound ``|H| <= stone_height``, m.
    """

    omega: float
    vx: float
    vz: float
    swing_speed: float
    lift_speed: float
    box_x: float
    box_z: float
    target_width: float
    dt: float
    alpha: float
    progress: float
    lead_max: float
    slope: float
    margin: float
    a_min: float
    a_max: float
    w_lo: float
    w_hi: float
    b_min: float
    b_max: float
    rear: float
    outer_depth: float
    inner_ratio: float
    floor_depth: float
    floor_slope: float
    floor_knee: float
    floor_blend: float
    floor_drop: float
    domain_x: float
    xi_lo: float
    xi_hi: float
    reach: float
    gap_min: float
    width_min: float
    width_max: float
    height: float

    # -------------------------------------------------------------- geometry
    def inner_circle(self, a: Any) -> tuple[Any, Any, Any]:
        """``C_2`` through ``(0, 0)`` and ``(a, 0)``: centre ``(a/2, -kappa a)``, radius."""
        k = self.inner_ratio
        return 0.5 * a, -k * a, a * math.sqrt(0.25 + k * k)

    def outer_circle(self, b: Any) -> tuple[Any, Any, Any]:
        """``C_1`` through ``(l_1, 0)`` and ``(b, 0)``: centre ``((b + l_1)/2, -d_1)``, radius."""
        half = 0.5 * (b - self.rear)
        return 0.5 * (b + self.rear), -self.outer_depth, np.sqrt(half * half + self.outer_depth**2)

    def floor(self, x: Any) -> Any:
        """``psi(x)``, concave and once differentiable (the env's docstring, "Safe Set").

        ``k_f (x - x_k) + k_f delta / 2`` up to ``x_k - delta``, ``-k_f (x - x_k)^2 / (2 delta)``
        up to ``x_k``, ``0`` up to the stance foot and ``-beta x^2`` ahead of it.
        """
        x = np.asarray(x, dtype=np.float64)
        k, knee, blend = self.floor_slope, self.floor_knee, self.floor_blend
        t = np.clip(x - knee, -blend, 0.0)
        ahead = np.maximum(x, 0.0)
        return (
            k * np.minimum(x - knee + blend, 0.0)
            - k * t * t / (2.0 * blend)
            - self.floor_drop * ahead * ahead
        )

    def floor_slope_at(self, x: Any) -> Any:
        """``psi'(x)``: ``k_f``, falling linearly to 0 over the blend, 0, then ``-2 beta x``."""
        x = np.asarray(x, dtype=np.float64)
        t = np.clip(x - self.floor_knee, -self.floor_blend, 0.0)
        return -self.floor_slope * t / self.floor_blend - 2.0 * self.floor_drop * np.maximum(x, 0.0)

    def deadline(self, x: Any, b: Any) -> Any:
        """``E(x) = (b + xi_hi) exp(-omega (b - x) / V)``: the late barrier's bound on ``xi``."""
        return (b + self.xi_hi) * np.exp(-self.omega * (b - x) / self.progress)


def walker_design(params: Mapping[str, Any], choice: DesignChoice = DEFAULT_CHOICE) -> WalkerDesign:
    """The safe set's constants for checked parameters (see :class:`SteppingStonesEnv`).

    ``choice`` fixes the construction's free constants (the default: the whole speed box and
    safe interval, the constants of :mod:`~safe_envs.stepping_stones.params`). ``xi_hi`` is
    ``0.95`` of the largest overshoot the impact condition allows, lowered to ``leg_reach -
    b_max - 1 mm`` where that is smaller (the certified set then stays in the capture region).
    """
    g, z0 = float(params["gravity"]), float(params["com_height"])
    swing, lift = float(params["swing_speed"]), float(params["lift_speed"])
    vx, vz, dt = choice.box_x * swing, choice.box_z * lift, float(params["dt"])
    w_min, w_max = (float(v) for v in params["stone_width"])
    g_min, g_max = (float(v) for v in params["gap"])
    height, m = float(params["stone_height"]), float(params["foot_margin"])
    omega = math.sqrt(g / z0)
    progress = choice.progress_fraction * vx
    lead_max = progress * (1.0 + omega * math.exp(omega * dt) * dt / 2.0)
    slope = choice.slope_fraction * vz / lead_max
    a_min, a_max = g_min + 2.0 * m, g_max + w_max
    w_lo, w_hi = w_min - 2.0 * m, w_max - 2.0 * m
    cap = choice.target_width
    if w_hi > cap:  # the target is the interval's last w_c (a_max stays: a <= w_c + g + W - w_c)
        if w_lo > cap:
            a_min = g_min + w_min - cap
        w_lo, w_hi = min(w_lo, cap), cap
    b_min, b_max = a_min + w_lo, a_max + w_hi
    rear = -(b_max + choice.rear_clearance)
    outer_depth = 0.5 * (b_max - rear) / slope
    floor_depth = 2.0 * height
    blend = FLOOR_BLEND * a_min
    # the floor is at -D_f where the nearest start lies (x = -a_min) and reaches 0 at the knee
    knee = -a_min + blend / 2.0 + (floor_depth + FLOOR_CLEARANCE) / slope
    floor_drop = 2.0 * vz * dt / (a_min * a_min) if a_min > 0 else math.inf
    base = WalkerDesign(
        omega=omega, vx=vx, vz=vz, swing_speed=swing, lift_speed=lift, box_x=choice.box_x,
        box_z=choice.box_z, target_width=cap, dt=dt, alpha=ALPHA_DT / dt, progress=progress,
        lead_max=lead_max, slope=slope, margin=m, a_min=a_min, a_max=a_max, w_lo=w_lo,
        w_hi=w_hi, b_min=b_min, b_max=b_max, rear=rear, outer_depth=outer_depth,
        inner_ratio=0.5 / slope, floor_depth=floor_depth, floor_slope=slope, floor_knee=knee,
        floor_blend=blend, floor_drop=floor_drop, domain_x=0.5 * a_min, xi_lo=CAPTURE_MARGIN,
        xi_hi=0.0,
        reach=float(params["leg_reach"]), gap_min=g_min, width_min=w_min, width_max=w_max,
        height=height,
    )  # fmt: skip
    xi_hi = CAPTURE_HEADROOM * float(_largest_overshoot(base, g_min + w_min, g_max + w_max))
    if b_max + xi_hi > base.reach:
        xi_hi = base.reach - b_max - REACH_CLEARANCE
    return WalkerDesign(**{**base.__dict__, "xi_hi": xi_hi})


def _largest_overshoot(d: WalkerDesign, c_min: float, c_max: float) -> float:
    """The largest ``xi_hi`` with which every touch-down starts the next step in the set.

    The impact condition of :class:`~safe_envs.stepping_stones.SteppingStonesEnv` ("Safe Set"),
    whatever the next stone.

    With the trailing foot held for the rest of the impact period, a touch-down at ``x_l =
    b - u`` (``0 <= u <= b - a``) with ``xi <= E(x_l)`` must give ``(E(x_l) - x_l) e^{omega dt}
    <= E'(-x_l)``, where the next target has ``b' = c + u`` (``c`` = the next gap plus the next
    stone's width, in ``[c_min, c_max]``). Both sides are linear in ``xi_hi``; the difference is
    concave in ``u`` and quasi-concave in ``c``, so the ends of both ranges are the worst cases.
    """
    if not (d.w_lo > 0 and d.a_min > 0):
        return 0.0
    om, vp, hold = d.omega, d.progress, math.exp(d.omega * d.dt)
    best = math.inf
    for b in np.linspace(d.b_min, d.b_max, 64):
        for u in (0.0, min(d.w_hi, b - d.a_min)):
            if u < 0:
                continue
            for c in (c_min, c_max):
                q = math.exp(-om * (c + b) / vp)  # e^{-omega (b' + x_l) / V}, b' + x_l = c + b
                shrink = math.exp(-om * u / vp)
                # lhs = ((b + xh) shrink - (b - u)) hold, rhs = (c + u + xh) q
                slope = shrink * hold - q
                free = (c + u) * q - (b * shrink - (b - u)) * hold
                if slope > 0:
                    best = min(best, free / slope)
                elif free < 0:
                    return 0.0
    return max(0.0, best)
