"""AdaptiveCruise's lead profiles: the lead car's acceleration command, period by period.

The five profiles (``constant``, ``sinusoidal``, ``stop_and_go``, ``hard_braking``,
``random``) are described in :class:`~safe_envs.cruise.env.AdaptiveCruiseEnv`'s docstring
(Lead Profiles); the command is clamped afterwards to ``[-lead_max_brake,
lead_max_accel]`` by the lead's motion (:func:`safe_envs.cruise.dynamics._lead_motion`).
One car (:func:`start_lead_profile`, :func:`lead_command`: the single env's) and a batch
(:func:`lead_commands`: the native vector env's) draw the same numbers from the same
generators in the same order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from safe_envs.cruise.params import CruiseDesign
from safe_envs.spec import Array

__all__ = ["LeadState", "lead_command", "lead_commands", "start_lead_profile"]

_CRUISE, _BRAKE, _WAIT, _RECOVER = 0, 1, 2, 3  # the lead's phases (stop_and_go, hard_braking)
_PHASE_NAMES = ("cruise", "brake", "wait", "recover")  # LeadState's names of the codes
#: how many numbers each lead profile draws when an episode starts
_PROFILE_DRAWS = {"sinusoidal": 2, "stop_and_go": 1, "hard_braking": 1}


class LeadState(NamedTuple):
    """Where a lead profile is between two periods."""

    phase: str  # stop_and_go, hard_braking: "cruise", "brake", "wait" or "recover"
    left: float  # s left in the phase (random: in the held acceleration)
    param: float  # sinusoidal: the phase offset; random: the acceleration; else the phase's
    period: float  # sinusoidal: the period P, s


def _uniform(r: Any, low: float, high: float) -> Any:
    """``Generator.uniform(low, high)`` from the generator's ``random()`` draw(s) ``r``.

    numpy computes ``low + (high - low) * random()``; so does this, elementwise.
    """
    return low + (high - low) * r


def start_lead_profile(d: CruiseDesign, rng: np.random.Generator, s: LeadState) -> LeadState:
    """The profile's state at the start of an episode (from ``s``, the previous one)."""
    prof = d.lead_profile
    s = s._replace(phase="cruise", param=0.0)
    if prof == "sinusoidal":
        param = rng.uniform(-math.pi, math.pi)
        return s._replace(param=param, period=rng.uniform(8.0, 16.0))
    if prof in ("stop_and_go", "hard_braking"):
        left = rng.uniform(3.0, 8.0) if prof == "stop_and_go" else (rng.uniform(2.0, 8.0))
        return s._replace(left=left)
    if prof == "random":
        return s._replace(left=0.0)
    return s


def lead_command(
    d: CruiseDesign, rng: np.random.Generator, s: LeadState, v_l: float, t: float
) -> tuple[float, LeadState]:
    """The profile's acceleration for the coming period (before clipping) and its next state.

    ``v_l`` is the lead's speed and ``t`` the time (s) at the period's start.
    """
    prof, dt = d.lead_profile, d.dt
    a_max, b_max = d.plant.lead_max_accel, d.plant.lead_max_brake
    if prof == "constant":
        return 0.0, s
    if prof == "sinusoidal":
        amp = 0.6 * min(a_max, b_max)
        return amp * math.sin(2 * math.pi * t / s.period + s.param), s
    phase, left, param = s.phase, s.left, s.param
    if prof == "random":
        if left <= 0.0:
            param = rng.uniform(-b_max, a_max)
            left = rng.uniform(0.5, 3.0)
        left -= dt
        return param, s._replace(left=left, param=param)
    # stop_and_go and hard_braking: a small state machine
    cruise_speed = d.lead_speed
    if phase == "cruise":
        left -= dt
        if left <= 0.0:
            phase = "brake"
            if prof == "stop_and_go":
                param, left = rng.uniform(0.5, 1.0) * b_max, math.inf
            else:
                param, left = b_max, rng.uniform(1.0, 6.0)
        return (cruise_speed - v_l) / dt, LeadState(phase, left, param, s.period)
    if phase == "brake":
        left -= dt
        if v_l <= 0.0 or left <= 0.0:
            phase = "wait" if prof == "stop_and_go" else "recover"
            left = rng.uniform(1.0, 4.0) if prof == "stop_and_go" else 0.0
            param = rng.uniform(0.3, 1.0) * a_max
            return 0.0, LeadState(phase, left, param, s.period)
        return -param, s._replace(left=left)
    if phase == "wait":
        left -= dt
        if left <= 0.0:
            phase = "recover"
        return 0.0, s._replace(phase=phase, left=left)
    # recover: accelerate back to the cruise speed, then cruise again
    if v_l >= cruise_speed - 1e-9:
        left = rng.uniform(3.0, 8.0) if prof == "stop_and_go" else (rng.uniform(2.0, 8.0))
        return (cruise_speed - v_l) / dt, s._replace(phase="cruise", left=left)
    return min(param, (cruise_speed - v_l) / dt), s


