"""The typed config of SharedSpace-v0: defaults from one schema, one named error per bad value, the deprecated
flat keys, the forecaster's two forms, and the registered benchmark id ``SharedSpacePaper-v0``."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import sharedspace_env  # noqa: F401  (registers the ids)
from predictor.data.synthetic import random_plaza
from sharedspace_env.config import (
    ENV_SCHEMA,
    FORECASTER,
    ConfigError,
    Strategy,
    UnknownConfigKey,
    apply_config,
    default_config,
)
from sharedspace_env.env import PAPER_CONFIG, SharedSpaceEnv, SharedSpacePaperEnv
from sharedspace_env.forecasters import evaluation_forecaster, forecaster_options

REC = random_plaza(60, pedestrians=20, vehicles=3, cyclists=1, seed=3)
BASE = {"recording": REC, "scenario_protocol": "all", "split": "all", "forecaster": "constant_velocity"}


def make_env(**config) -> SharedSpaceEnv:
    return SharedSpaceEnv(config={**BASE, **config})


def _schemas():
    """Every schema of the config: the env's, each strategy type's, the reward's."""
    from sharedspace_env.reward import REWARD_SCHEMA

    out = [("config", ENV_SCHEMA), ("reward", REWARD_SCHEMA)]
    for option in ENV_SCHEMA.options:
        if isinstance(option.kind, Strategy):
            out += [(f"{option.name}:{name}", option.kind.schema(name)) for name in option.kind.registry()]
    return out


def test_default_config_is_generated_from_the_schema():
    config = SharedSpaceEnv.default_config()
    assert list(config) == ENV_SCHEMA.names
    assert config == default_config()
    # every default passes its own check, and the option dicts are complete
    assert apply_config(config, config) == config
    assert set(config["reward"]) == {o.name for o in _schemas()[1][1].options}
    assert config["observation"] == {"type": "SharedSpaceObservation", "max_pedestrians": 60, "max_vehicles": 10,
                                     "sensor_range": 15.0, "forecast_covariance": False, "flatten": False,
                                     "closest_approach": False, "goal_arc": False, "plaza_position": False}
    # a fresh dict every call: changing one does not change the next
    config["reward"]["goal"] = 99.0
    config["observation"]["max_pedestrians"] = 1
    assert SharedSpaceEnv.default_config()["reward"]["goal"] == 10.0
    assert SharedSpaceEnv.default_config()["observation"]["max_pedestrians"] == 60


@pytest.mark.parametrize("where, schema", _schemas(), ids=[w for w, _ in _schemas()])
def test_every_option_of_every_schema_refuses_a_wrong_value_by_name(where, schema):
    bogus = object()  # no kind accepts it: each option must have a real check
    for option in schema.options:
        with pytest.raises(ConfigError, match=rf"\['{option.name}'\] = <object object"):
            schema.check({option.name: bogus})
        option.kind.update(None, option.make_default(), "x") if isinstance(option.kind, Strategy) else \
            schema.check({option.name: option.make_default()})  # the default passes


