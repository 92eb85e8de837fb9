"""PPO driver for SharedSpace-v0, its training recipes, its evaluation and the analysis of results.

- ``sharedspace train`` / ``python -m agents.train --help``: train a stable-baselines3 PPO policy from a
  named recipe (:mod:`agents.recipes`, default the headline recipe) on the train split, selecting the
  checkpoint with the best validation success rate.
- ``sharedspace evaluate`` / ``python -m agents.evaluate --help``: run a policy (a trained one, ``human``,
  ``constant-speed`` or ``stopped``) over every scenario of a split and print the benchmark table; a trained
  policy runs on the env it was trained on, with its normalisation (:mod:`agents.policy`).
- ``sharedspace demo``: one test scenario, the bundled policy beside the recorded driver, as a video.
- Bundled trained policies: ``ppo_paper_pcg`` (trained with PCG forecasts, the demo's) and
  ``ppo_paper_cv`` (constant-velocity forecasts), e.g. ``python -m agents.evaluate --policy
  ppo_paper_pcg``; see ``agents/policies/*/MODEL_CARD.md``.
- ``python -m agents.bundle RUN_DIR --name NAME``: package a trained run as a bundled policy.
- :mod:`agents.analysis`: tables over many result files (seeds, paired bootstrap, failed scenarios,
  validation summaries, validation-test agreement, the safety-filter choice, table splicing).
- :mod:`agents.published`: the published benchmark's table.

Sub-modules are imported lazily (torch and stable-baselines3 are heavy).
"""

__all__ = ["analysis", "config", "datasets", "errors", "extractor", "machine", "normalize", "policy", "published",
           "recipes", "train", "evaluate", "video"]