def lead_commands(
    d: CruiseDesign,
    phases: tuple[Array, Array, Array],
    t: Array,
    period: Array,
    vl: Array,
    generators: Callable[[int], np.random.Generator],
) -> tuple[Array, tuple[Array, Array, Array]]:
    """:func:`lead_command` for a batch of leads: the commands and the next phases.

    ``phases = (phase codes, time left, param)`` (``_CRUISE`` ...; not changed: the next
    ones are new arrays), ``t``, ``period`` and the speeds ``vl`` one entry per lead;
    ``generators(p)`` is lead ``p``'s own generator, drawn from as :func:`lead_command`
    draws (one ``random()`` per ``uniform``).
    """
    prof, dt = d.lead_profile, d.dt
    a_max, b_max = d.plant.lead_max_accel, d.plant.lead_max_brake
    if prof == "constant":
        return np.zeros(vl.shape[0]), phases
    if prof == "sinusoidal":
        amp = 0.6 * min(a_max, b_max)
        return amp * np.sin(2 * math.pi * t / period + phases[2]), phases
    phase, left, param = phases[0].copy(), phases[1].copy(), phases[2].copy()
    if prof == "random":
        for p in np.flatnonzero(left <= 0.0).tolist():
            pair = generators(p).random(2)
            param[p], left[p] = _uniform(pair[0], -b_max, a_max), _uniform(pair[1], 0.5, 3.0)
        return param, (phase, left - dt, param)
    cmd = _phase_machine_commands(d, phase, left, param, vl, generators)
    return cmd, (phase, left, param)


def _phase_machine_commands(
    d: CruiseDesign,
    phase: Array,
    left: Array,
    param: Array,
    vl: Array,
    generators: Callable[[int], np.random.Generator],
) -> Array:
    """stop_and_go and hard_braking: :func:`lead_command`'s state machine, one branch per phase.

    Updates ``phase``, ``left`` and ``param`` in place; returns the commands.
    """
    sng, dt = d.lead_profile == "stop_and_go", d.dt
    a_max, b_max = d.plant.lead_max_accel, d.plant.lead_max_brake
    cruise_speed = d.lead_speed
    track = (cruise_speed - vl) / dt
    cmd = np.zeros(vl.shape[0])
    in_cruise, in_brake = phase == _CRUISE, phase == _BRAKE
    in_wait, in_recover = phase == _WAIT, phase == _RECOVER
    if in_cruise.any():
        left[in_cruise] = left[in_cruise] - dt
        cmd[in_cruise] = track[in_cruise]
        for p in np.flatnonzero(in_cruise & (left <= 0.0)).tolist():
            phase[p] = _BRAKE
            if sng:
                r = generators(p).random()
                param[p], left[p] = _uniform(r, 0.5, 1.0) * b_max, math.inf
            else:
                param[p] = b_max
                left[p] = _uniform(generators(p).random(), 1.0, 6.0)
    if in_brake.any():
        left[in_brake] = left[in_brake] - dt
        done = in_brake & ((vl <= 0.0) | (left <= 0.0))
        braking = in_brake & ~done
        cmd[braking] = -param[braking]
        for p in np.flatnonzero(done).tolist():
            rng = generators(p)
            phase[p] = _WAIT if sng else _RECOVER
            left[p] = _uniform(rng.random(), 1.0, 4.0) if sng else 0.0
            param[p] = _uniform(rng.random(), 0.3, 1.0) * a_max
    if in_wait.any():
        left[in_wait] = left[in_wait] - dt
        phase[in_wait & (left <= 0.0)] = _RECOVER
    if in_recover.any():
        back = in_recover & (vl >= cruise_speed - 1e-9)
        for p in np.flatnonzero(back).tolist():
            phase[p] = _CRUISE
            r = generators(p).random()
            left[p] = _uniform(r, 3.0, 8.0) if sng else _uniform(r, 2.0, 8.0)
        cmd[back] = track[back]
        rest = in_recover & ~back
        cmd[rest] = np.minimum(param[rest], track[rest])
    return cmd
