"""The project's studies: the commands, recipe lists and one-off diagnostics behind the numbers in the docs.

Run from the project root as modules (``python -m studies.driving.<tool>``) or shell scripts
(``bash studies/driving/driving_study.sh``); see ``docs/reproduce.md`` for every command.
"""
