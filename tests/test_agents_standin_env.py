"""A small stand-in for SharedSpace-v0 with the agreed observation layout, for the agents tests.

It is a plain Gymnasium env (no highway-env): a unicycle ego at 2 Hz, pedestrians moving at
constant velocity, a goal. Splits: train = ids 0-9 (random scenes), validation = ids 10-13 (random
scenes), test = ids 14-17 (hand-built scenes whose outcomes under a constant action are worked
out by hand in ``HAND_SCENES``). Registered as ``test_agents_standin_env:StandIn-v0`` so that
``SubprocVecEnv`` workers can make it by id, like ``sharedspace_env:SharedSpace-v0``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ENV_ID = "test_agents_standin_env:StandIn-v0"
SPLITS = {"train": list(range(0, 10)), "validation": list(range(10, 14)), "test": list(range(14, 18))}
EGO_RADIUS, PED_RADIUS, GOAL_TOL, DT = 1.0, 0.3, 2.0, 0.5
V_MAX = 4.0  # action[0] = 0 -> 2 m/s

# Test scenes. Ego starts at (0, 0) heading +x; with action (0, 0) it drives 1 m per step.
# goal, pedestrians as (x, y, vx, vy), max steps.
HAND_SCENES = {
    14: dict(goal=(10.0, 0.0), peds=[], max_steps=10),  # goal within 2 m after 8 steps
    15: dict(goal=(10.0, 0.0), peds=[(5.0, 0.0, 0.0, 0.0)], max_steps=10),  # intrusion at x=3, collision at x=4
    16: dict(goal=(-10.0, 0.0), peds=[], max_steps=10),  # goal behind: timeout after 10 steps
    17: dict(goal=(10.0, 0.0), peds=[(5.0, 2.0, 0.0, 0.0)], max_steps=10),  # intrusions at x=4,5,6; success at 8
}


class StandInUnicycle:
    """The part of SharedSpace-v0's ``Unicycle`` action type that the baseline policies read: action[0]
    commands a speed on [0, V_MAX] m/s, action[1] turns by ``action[1] * max_heading_change`` rad."""

    max_heading_change = 0.1

    @staticmethod
    def speed_action(speed: float) -> float:
        return 2.0 * speed / V_MAX - 1.0


class StandInScenarios:
    """The part of SharedSpace-v0's ScenarioSet that the evaluation uses."""

    def split_ids(self, split: str) -> list[int]:
        return list(SPLITS[split])


class StandInEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, config: dict | None = None, render_mode: str | None = None):
        cfg = {"split": "train", "n_pedestrians": 8, "n_vehicles": 2, "forecast_covariance": False,
               "action": {"type": "Unicycle"}}
        unknown = set(config or {}) - set(cfg)
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}; valid: {sorted(cfg)}")
        cfg.update(config or {})
        self.config = cfg
        self.render_mode = render_mode
        self.scenarios = StandInScenarios()
        self.action_type = StandInUnicycle()
        width = 34 if cfg["forecast_covariance"] else 16
        n, nv = cfg["n_pedestrians"], cfg["n_vehicles"]
        big = 1e3
        self.observation_space = spaces.Dict(
            {
                "ego": spaces.Box(-big, big, (7,), np.float32),
                "pedestrians": spaces.Box(-big, big, (n, width), np.float32),
                "pedestrians_mask": spaces.Box(0.0, 1.0, (n,), np.float32),
                "vehicles": spaces.Box(-big, big, (nv, width), np.float32),
                "vehicles_mask": spaces.Box(0.0, 1.0, (nv,), np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

    # scenes -------------------------------------------------------------------------------
    def _scene(self, scenario_id: int) -> dict:
        if scenario_id in HAND_SCENES:
            return HAND_SCENES[scenario_id]
        rng = np.random.default_rng(1000 + scenario_id)
        angle = rng.uniform(-0.6, 0.6)
        dist = rng.uniform(10.0, 16.0)
        peds = []
        for _ in range(rng.integers(0, 6)):
            peds.append((rng.uniform(2, 14), rng.uniform(-6, 6), rng.uniform(-1, 1), rng.uniform(-1, 1)))
        return dict(goal=(dist * np.cos(angle), dist * np.sin(angle)), peds=peds, max_steps=30)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"scenario_id", "start_frame"}
        if unknown:
            raise KeyError(f"unknown reset options {sorted(unknown)}")
        ids = SPLITS[self.config["split"]]
        if "scenario_id" in options:
            sid = int(options["scenario_id"])
            if sid not in ids:
                raise ValueError(f"scenario_id {sid} is not in split {self.config['split']!r} (ids {ids[0]}-{ids[-1]})")
        else:
            sid = int(self.np_random.choice(ids))
        scene = self._scene(sid)
        self.scenario_id = sid
        self.goal = np.asarray(scene["goal"], dtype=np.float64)
        self.peds = np.asarray(scene["peds"], dtype=np.float64).reshape(-1, 4)
        self.max_steps = scene["max_steps"]
        # start_frame k (default 5): the ego takes over k - 5 frames later, 1 m further along +x
        self.pos = np.array([float(options.get("start_frame", 5) - 5), 0.0])
        self.heading = 0.0
        self.speed = 2.0
        self.t = 0
        self.travelled = 0.0
        return self._obs(), self._info(False, False, False)

    def _ped_positions(self, t: float) -> np.ndarray:
        return self.peds[:, :2] + self.peds[:, 2:] * t * DT

    def _surface_distance(self) -> np.ndarray:
        return np.linalg.norm(self._ped_positions(self.t) - self.pos, axis=1) - EGO_RADIUS - PED_RADIUS

    def _to_ego(self, xy: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.heading), np.sin(self.heading)
        d = xy - self.pos
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)

    def _obs(self) -> dict:
        n = self.config["n_pedestrians"]
        width = self.observation_space["pedestrians"].shape[1]
        peds = np.zeros((n, width), np.float32)
        mask = np.zeros(n, np.float32)
        if len(self.peds):
            now = self._ped_positions(self.t)
            rel = self._to_ego(now)
            c, s = np.cos(self.heading), np.sin(self.heading)
            v = self.peds[:, 2:]
            rel_v = np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=-1)
            future = self._to_ego(np.stack([self._ped_positions(self.t + k) for k in range(1, 7)], axis=1))
            order = np.argsort(np.linalg.norm(rel, axis=1))[:n]
            rows = np.concatenate([rel, rel_v, future.reshape(len(rel), 12)], axis=1)[order]
            peds[: len(rows), :16] = rows
            mask[: len(rows)] = 1.0
        goal = self._to_ego(self.goal)
        ego = np.array([self.speed, np.cos(self.heading), np.sin(self.heading), goal[0], goal[1],
                        np.linalg.norm(goal), (self.max_steps - self.t) * DT], np.float32)
        nv = self.config["n_vehicles"]
        return {
            "ego": ego,
            "pedestrians": peds,
            "pedestrians_mask": mask,
            "vehicles": np.zeros((nv, width), np.float32),
            "vehicles_mask": np.zeros(nv, np.float32),
        }

    def _info(self, success, collision, timeout) -> dict:
        d = self._surface_distance()
        dmin = float(d.min()) if len(d) else float("inf")
        return {
            "scenario_id": self.scenario_id,
            "is_success": bool(success),
            "collision": bool(collision),
            "vehicle_collision": False,
            "out_of_bounds": False,
            "timeout": bool(timeout),
            "min_distance": dmin,
            "intrusion": bool(dmin < 1.0),
            "speed": float(self.speed),
            "distance_travelled": float(self.travelled),
        }

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.speed = (action[0] + 1.0) / 2.0 * V_MAX
        self.heading += StandInUnicycle.max_heading_change * action[1]
        before = np.linalg.norm(self.goal - self.pos)
        step = self.speed * DT * np.array([np.cos(self.heading), np.sin(self.heading)])
        self.pos = self.pos + step
        self.travelled += float(np.linalg.norm(step))
        self.t += 1
        dist = np.linalg.norm(self.goal - self.pos)
        d = self._surface_distance()
        collision = bool(len(d) and d.min() < 0.0)
        success = (not collision) and dist <= GOAL_TOL
        timeout = (not collision) and (not success) and self.t >= self.max_steps
        reward = (before - dist) + 10.0 * success - 20.0 * collision
        if len(d) and 0.0 <= d.min() < 1.0:
            reward -= 2.0 * (1.0 - d.min())
        info = self._info(success, collision, timeout)
        return self._obs(), float(reward), bool(success or collision), bool(timeout), info

    def render(self):
        frame = np.full((64, 64, 3), 255, np.uint8)
        x, y = np.clip((self.pos * 2 + 32).astype(int), 0, 63)
        frame[max(0, y - 2) : y + 3, max(0, x - 2) : x + 3] = (0, 0, 255)
        return frame


if ENV_ID.split(":")[1] not in gym.registry:
    gym.register(id=ENV_ID.split(":")[1], entry_point=StandInEnv)


import pytest  # noqa: E402


@pytest.mark.filterwarnings("ignore:Your observation .* has an unconventional shape")
def test_standin_env_passes_the_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(StandInEnv(), skip_render_check=True)
    sb3_check_env(StandInEnv())


def test_standin_hand_scene_15_collides_at_step_4():
    env = StandInEnv({"split": "test"})
    env.reset(options={"scenario_id": 15})
    for step in range(1, 5):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert info["intrusion"] == (step >= 3)
    assert terminated and info["collision"] and not truncated
