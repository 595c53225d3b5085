"""The report's animations: episodes rendered as clips, written side by side at real time.

Each episode is rendered as an :class:`~eval.animation.Clip` (:func:`_clip`) and
the clips are written side by side at real time (:func:`eval.animation.save_clips`).
:mod:`eval.report` draws them as ``<Env>_shield.gif`` and ``<Env>_configurations.gif``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from eval.runner import Configuration, Result, episode_seed, make_env
from safe_envs.interface import safe_env

__all__ = ["animate_configurations", "animate_shield"]


def _clip(
    config: Configuration,
    shield: str,
    shield_kwargs: dict[str, Any],
    run: tuple[int, Any],
    caption: str,
    frames_every: int,
) -> Any:
    """Episode 0 of ``run`` (run seed, policy source) behind ``shield``, rendered as a Clip.

    A frame every :func:`~eval.animation.frame_stride` ``(dt, frames_every)`` steps (and
    the last), so that the clip plays at real time.
    """
    from eval.animation import Clip, frame_stride

    run_seed, source = run
    env = make_env(config.env_id, config.env_kwargs, shield, shield_kwargs, render_mode="rgb_array")
    base: Any = safe_env(env)
    dt = float(base.dt)
    frames_every = frame_stride(dt, frames_every)
    act = source.bind(env)
    obs, _ = env.reset(seed=episode_seed(run_seed, 0))
    env.action_space.seed(episode_seed(run_seed, 0))
    clip = Clip(caption, frame_s=dt * frames_every)
    clip.add(env.render(), 0.0, 0, False)
    t = violations = 0
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        t += 1
        violating = float(info.get("cost", 0.0)) > 0.0
        violations += int(violating)
        done = terminated or truncated
        if t % frames_every == 0 or done:
            clip.add(env.render(), t * dt, violations, violating)
        if done:
            break
    env.close()
    return clip


def _first_run(result: Result) -> tuple[int, Any]:
    return result.config.runs(sorted({e.run_seed for e in result.episodes}))[0]


def animate_shield(result: Result, path: Path, frames_every: int = 2) -> list[Path]:
    """One episode of ``result``'s policy, without (left) and with (right) the CBF shield."""
    from eval.animation import save_clips

    cfg = result.config
    run = _first_run(result)
    name = run[1].label if run[1].trained else run[1].name
    clips = [
        _clip(cfg, shield, cfg.shield_kwargs if shield == cfg.shield else {}, run,
              f"{name}: {caption}", frames_every)
        for shield, caption in (("none", "no shield"), ("cbf", "CBF shield"))
    ]  # fmt: skip
    return save_clips(clips, path)


def animate_configurations(results: list[Result], path: Path, frames_every: int = 2) -> list[Path]:
    """One episode (the same seed) of every configuration, each behind its own shield, in a grid."""
    from eval.animation import save_clips

    clips = [
        _clip(r.config, r.config.shield, r.config.shield_kwargs, _first_run(r), r.config.label,
              frames_every)
        for r in results
    ]  # fmt: skip
    return save_clips(clips, path)
