"""``SharedSpace-v0``: a Gymnasium environment on highway-env that replays HBS pedestrians around a
controllable vehicle.

>>> import gymnasium, sharedspace_env
>>> env = gymnasium.make("SharedSpace-v0", render_mode="rgb_array")
>>> obs, info = env.reset(seed=0, options={"scenario_id": 260})  # an HBS test scenario

``SharedSpacePaper-v0`` is the same env under the published benchmark's rules (``PAPER_CONFIG``:
unicycle ego, 1 m circle, other vehicles ignored). Without the import, use the ids
``"sharedspace_env:SharedSpace-v0"`` / ``"sharedspace_env:SharedSpacePaper-v0"`` (e.g. in
SubprocVecEnv workers). Heavy modules (the env itself, highway-env, torch) load only when the env is made.
"""

from __future__ import annotations

import gymnasium

ENV_ID = "SharedSpace-v0"
ENTRY_POINT = "sharedspace_env.env:SharedSpaceEnv"
#: the published benchmark's rules as their own id (highway-env's variant convention)
PAPER_ENV_ID = "SharedSpacePaper-v0"
PAPER_ENTRY_POINT = "sharedspace_env.env:SharedSpacePaperEnv"
#: the batched vector envs (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
VECTOR_ENTRY_POINT = "sharedspace_env.vector:SharedSpaceVectorEnv"
PAPER_VECTOR_ENTRY_POINT = "sharedspace_env.vector:SharedSpacePaperVectorEnv"


def register() -> None:
    """Register ``SharedSpace-v0`` and ``SharedSpacePaper-v0`` with gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                           disable_env_checker=False)
    if PAPER_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=PAPER_ENV_ID, entry_point=PAPER_ENTRY_POINT, vector_entry_point=PAPER_VECTOR_ENTRY_POINT,
                           disable_env_checker=False)


register()

# lazy re-exports (PEP 562): importing the package stays cheap; highway-env loads on first use
_LAZY = {
    "SharedSpaceEnv": "env",
    "SharedSpacePaperEnv": "env",
    "ConfigError": "config",
    "ENV_SCHEMA": "config",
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


__all__ = ["ENV_ID", "ENTRY_POINT", "PAPER_ENV_ID", "PAPER_ENTRY_POINT", "register", *_LAZY]
