"""``sharedspace``: one command in front of the project's tools.

    sharedspace demo [...]        the whole system on one test scenario (agents.demo)
    sharedspace data [...]        summarise / plot a recording (python -m predictor.data)
    sharedspace predictor [...]   train / evaluate / draw the PCG predictor (python -m predictor)
    sharedspace env [...]         human-driver table, scenarios (python -m sharedspace_env)
    sharedspace train [...]       train a PPO driver (python -m agents.train)
    sharedspace evaluate [...]    evaluate a driver (python -m agents.evaluate)
    sharedspace jobs run JOBS     run a list of training jobs on Ray (python -m agents.jobs; the cluster extra)

``sharedspace COMMAND --help`` gives each command's options.
"""

from __future__ import annotations

import importlib
import sys
from typing import Sequence

#: command -> (module, function taking argv)
COMMANDS = {
    "demo": ("agents.demo", "main"),
    "data": ("predictor.data.__main__", "main"),
    "predictor": ("predictor.__main__", "main"),
    "env": ("sharedspace_env.__main__", "main"),
    "train": ("agents.train", "main"),
    "evaluate": ("agents.evaluate", "main"),
    "jobs": ("agents.jobs", "main"),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command not in COMMANDS:
        print(f"sharedspace: unknown command {command!r}; expected one of: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    from agents.errors import cli_errors

    module, function = COMMANDS[command]
    with cli_errors():
        result = getattr(importlib.import_module(module), function)(rest)
    return result if isinstance(result, int) else 0


if __name__ == "__main__":
    raise SystemExit(main())