CASES = [
    # (config, error type, message): each the one line a user gets
    ({"reward": {"goal": "ten"}}, ConfigError, r"^config\['reward'\]\['goal'\] = 'ten': expected a finite number$"),
    ({"goal_radius": "2"}, ConfigError, r"^config\['goal_radius'\] = '2': expected a number > 0$"),
    ({"observation": True}, ConfigError, r"^config\['observation'\] = True: expected a dict \{'type': name"),
    ({"reward": None}, ConfigError, r"^config\['reward'\] = None: expected a dict of options"),
    ({"timeout_margin": None}, ConfigError, r"^config\['timeout_margin'\] = None: expected a number >= 0$"),
    ({"observation": {"forecast_covariance": "yes"}}, ConfigError,
     r"^config\['observation'\]\['forecast_covariance'\] = 'yes': expected true or false"),
    ({"forecast_covariance": "yes"}, ConfigError, r"^config\['observation'\]\['forecast_covariance'\] = 'yes'"),
    ({"action": {**PAPER_CONFIG["action"], "max_speed": -1}}, ConfigError,
     r"^config\['action'\]\['max_speed'\] = -1: expected a number > 0$"),
    ({"action": {"type": "Unicycle", "max_reverse_speed": 5.0}}, ConfigError,
     r"^config\['action'\]\['max_reverse_speed'\] = 5.0: expected None or a number in \[0, max_speed = 4.16667\]"),
    ({"forcaster": "pcg"}, UnknownConfigKey,
     r"^unknown config key 'forcaster' \(did you mean 'forecaster'\?\); valid keys"),
    ({"forecaster": "oracle"}, ConfigError, r"^config\['forecaster'\]: unknown forecaster 'oracle'; expected one of"),
    ({"forecaster": "pcg-cached"}, ConfigError, r"unknown forecaster 'pcg-cached' \(did you mean 'pcg_cached'\?\)"),
    ({"forecaster": {"type": "pcg", "contxt_range": 5.0}}, UnknownConfigKey,
     r"^config\['forecaster'\]: unknown option 'contxt_range' \(did you mean 'context_range'\?\)"),
    ({"forecaster": {"type": "constant_velocity", "precompute": True}}, UnknownConfigKey,
     r"^config\['forecaster'\]: unknown option 'precompute'"),
    ({"action": {"type": "DiscreteMetaAction"}}, ConfigError,
     r"^config\['action'\]: unknown action type 'DiscreteMetaAction'"),
    ({"action": {"type": "Unicycel"}}, ConfigError, r"unknown action type 'Unicycel' \(did you mean 'Unicycle'\?\)"),
    ({"split": "tset"}, ConfigError, r"^config\['split'\] = 'tset' \(did you mean 'test'\?\)"),
    ({"ego_shape": "cirle"}, ConfigError, r"^config\['ego_shape'\] = 'cirle' \(did you mean 'circle'\?\)"),
    ({"scenario_protocol": "hsb"}, ConfigError, r"did you mean 'hbs'"),
    ({"simulation_frequency": 7}, ConfigError, r"^config\['simulation_frequency'\] = 7: expected a multiple of"),
    ({"goal_margin": 2.5}, ConfigError,
     r"^config\['goal_margin'\] = 2.5: expected a number in \[0, goal_radius = 2.0\)"),
    ({"random_start_frames": 1.5}, ConfigError, r"^config\['random_start_frames'\] = 1.5: expected an integer >= 0$"),
    ({"observation": {"max_pedestrians": 0}}, ConfigError, r"\['max_pedestrians'\] = 0: expected an integer >= 1$"),
    ({"action": {"steering_range": (1.0, -1.0)}}, ConfigError,
     r"^config\['action'\]\['steering_range'\] = \(1.0, -1.0\)"),
    ({"scaling": 5.5}, UnknownConfigKey, r"^config key 'scaling' does not exist in SharedSpace-v0: the viewer fits"),
    ([("goal_radius", 2.0)], ConfigError, r"^config = \[\('goal_radius', 2.0\)\]: expected a dict of options"),
]


@pytest.mark.parametrize("config, error, message", CASES, ids=[str(c)[:40] for c, _, _ in CASES])
def test_each_bad_config_is_one_named_error_wherever_it_is_configured(config, error, message):
    with pytest.raises(error, match=message) as info:
        SharedSpaceEnv(config={**BASE, **config} if isinstance(config, dict) else config)
    assert "\n" not in str(info.value)
    env = make_env()
    before = {k: v for k, v in env.config.items()}
    for configure in (env.configure, lambda c: env.reset(options={"config": c})):
        with pytest.raises(error, match=message):
            configure(config)
        assert env.config == before  # nothing half-applied
    assert issubclass(error, ValueError)  # one type to catch for every bad value


def test_the_old_goal_crash_is_refused_before_any_step():
    # "ten" used to be accepted and crash at the first goal, mid-training
    env = make_env()
    with pytest.raises(ConfigError, match="'goal'"):
        env.reset(options={"config": {"reward": {"goal": "ten"}}})
    env.reset(options={"config": {"reward": {"goal": 30}}})  # an int is a number
    assert env.config["reward"]["goal"] == 30 and env.config["reward"]["collision"] == -20.0  # merged


