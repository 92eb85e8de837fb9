"""Named recipes (agents/recipes/*.json): complete, valid, the defaults of agents.train, and what a run writes."""

from __future__ import annotations

import argparse
import dataclasses
import json
from importlib.resources import files

import pytest

from agents.config import TrainConfig
from agents.errors import UserError
from agents.recipes import (
    BOOKKEEPING,
    HEADLINE,
    STUDY_HEADLINE,
    differences,
    load_recipe,
    recipe_names,
    recipe_table,
)
from agents.train import build_parser, config_from_args

RECIPE_FIELDS = sorted(f.name for f in dataclasses.fields(TrainConfig) if f.name not in BOOKKEEPING)


def _recipe_file(name: str) -> dict:
    return json.loads((files("agents.recipes") / f"{name}.json").read_text())


@pytest.mark.parametrize("name", recipe_names())
def test_every_recipe_is_complete_valid_and_described_in_one_line(name):
    data = _recipe_file(name)
    description = data.pop("description")
    assert description and "\n" not in description and len(description) < 200
    assert sorted(data) == RECIPE_FIELDS  # every setting, so a recipe does not change when a default does
    cfg = load_recipe(name).train_config()
    assert cfg.recipe == name and {k: getattr(cfg, k) for k in data} == data


def test_agents_train_defaults_are_the_headline_recipe():
    headline = _recipe_file(HEADLINE)
    headline.pop("description")
    assert {k: getattr(TrainConfig(), k) for k in RECIPE_FIELDS} == headline
    assert recipe_names()[0] == HEADLINE and len(recipe_names()) == len(set(recipe_names()))


def _config(*argv) -> TrainConfig:
    cfg, resume = config_from_args(build_parser().parse_args(list(argv)))
    assert not resume
    return cfg


def test_flags_override_the_recipe_and_env_config_merges_onto_it(tmp_path):
    cfg = _config(
        "--recipe", "off-path", "--env-config", '{"forecaster": "none", "reward": {"goal": 30.0}}', "--seed", "3"
    )
    assert cfg.recipe == "off-path" and cfg.seed == 3 and cfg.env_config["forecaster"] == "none"
    assert cfg.env_config["reward"] == {
        "forecast_collision": 0.0,
        "off_path_weight": 0.5,
        "off_path_tolerance": 2.0,
        "goal": 30.0,
    }
    assert cfg.env_config["observation"] == {"closest_approach": True}
    # no --recipe: the headline's settings; a --config file sits between the recipe and the flags
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"learning_rate": 1e-4, "n_epochs": 3}))
    cfg = _config("--config", str(path), "--n-epochs", "7")
    assert (cfg.recipe, cfg.learning_rate, cfg.n_epochs, cfg.ent_coef) == (None, 1e-4, 7, 0.001)  # not a named recipe
    assert _config("--recipe", "goal-30", "--config", str(path)).recipe == "goal-30"
    # --data names the dataset the run trains on (the data layer's options and one-line errors)
    from predictor.data import DataError
    from predictor.data.synthetic import random_plaza, write_csv

    csv = tmp_path / "plaza.csv"
    write_csv(random_plaza(60, vehicles=3, seed=1), csv)
    cfg = _config("--recipe", "goal-30", "--data", str(csv))
    assert cfg.env_config["dataset"] == str(csv) and cfg.env_config["reward"]["goal"] == 30.0
    assert _config("--data", "dut").env_config["dataset"] == "dut"
    with pytest.raises(DataError, match="nowhere.csv: no such file"):
        _config("--data", str(tmp_path / "nowhere.csv"))
    # another env id: the recipe's env options are not carried over
    assert _config("--env-id", "Other-v0", "--env-config", '{"n": 1}').env_config == {"n": 1}
    assert _config("--env-id", "Other-v0").env_config == {}


def test_an_unknown_recipe_is_one_line_with_a_suggestion():
    with pytest.raises(
        UserError,
        match=r"--recipe 'of-path': no such recipe; expected one of headline, .*\(did you mean 'off-path'\?\)",
    ):
        _config("--recipe", "of-path")


def test_differences_name_every_changed_setting():
    diff = differences(load_recipe("off-path-reverse-limit-goal-margin"), load_recipe(STUDY_HEADLINE))
    assert diff == {
        "env_config.action.max_reverse_speed": (None, 1.3889),
        "env_config.goal_margin": (None, 0.25),
        "env_config.reward.off_path_tolerance": (None, 2.0),
        "env_config.reward.off_path_weight": (None, 0.5),
    }
    assert differences(load_recipe("plain-3m"), load_recipe("plain")) == {"total_timesteps": (1_500_000, 3_000_000)}
    table = recipe_table()
    assert (
        table.count("\n") == len(recipe_names()) + 2
        and "| `headline` |" in table
        and "`sharedspace train --recipe plain-3m`" in table
    )


def test_list_recipes_prints_the_table(capsys):
    from agents.train import main

    assert main(["--list-recipes"]) == {}
    assert capsys.readouterr().out == recipe_table()


def test_sharedspace_train_recipe_writes_the_recipe_plus_the_overrides(hbs, tmp_path):
    from agents.cli import main as sharedspace

    run = tmp_path / "run"
    overrides = {"total_timesteps": 64, "n_envs": 1, "n_steps": 64, "batch_size": 64}
    argv = ["train", "--recipe", HEADLINE, "--run-dir", str(run)]
    for key, value in overrides.items():
        argv += ["--" + key.replace("_", "-"), str(value)]
    assert sharedspace(argv) == 0
    written = json.loads((run / "config.json").read_text())
    recipe = _recipe_file(HEADLINE)
    recipe.pop("description")
    assert written == {**recipe, **overrides, "run_dir": str(run), "seed": 0, "device": "cpu", "update_threads": 1,
                       "recipe": HEADLINE}
    assert json.loads((run / "final" / "config.json").read_text()) == written


def test_train_help_lists_recipe_flags():
    help_text = build_parser().format_help()
    assert "--recipe" in help_text and "--list-recipes" in help_text and "--device" in help_text
    assert isinstance(build_parser().parse_args([]), argparse.Namespace)
