"""Running one episode of a SharedSpace env: the one episode runner every evaluation uses."""

from __future__ import annotations

from typing import Any, Callable


def run_episode(
    env,
    act: Callable[[Any], Any],
    scenario_id: int,
    *,
    start_frame: int | None = None,
    seed: int = 0,
    frames: list | None = None,
    on_reset: Callable[[Any, Any, dict], None] | None = None,
    on_step: Callable[[Any, dict], None] | None = None,
) -> tuple[list[dict], float]:
    """Reset ``env`` to ``scenario_id`` (at track index ``start_frame`` if given) and step it with
    ``act(observation) -> action`` until the episode ends.

    Args:
        frames: if a list, receives ``env.render()`` after the reset and after every step.
        on_reset: called as ``on_reset(env, observation, info)`` after the reset (e.g. a policy's reset).
        on_step: called as ``on_step(env, info)`` after every step.

    Returns:
        (the reset info followed by every step's info, the episode's summed reward).
    """
    options: dict[str, Any] = {"scenario_id": int(scenario_id)}
    if start_frame is not None:
        options["start_frame"] = int(start_frame)
    obs, info = env.reset(seed=seed, options=options)
    if on_reset is not None:
        on_reset(env, obs, info)
    infos, total = [info], 0.0
    if frames is not None:
        frames.append(env.render())
    while True:
        obs, reward, terminated, truncated, info = env.step(act(obs))
        infos.append(info)
        total += float(reward)
        if frames is not None:
            frames.append(env.render())
        if on_step is not None:
            on_step(env, info)
        if terminated or truncated:
            return infos, total