def test_unknown_keys_are_key_errors_and_bad_values_value_errors():
    with pytest.raises(KeyError):
        make_env(forcaster="pcg")
    with pytest.raises(ValueError):
        make_env(forcaster="pcg")
    with pytest.raises(ValueError):
        make_env(goal_radius=-1.0)
    assert str(UnknownConfigKey("a message")) == "a message"  # not quoted like a plain KeyError


def test_render_mode_is_checked_with_a_suggestion():
    expected = r"^render_mode = 'rgb' \(did you mean 'rgb_array'\?\): expected None or one of"
    with pytest.raises(ConfigError, match=expected):
        SharedSpaceEnv(config=BASE, render_mode="rgb")


def test_unicycle_max_speed_error_names_max_speed_not_the_reverse_speed():
    with pytest.raises(ConfigError) as info:
        make_env(**{**PAPER_CONFIG, "action": {"type": "Unicycle", "max_speed": -1}})
    assert "'max_speed'" in str(info.value) and "max_reverse_speed" not in str(info.value)


# ---------------------------------------------------------------------------------------------- deprecated keys
NEW_PLACE = [
    ({"max_pedestrians": 7}, {"observation": {"max_pedestrians": 7}}, "config['observation']['max_pedestrians']"),
    ({"max_vehicles": 3}, {"observation": {"max_vehicles": 3}}, "config['observation']['max_vehicles']"),
    ({"sensor_range": 9.0}, {"observation": {"sensor_range": 9.0}}, "config['observation']['sensor_range']"),
    ({"forecast_covariance": True}, {"observation": {"forecast_covariance": True}},
     "config['observation']['forecast_covariance']"),
    ({"flatten": True}, {"observation": {"flatten": True}}, "config['observation']['flatten']"),
    ({"forecaster": "pcg", "pcg_name": "pv-cg"}, {"forecaster": {"type": "pcg", "checkpoint": "pv-cg"}},
     "'checkpoint'"),
    ({"forecaster": "pcg", "pcg_checkpoint": "/x/model.pt"},
     {"forecaster": {"type": "pcg", "checkpoint": "/x/model.pt"}},
     "'checkpoint'"),
    ({"forecaster": "pcg", "pcg_context_range": 12.0}, {"forecaster": {"type": "pcg", "context_range": 12.0}},
     "'context_range'"),
    # the deprecated key comes first: it is applied after the forecaster, so it is not lost
    ({"pcg_precompute": True, "forecaster": "pcg_cached"}, {"forecaster": {"type": "pcg_cached", "precompute": True}},
     "'precompute'"),
]


@pytest.mark.parametrize("old, new, place", NEW_PLACE, ids=[list(o)[-1] if "forecaster" in list(o)[1:] else list(o)[0]
                                                            for o, _, _ in NEW_PLACE])
def test_deprecated_flat_keys_warn_and_map_onto_the_new_place(old, new, place):
    current = default_config()
    with pytest.warns(DeprecationWarning, match=f"is deprecated.*{place[:20]}".replace("[", r"\[")):
        mapped = apply_config(current, old)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert mapped == apply_config(current, new)
    assert not set(old) - {"forecaster"} & set(mapped)  # the flat keys are not kept


def test_deprecated_keys_give_the_same_episodes_as_the_new_schema():
    from predictor.inference import ConstantVelocityPredictor

    predictor = ConstantVelocityPredictor()
    old = {"max_pedestrians": 8, "sensor_range": 12.0, "forecast_covariance": True, "forecaster": "pcg",
           "pcg_predictor": predictor, "pcg_context_range": 20.0}
    new = {"observation": {"max_pedestrians": 8, "sensor_range": 12.0, "forecast_covariance": True},
           "forecaster": {"type": "pcg", "predictor": predictor, "context_range": 20.0}}
    with pytest.warns(DeprecationWarning):
        a = make_env(**old)
    b = make_env(**new)
    assert a.config == b.config
    rng = np.random.default_rng(0)
    oa, _ = a.reset(seed=4)
    ob, _ = b.reset(seed=4)
    for _ in range(12):
        assert all(oa[k].tobytes() == ob[k].tobytes() for k in oa)
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        oa, ra, ta, ua, _ = a.step(action)
        ob, rb, tb, ub, _ = b.step(action)
        assert (ra, ta, ua) == (rb, tb, ub)
        if ta or ua:
            break


