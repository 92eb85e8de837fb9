"""Analysis tools for driving results: the files ``agents.train`` and ``agents.evaluate`` write.

Each tool is a module with a documented Python API and a command line (``python -m agents.analysis.<tool>
--help``); bad input is one line naming the file, line or option.

- :mod:`~agents.analysis.seeds`: mean ± std over training seeds of result files, the seeds' pooled rates
  with Clopper-Pearson intervals, and result files beside the published table (``agents.evaluate --seeds``
  and ``--summarize`` run these).
- :mod:`~agents.analysis.recipe_differences`: do two groups of runs differ beyond seed and scenario
  noise? A paired, two-level bootstrap over scenarios and runs.
- :mod:`~agents.analysis.failed_scenarios`: which scenarios the runs fail, how, and how often.
- :mod:`~agents.analysis.validation_summary`: every run's validation history, by run group
  (``<group>_s<seed>``), from run directories or committed training records.
- :mod:`~agents.analysis.training_record`: a finished run's config, validation history and training
  time in one small JSON file to commit (run directories are not).
- :mod:`~agents.analysis.val_test_agreement`: does the validation split rank run groups as the test
  split does (Spearman's rho with a permutation p-value)?
- :mod:`~agents.analysis.safety_filter`: choose a safety-filter setting on validation results only.
- :mod:`~agents.analysis.tables`: copy generated markdown tables into documents, so that a document
  never carries a number typed by hand.
- :mod:`~agents.analysis.episodes`: reading the per-episode CSVs and ``LABEL=GLOB`` groups of them.
"""
