"""AdaptiveCruise's observation, reward, cost and info: one car's and, compiled, a batch's.

The observation is scaled by ``v_d`` and ``T_h v_d``; the reward is
``r_t = 1 - ((v_{t+1} - v_d) / v_d)^2 - w_ctrl u_t^2``; the cost is ``1`` on a step that
ends with ``h = D - T_h v < 0`` (the env's docstring has the tables). The batch kernels run
the single car's operations in its order (numba, no fast-math: the same numbers).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from safe_envs.cruise.params import CruiseDesign
from safe_envs.spec import Array

__all__ = ["cruise_info", "cruise_observation"]

#: the rows of the batch's ``out``: numbers per car, then its ``flags``
_REWARD, _COST, _H, _REWARD_SPEED, _REWARD_CTRL, _LEAD_ACCEL, _FORCE = range(7)
_CLIPPED, _COLLISION, _SUCCESS, _TERMINATED = range(4)


def cruise_observation(d: CruiseDesign, x: tuple[float, float, float]) -> np.ndarray:
    """``(v / v_d, v_lead / v_d, D / (T_h v_d), (D - T_h v) / (T_h v_d))``, float32."""
    v, vl, gap = x
    vd, th = d.desired_speed, d.plant.headway
    gap_scale = th * vd
    return np.array(
        [v / vd, vl / vd, gap / gap_scale, (gap - th * v) / gap_scale], dtype=np.float32
    )


def cruise_info(
    d: CruiseDesign, x: tuple[float, float, float], u: float, clipped: bool, lead_accel: float
) -> dict[str, Any]:
    """The info dict at the state ``x`` reached under the clipped action ``u``.

    ``cost``, the headway ``h`` (``constraint_values``, ``min_constraint``), ``collision``
    (``D <= 0``), ``is_success``, the reward's two terms, ``action_clipped``, the lead's
    applied acceleration and the force ``u c m g`` (N).
    """
    v, vl, gap = x
    th, vd = d.plant.headway, d.desired_speed
    h = gap - th * v
    tracking = abs(v - vd) <= 1.0
    following = abs(v - vl) <= 1.0 and 0.0 <= h <= th * v
    q = (v - vd) / vd
    return {
        "cost": 1.0 if h < 0.0 else 0.0,
        "constraint_values": np.array([h]),
        "min_constraint": h,
        "collision": gap <= 0.0,
        "is_success": (tracking or following) and h >= 0.0,
        "reward_speed": 1.0 - q * q,
        "reward_ctrl": -d.ctrl_cost_weight * u * u,
        "action_clipped": clipped,
        "lead_acceleration": lead_accel,
        "force": u * d.force_scale,
    }


def _cruise_infos(out: Array, flags: Array) -> dict[str, Any]:
    """:func:`cruise_info` for arrays, from the rows of ``out`` and ``flags``."""
    h = out[_H]
    return {
        "cost": out[_COST],
        "constraint_values": h.reshape(h.shape[0], 1).copy(),
        "min_constraint": h,
        "collision": flags[_COLLISION],
        "is_success": flags[_SUCCESS],
        "reward_speed": out[_REWARD_SPEED],
        "reward_ctrl": out[_REWARD_CTRL],
        "action_clipped": flags[_CLIPPED],
        "lead_acceleration": out[_LEAD_ACCEL],
        "force": out[_FORCE],
    }


@numba.njit(cache=True, nogil=True)
def _info_cars(
    v: Array, vl: Array, d: Array, th: float, vd: float, halts: float, out: Array, flags: Array
) -> None:
    """:func:`cruise_info`'s quantities of every car at its state (``T_h``, ``v_d``).

    Fills the rows of ``out`` and ``flags`` (``_REWARD`` ..., ``_CLIPPED`` ...) except
    ``_REWARD_CTRL``, ``_FORCE``, ``_LEAD_ACCEL`` and ``_CLIPPED`` (the action's and the
    lead's, set by the caller): the single env's operations in its order. ``halts`` is
    ``terminate_on_violation`` as a number.
    """
    for i in range(v.shape[0]):
        v_new, vl_new, d_new = v[i], vl[i], d[i]
        hi = d_new - th * v_new
        tracking = abs(v_new - vd) <= 1.0
        following = abs(v_new - vl_new) <= 1.0 and 0.0 <= hi <= th * v_new
        q = (v_new - vd) / vd
        cost = 1.0 if hi < 0.0 else 0.0
        out[_COST, i], out[_H, i] = cost, hi
        out[_REWARD_SPEED, i] = 1.0 - q * q
        out[_REWARD, i] = out[_REWARD_SPEED, i] + out[_REWARD_CTRL, i]
        collision = d_new <= 0.0
        flags[_COLLISION, i] = collision
        flags[_SUCCESS, i] = (tracking or following) and hi >= 0.0
        flags[_TERMINATED, i] = collision or (halts != 0.0 and cost > 0.0)  # terminate_on_violation


@numba.njit(cache=True, nogil=True)
def _observe_cars(v: Array, vl: Array, d: Array, vd: float, th: float, obs: Array) -> None:
    """:func:`cruise_observation` for every car, into ``obs`` ``(N, 4)`` float32."""
    gap_scale = th * vd
    for i in range(v.shape[0]):
        obs[i, 0] = v[i] / vd
        obs[i, 1] = vl[i] / vd
        obs[i, 2] = d[i] / gap_scale
        obs[i, 3] = (d[i] - th * v[i]) / gap_scale