def test_deprecated_pcg_keys_the_forecaster_does_not_take_are_ignored_as_before():
    expected = "ignored here: forecaster 'constant_velocity' has no option 'predictor'"
    with pytest.warns(DeprecationWarning, match=expected):
        env = make_env(pcg_predictor=object())
    assert env.config["forecaster"] == "constant_velocity"
    with pytest.warns(DeprecationWarning, match="ignored here: None keeps the checkpoint"):
        cfg = apply_config(default_config(), {"pcg_checkpoint": None})
    assert cfg["forecaster"] == "pcg"


# ---------------------------------------------------------------------------------------------- the forecaster
def test_forecaster_name_and_dict_forms():
    env = make_env(forecaster="none")
    assert env.config["forecaster"] == "none" and env.forecaster_options == {"type": "none"}
    env.configure({"forecaster": {"type": "ground_truth"}})
    assert env.config["forecaster"] == {"type": "ground_truth"}
    cfg = apply_config(default_config(), {"forecaster": {"context_range": 10.0}})  # same type: merged into "pcg"
    assert cfg["forecaster"] == {"type": "pcg", "checkpoint": "auto", "predictor": None,
                                 "context_range": 10.0}
    cfg = apply_config(cfg, {"forecaster": {"type": "pcg_cached"}})  # another type: its own defaults
    assert cfg["forecaster"] == {"type": "pcg_cached", "checkpoint": "auto", "predictor": None,
                                 "precompute": False}
    assert FORECASTER.options("pcg") == {"type": "pcg", "checkpoint": "auto", "predictor": None,
                                         "context_range": 30.0}


def test_the_auto_checkpoint_is_the_holdout_model_on_hbs_and_the_rotated_one_elsewhere():
    hbs = forecaster_options(apply_config(default_config(), {"forecaster": "pcg_cached"}))
    assert hbs["checkpoint"] == "pv-cg-env-holdout"  # trained without the env's test-scenario frames
    dut = forecaster_options(apply_config(default_config(), {"forecaster": "pcg", "dataset": "dut"}))
    assert dut["checkpoint"] == "pv-cg-rotated"  # no HBS walking directions built in
    own = forecaster_options(apply_config(default_config(), {"forecaster": "pcg", "dataset": random_plaza(seed=0)}))
    assert own["checkpoint"] == "pv-cg-rotated"
    chosen = {"forecaster": {"type": "pcg", "checkpoint": "pv-cg"}, "dataset": "dut"}
    assert forecaster_options(apply_config(default_config(), chosen))["checkpoint"] == "pv-cg"
    env = SharedSpaceEnv(config={"forecaster": "pcg", "dataset": "dut"})
    assert env.forecaster_options["checkpoint"] == "pv-cg-rotated"
    env.configure({"dataset": "hbs"})  # the resolved name is part of the forecaster's key: it follows the data
    assert env.forecaster_options["checkpoint"] == "pv-cg-env-holdout"


def test_evaluation_forecaster_takes_names_and_dicts():
    assert evaluation_forecaster("pcg_cached") == "pcg"
    assert evaluation_forecaster({"type": "pcg_cached", "checkpoint": "pv-cg", "precompute": True}) == \
        {"type": "pcg", "checkpoint": "pv-cg"}
    assert evaluation_forecaster({"type": "none"}) == {"type": "none"}


