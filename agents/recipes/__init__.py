"""Named training recipes: the headline driving recipe and every ablation the driving study reports.

Each recipe is a JSON file shipped with the package (``agents/recipes/<name>.json``, read with
``importlib.resources``): a one-line ``"description"`` and every :class:`agents.config.TrainConfig`
field except the run's bookkeeping (``run_dir``, ``seed``, ``device``, ``recipe``): the env id, the
rules, the env config (the forecaster included), the step count and the PPO settings.

    sharedspace train --recipe headline --run-dir runs/headline_s0 --seed 0     # a row of the driving tables
    sharedspace train --recipe off-path --env-config '{"forecaster": "none"}'   # flags override recipe values
    sharedspace train --list-recipes

``agents.train``'s defaults are the headline recipe's. :func:`recipe_table` is the table in
``docs/driving_study.md`` (kept in sync by a test).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

#: the headline recipe: agents.train's defaults
HEADLINE = "headline"
#: the headline recipe the driving study's tables were trained with (8 single envs, 1.5 M steps)
STUDY_HEADLINE = "headline-1.5m"
#: TrainConfig fields that belong to a run, not to its recipe
BOOKKEEPING = ("run_dir", "seed", "device", "update_threads", "recipe")


@dataclass(frozen=True)
class Recipe:
    """A named recipe: ``config`` holds TrainConfig fields (all but :data:`BOOKKEEPING`)."""

    name: str
    description: str
    config: dict[str, Any]

    def train_config(self, **overrides: Any):
        """The :class:`agents.config.TrainConfig` of this recipe with ``overrides`` on top."""
        from agents.config import TrainConfig

        return TrainConfig.from_dict({**self.config, "recipe": self.name, **overrides}, source=f"recipe {self.name!r}")


def recipe_names() -> list[str]:
    """Every shipped recipe's name, the headline first, then alphabetical."""
    names = sorted(p.name[:-5] for p in files(__name__).iterdir() if p.name.endswith(".json"))
    return sorted(names, key=lambda n: (n != HEADLINE, n))


def load_recipe(name: str) -> Recipe:
    """The recipe ``name``; an unknown name is a :class:`agents.errors.UserError` listing the recipes."""
    from agents.errors import UserError, did_you_mean

    names = recipe_names()
    if name not in names:
        raise UserError(
            f"--recipe {name!r}: no such recipe; expected one of {', '.join(names)}{did_you_mean(name, names)}"
        )
    source = files(__name__) / f"{name}.json"
    try:
        data = json.loads(source.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"recipe file {source}: not valid JSON ({exc})") from None
    description = data.pop("description", None)
    if not isinstance(description, str) or not description:
        raise UserError(f'recipe file {source}: needs a one-line "description"')
    return Recipe(name, description, data)


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict) and value:
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(_flatten(item, f"{prefix}.{key}" if prefix else key))
        return out
    return {prefix: value}


def differences(recipe: Recipe, reference: Recipe) -> dict[str, tuple[Any, Any]]:
    """``{dotted key: (reference value, recipe value)}`` for every setting in which ``recipe`` differs
    (env config entries as ``env_config.reward.goal``)."""
    a, b = _flatten(reference.config), _flatten(recipe.config)
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def _cell(value: Any) -> str:
    return "absent" if value is None else json.dumps(value)


def recipe_table() -> str:
    """The recipes as a markdown table: name, description, what differs from the closer of the two
    headline recipes (:data:`HEADLINE`, :data:`STUDY_HEADLINE`), and the command."""
    heads = [load_recipe(HEADLINE), load_recipe(STUDY_HEADLINE)]
    lines = ["| recipe | what it is | differs from | train it |", "|---|---|---|---|"]
    for name in recipe_names():
        recipe = load_recipe(name)
        if name == HEADLINE:
            lines.append(f"| `{name}` | {recipe.description} | - | `sharedspace train --recipe {name}` |")
            continue
        head = min((h for h in heads if h.name != name), key=lambda h: len(differences(recipe, h)))  # ties: headline
        diff = differences(recipe, head)
        changes = "; ".join(f"`{k}` {_cell(b)} (there {_cell(a)})" for k, (a, b) in diff.items())
        base = f"`{head.name}`: {changes or 'nothing'}"
        lines.append(f"| `{name}` | {recipe.description} | {base} | `sharedspace train --recipe {name}` |")
    return "\n".join(lines) + "\n"
