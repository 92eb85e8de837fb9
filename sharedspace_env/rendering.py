"""Rendering: a highway-env ``EnvViewer`` with a fixed camera over the whole plaza.

Drawn: the plaza (highway-env's road graphics of the one wide lane), the ego's sensor range, each
observed pedestrian's forecast as dots fading with the horizon, pedestrians (orange), other cars
(blue) and cyclists (purple) from the replayed road objects, the goal landmark and its radius,
and the ego (highway-env's vehicle sprite, green); with ``render_reference_path`` also the
recorded (human) car's path of the scenario, in white; with ``render_legend`` (default) a legend
of these colours in the bottom-left corner.

Headless rendering: ``render_mode="rgb_array"`` with ``SDL_VIDEODRIVER=offscreen``. highway-env draws
nothing under ``SDL_VIDEODRIVER=dummy`` (every frame black); this viewer switches a ``dummy`` driver
to ``offscreen`` before pygame opens its display (and draws anyway if the display is already open),
refuses ``render_mode="human"`` under ``dummy`` with the fix named, and raises if the first frame is
still all black.
"""

from __future__ import annotations

import os

import numpy as np
import pygame
from highway_env.envs.common.graphics import EnvViewer
from highway_env.road.graphics import RoadGraphics, RoadObjectGraphics
from highway_env.vehicle.graphics import VehicleGraphics

from predictor.data import AgentClass

PEDESTRIAN_COLOR = (240, 130, 20)
OBSERVED_PEDESTRIAN_COLOR = (220, 40, 40)
CAR_COLOR = (40, 90, 220)
CYCLIST_COLOR = (170, 40, 200)
FORECAST_COLOR = (255, 230, 60)
SENSOR_COLOR = (140, 200, 255)
GOAL_COLOR = (30, 160, 60)
REFERENCE_PATH_COLOR = (235, 235, 235)
EGO_COLOR = VehicleGraphics.EGO_COLOR
BACKGROUND = RoadGraphics.__dict__.get("BACKGROUND", (100, 100, 100))

_CLASS_COLORS = {
    int(AgentClass.PEDESTRIAN): PEDESTRIAN_COLOR,
    int(AgentClass.VEHICLE): CAR_COLOR,
    int(AgentClass.CYCLIST): CYCLIST_COLOR,
}


def _blend(color, towards, t: float):
    return tuple(int(round(c + (b - c) * t)) for c, b in zip(color, towards, strict=True))


def _font(size: int):
    # a fresh font each frame: any viewer's close() calls pygame.quit(), which invalidates fonts
    if not pygame.font.get_init():
        pygame.font.init()
    return pygame.font.Font(None, size)


def headless_driver_fix(render_mode: str | None) -> None:
    """Make ``SDL_VIDEODRIVER=dummy`` (black frames in highway-env) render: switch it to ``offscreen``
    before pygame opens its display; refuse a human window under it with one line naming the fix."""
    if os.environ.get("SDL_VIDEODRIVER") != "dummy":
        return
    if render_mode == "human":
        raise RuntimeError("render_mode='human' needs a display, but SDL_VIDEODRIVER=dummy shows nothing: unset "
                           "SDL_VIDEODRIVER, or render headless with render_mode='rgb_array' and "
                           "SDL_VIDEODRIVER=offscreen")
    if not pygame.display.get_init():
        os.environ["SDL_VIDEODRIVER"] = "offscreen"