# ---------------------------------------------------------------------------------------------- SharedSpacePaper-v0
def test_paper_id_equals_the_default_id_with_paper_config_and_passes_the_checker():
    from gymnasium.utils.env_checker import check_env

    extra = {k: v for k, v in BASE.items()}
    paper = gym.make("SharedSpacePaper-v0", config=extra)
    plain = gym.make("SharedSpace-v0", config={**PAPER_CONFIG, **extra})
    assert paper.unwrapped.config == plain.unwrapped.config
    assert isinstance(paper.unwrapped, SharedSpacePaperEnv)
    assert SharedSpacePaperEnv.default_config() == apply_config(SharedSpaceEnv.default_config(), PAPER_CONFIG)
    assert paper.unwrapped.config["action"]["type"] == "Unicycle" and paper.unwrapped.config["ego_shape"] == "circle"
    by_module = gym.make("sharedspace_env:SharedSpacePaper-v0", config=extra)
    rng = np.random.default_rng(2)
    oa, _ = paper.reset(seed=1)
    ob, _ = by_module.reset(seed=1)
    oc, _ = plain.reset(seed=1)
    for _ in range(10):
        assert all(oa[k].tobytes() == ob[k].tobytes() == oc[k].tobytes() for k in oa)
        action = rng.uniform(-1, 1, 2).astype(np.float32)
        oa, ra, ta, ua, _ = paper.step(action)
        ob, rb, *_ = by_module.step(action)
        oc, rc, *_ = plain.step(action)
        assert ra == rb == rc
        if ta or ua:
            break
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        check_env(SharedSpacePaperEnv(config=extra), skip_render_check=True)
    # options merge onto the paper rules as they do onto any config
    slow = gym.make("SharedSpacePaper-v0", config={**extra, "action": {"max_speed": 2.0}})
    assert slow.unwrapped.config["action"] == {**PAPER_CONFIG["action"], "max_speed": 2.0, "max_reverse_speed": None}


@pytest.mark.hbs
def test_paper_id_on_hbs_gives_the_published_rules(hbs):
    env = gym.make("SharedSpacePaper-v0", config={"recording": hbs, "forecaster": "none"})
    _, info = env.reset(options={"scenario_id": 260})
    base = env.unwrapped
    assert info["split"] == "test" and base.config["other_vehicles"] == "ignore" and base.config["ego_radius"] == 1.0
    assert type(base.action_type).__name__ == "UnicycleAction"


# ---------------------------------------------------------------------------------------------- the reference
def test_environment_reference_is_generated_from_the_schema_and_lists_every_info_key():
    from pathlib import Path

    from sharedspace_env.__main__ import main
    from sharedspace_env.config import regenerate

    path = Path(__file__).resolve().parents[1] / "docs" / "environment.md"
    text = path.read_text()
    assert regenerate(text) == text, \
        "docs/environment.md is out of date: python -m sharedspace_env config-reference --out docs/environment.md"
    assert main(["config-reference", "--out", str(path), "--check"]) == 0
    for name in ENV_SCHEMA.names:
        assert f"| `{name}` |" in text
    env = make_env()
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    info_table = text[text.index("| `info` key | meaning |"):]
    rows = [row for row in info_table.splitlines()[2:] if row.startswith("|")]
    documented = {k.strip(" `") for row in rows for k in row.split("|")[1].split(",")}
    assert set(info) <= documented, sorted(set(info) - documented)


def test_reference_check_fails_on_a_stale_file(tmp_path, capsys):
    from sharedspace_env.__main__ import main

    stale = tmp_path / "env.md"
    stale.write_text("# x\n<!-- BEGIN GENERATED: observation-layout (python -m sharedspace_env config-reference) -->\n"
                     "stale table\n<!-- END GENERATED: observation-layout -->\n"
                     "<!-- BEGIN GENERATED: config-reference (python -m sharedspace_env config-reference) -->\n"
                     "<!-- END GENERATED: config-reference -->\n")
    assert main(["config-reference", "--out", str(stale), "--check"]) == 1
    assert "out of date" in capsys.readouterr().out
    assert main(["config-reference", "--out", str(stale)]) == 0
    assert main(["config-reference", "--out", str(stale), "--check"]) == 0
    assert "| `goal_radius` |" in stale.read_text() and "stale table" not in stale.read_text()
    (tmp_path / "none.md").write_text("no blocks\n")
    with pytest.raises(SystemExit, match="no generated block 'observation-layout'"):
        main(["config-reference", "--out", str(tmp_path / "none.md")])


def test_a_deprecated_checkpoint_path_still_beats_the_bundled_name():
    with pytest.warns(DeprecationWarning):
        cfg = apply_config(default_config(), {"pcg_checkpoint": "/x/m.pt", "pcg_name": "pv-cg"})
    assert cfg["forecaster"]["checkpoint"] == "/x/m.pt"
