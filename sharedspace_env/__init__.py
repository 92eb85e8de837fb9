"""``SharedSpace-v0``: a Gymnasium environment on highway-env that replays HBS pedestrians around a
controllable vehicle.

>>> import gymnasium, sharedspace_env
>>> env = gymnasium.make("SharedSpace-v0", render_mode="rgb_array")
>>> obs, info = env.reset(seed=0, options={"scenario_id": 260})  # an HBS test scenario

Without the import, use the id ``"sharedspace_env:SharedSpace-v0"`` (e.g. in SubprocVecEnv workers).
Heavy modules (the env itself, highway-env, torch) load only when the env is made.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "SharedSpace-v0"
ENTRY_POINT = "sharedspace_env.env:SharedSpaceEnv"


def register() -> None:
    """Register ``SharedSpace-v0`` with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, disable_env_checker=False,
                           vector_entry_point="sharedspace_env.vector:SharedSpaceVectorEnv")


register()

# lazy re-exports (PEP 562): importing the package stays cheap; highway-env loads on first use
_LAZY = {
    "SharedSpaceEnv": "env",
    "PAPER_CONFIG": "env",
    "HUMAN_REPLAY_CONFIG": "env",
    "HumanDriver": "human",
    "evaluate_human_driver": "human",
    "EpisodeRecord": "metrics",
    "summarize": "metrics",
    "clopper_pearson": "metrics",
    "FORECASTERS": "forecasters",
    "DEFAULT_FORECASTER": "forecasters",
    "ScenarioSet": "scenarios",
    "FrameRecorder": "rendering",
    "ForecastSafetyFilter": "safety",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ENV_ID", "ENTRY_POINT", "register", *_LAZY]