class SharedSpaceViewer(EnvViewer):
    """Fixed camera: the plaza fills the window; a one-line status at the top left, a legend at the bottom left."""

    def _hud(self, surf) -> None:
        env = self.env
        font = _font(20)
        sc = env.scenario
        text = (
            f"scenario {sc.scenario_id} (car {sc.agent_id})  t = {env._step_count * env.data_dt:4.1f} s  "
            f"v = {env.vehicle.speed:4.2f} m/s  d_ped = {env._min_distance:5.2f} m  "
            f"forecaster {env.forecaster_options['type']}"
        )
        surf.blit(font.render(text, True, (255, 255, 255)), (6, 18))

    def legend_entries(self) -> list[tuple[str, tuple[int, int, int]]]:
        """(label, colour) of every kind of thing this frame can show, in drawing order."""
        env, cfg = self.env, self.env.config
        entries = [("ego", EGO_COLOR), ("pedestrian", PEDESTRIAN_COLOR),
                   ("observed pedestrian", OBSERVED_PEDESTRIAN_COLOR)]
        if cfg["render_forecasts"] and env.forecaster.provides_forecasts:
            entries.append(("forecast", FORECAST_COLOR))
        entries += [("car", CAR_COLOR), ("cyclist", CYCLIST_COLOR), ("goal", GOAL_COLOR)]
        if cfg["render_sensor_range"]:
            entries.append(("sensor range", SENSOR_COLOR))
        if cfg["render_reference_path"]:
            entries.append(("recorded path", REFERENCE_PATH_COLOR))
        return entries

    def _legend(self, surf) -> None:
        font = _font(16)
        entries = self.legend_entries()
        labels = [font.render(text, True, (255, 255, 255)) for text, _ in entries]
        row, swatch, pad = max(lab.get_height() for lab in labels) + 2, 10, 4
        width = pad * 3 + swatch + max(lab.get_width() for lab in labels)
        height = pad * 2 + row * len(entries)
        top = surf.get_height() - height - 4
        box = pygame.Surface((width, height), pygame.SRCALPHA)
        box.fill((0, 0, 0, 150))
        surf.blit(box, (4, top))
        for i, ((_, color), label) in enumerate(zip(entries, labels, strict=True)):
            y = top + pad + i * row
            pygame.draw.rect(surf, color, (4 + pad, y + (row - swatch) // 2, swatch, swatch))
            surf.blit(label, (4 + 2 * pad + swatch, y))

    def __init__(self, env, config: dict | None = None) -> None:
        headless_driver_fix(env.render_mode)
        super().__init__(env, config)
        # highway-env stops drawing under the dummy driver; rgb_array frames are drawn in memory anyway
        self.enabled = True
        self._frame_checked = False
        pygame.display.set_caption("SharedSpace-v0")
        lo, hi = env.plaza_bounds
        w, h = self.config["screen_width"], self.config["screen_height"]
        zoom = float(env.config.get("render_zoom", 1.0))
        self.sim_surface.scaling = 0.98 * zoom * min(w / (hi[0] - lo[0]), h / (hi[1] - lo[1]))
        self.sim_surface.centering_position = [0.5, 0.5]

    def check_frame(self, frame: np.ndarray | None) -> None:
        """Refuse a first frame that is all black (a video driver that draws nothing), naming the fix."""
        if self._frame_checked or frame is None:
            return
        self._frame_checked = True
        if not frame.any():
            driver = os.environ.get("SDL_VIDEODRIVER", "(unset)")
            raise RuntimeError(f"the first rendered frame is all black (SDL_VIDEODRIVER={driver} draws nothing): "
                               "render headless with SDL_VIDEODRIVER=offscreen")

    def window_position(self) -> np.ndarray:
        if self.env.config.get("render_zoom", 1.0) > 1.0:  # closer: the camera follows the ego
            return np.array(self.env.vehicle.position, dtype=float)
        lo, hi = self.env.plaza_bounds
        return 0.5 * (lo + hi)

    def display(self) -> None:
        if not self.enabled:
            return
        env, surf = self.env, self.sim_surface
        surf.move_display_window_to(self.window_position())
        RoadGraphics.display(env.road, surf)
        ego = env.vehicle
        cfg = env.config

        if cfg["render_reference_path"] and len(env.scenario.track) > 1:
            points = [surf.vec2pix(q) for q in env.scenario.track]
            pygame.draw.lines(surf, REFERENCE_PATH_COLOR, False, points, 2)

        if cfg["render_sensor_range"]:
            sensor_range = env.observation_type.sensor_range
            pygame.draw.circle(surf, SENSOR_COLOR, surf.vec2pix(ego.position), max(surf.pix(sensor_range), 1), 1)

        goal = env.goal
        goal.hit = bool(env._success)  # highway-env draws a reached landmark green
        pygame.draw.circle(surf, GOAL_COLOR, surf.vec2pix(goal.position), max(surf.pix(cfg["goal_radius"]), 2), 2)
        RoadObjectGraphics.display(goal, surf, offscreen=self.offscreen)

        objects = env.sync_road_objects()
        observed = set(env.perception.pedestrians.cols.tolist()) if env.perception is not None else set()
        present_cols = env._crowd_idx

        if cfg["render_forecasts"] and env.perception is not None and env.forecaster.provides_forecasts:
            fc = env.perception.pedestrians.forecast_world  # (K, H, 2)
            H = fc.shape[1] if fc.ndim == 3 else 0
            for k in range(H):
                color = _blend(FORECAST_COLOR, (100, 100, 100), k / max(H, 1) * 0.8)
                r = max(surf.pix(0.25 * (1 - 0.5 * k / max(H, 1))), 1)
                for p in fc[:, k]:
                    pygame.draw.circle(surf, color, surf.vec2pix(p), r)

        for obj, col in zip(objects, present_cols, strict=True):
            color = _CLASS_COLORS.get(obj.agent_class, PEDESTRIAN_COLOR)
            if obj.agent_class == int(AgentClass.PEDESTRIAN) and col in observed:
                color = OBSERVED_PEDESTRIAN_COLOR
            radius = max(surf.pix(obj.LENGTH / 2), 4)
            pygame.draw.circle(surf, color, surf.vec2pix(obj.position), radius)

        if cfg["ego_shape"] == "circle":
            pygame.draw.circle(surf, EGO_COLOR, surf.vec2pix(ego.position), max(surf.pix(cfg["ego_radius"]), 2))
        VehicleGraphics.display(ego, surf, offscreen=self.offscreen)
        self._hud(surf)
        if cfg["render_legend"]:
            self._legend(surf)

        if not self.offscreen:
            self.screen.blit(surf, (0, 0))
            if cfg["real_time_rendering"]:
                self.clock.tick(cfg["simulation_frequency"])
            pygame.display.flip()


class FrameRecorder:
    """Collects every simulation frame (10 Hz) of an env, like gymnasium's ``RecordVideo`` but without
    moviepy: ``rec = FrameRecorder(env)``; run episodes; ``rec.save("run.mp4", fps=...)`` via imageio.

    It plugs into highway-env's ``set_record_video_wrapper`` hook, so intermediate sub-steps are
    rendered only while ``rec.recording`` is True.
    """

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self.frames: list[np.ndarray] = []
        self.recording = True
        self.frames_per_sec = self.env.config["simulation_frequency"]
        self.env.set_record_video_wrapper(self)

    def _capture_frame(self) -> None:
        frame = self.env.render()
        if frame is not None:
            self.frames.append(frame)

    def capture(self) -> None:
        """Capture the current (decision) frame; call after ``reset`` and each ``step``."""
        if self.recording:
            self._capture_frame()

    def save(self, path, fps: int | None = None) -> str:
        """Write the frames to ``path`` (.mp4 needs imageio-ffmpeg, .gif works with imageio alone)."""
        import imageio.v2 as imageio

        if not self.frames:
            raise ValueError("no frames captured")
        import os

        from predictor.data.atomic import atomic_path

        fps = fps or self.frames_per_sec
        path = str(path)
        suffix = os.path.splitext(path)[1] or ".mp4"
        with atomic_path(path, suffix=suffix) as tmp:  # no half-written video on failure
            if suffix == ".gif":
                imageio.mimsave(tmp, self.frames, duration=1.0 / fps, loop=0)
            else:
                imageio.mimsave(tmp, self.frames, fps=fps, macro_block_size=1)
        return path
