"""The driving study (``docs/driving_study.md``): PPO trained from named recipes (``agents/recipes/``) with
each forecaster and several seeds, tested on the 58 HBS test scenarios and the larger start-offset protocol.

- ``driving_study.sh``: train and evaluate the runs of one recipe (``RECIPE=name``), then the across-seed summary;
- ``safety_study.sh``: the forecast safety filter behind trained runs (setting chosen on validation, then test);
- ``driving_tables.sh``: every table of the docs from the committed result files (trains nothing);
- ``driving_summary.sh``: ``results/agents/SUMMARY.md``, every result file beside the published table;
- :mod:`studies.driving.recipes`: the study's recipe list (run-name prefix, recipe, table label);
- :mod:`studies.driving.readme_tables` and :mod:`studies.driving.tables`: the README's and the docs'
  tables, spliced from the generated files;
- :mod:`studies.driving.ppo_sweep`: the validation-only PPO sweep;
- one-off diagnostics: :mod:`~studies.driving.collision_sites`, :mod:`~studies.driving.goal_misses`,
  :mod:`~studies.driving.start_headings`.
"""
