"""PPO driver for SharedSpace-v0 and its evaluation.

- ``python -m agents.train --help``: train a stable-baselines3 PPO policy on the train split,
  selecting the checkpoint with the best validation success rate.
- ``python -m agents.evaluate --help``: run a policy (a trained one, ``human`` or
  ``constant-speed``) over every scenario of a split and print the benchmark table; a trained
  policy runs on the env it was trained on (:mod:`agents.policy`).
- Bundled trained policies: ``ppo_paper_pcg`` (trained with PCG forecasts, the demo's) and
  ``ppo_paper_cv`` (constant-velocity forecasts), e.g. ``python -m agents.evaluate --policy
  ppo_paper_pcg``; see ``agents/policies/*/MODEL_CARD.md``.
- ``python -m agents.bundle RUN_DIR --name NAME``: package a trained run as a bundled policy.

Sub-modules are imported lazily (torch and stable-baselines3 are heavy).
"""

__all__ = ["config", "errors", "extractor", "normalize", "policy", "train", "evaluate", "video"]
