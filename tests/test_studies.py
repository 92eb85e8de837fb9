"""studies/driving: the study's recipe list, its one-off diagnostics (start headings, collision sites), the
PPO sweep, the README's tables, the shell scripts that drive it, and the committed documents' generated tables."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from agents.errors import UserError
from studies.driving import (
    collision_sites,
    fit_pedestrians,
    pedestrian_gif,
    pedestrian_tables,
    ppo_sweep,
    readme_tables,
    recipes,
    start_headings,
)
from studies.driving import tables as study_tables

ROOT = Path(__file__).resolve().parents[1]


def _entry(step, success, collision, timeout):
    return {"num_timesteps": step, "success_rate": success, "collision_rate": collision,
            "timeout_rate": timeout, "mean_return": 0.0, "episodes": 144, "split": "validation"}


def test_start_headings_flags_a_standing_car_that_crept_backwards():
    from sharedspace_env.scenarios import Scenario

    sh = start_headings

    def scenario(sid, track):
        track = np.asarray(track, float)
        return Scenario(scenario_id=sid, agent_id=sid, column=0, split="test", first_frame=0,
                        last_frame=len(track) - 1, track=track, max_steps=len(track))

    standing = [[0.0, 0.0]] * 5 + [[-0.01, 0.0]] + [[0.5 * k, 0.0] for k in range(1, 6)]  # creeps 1 cm back, drives +x
    driving = [[0.5 * k, 0.0] for k in range(11)]  # always +x
    parked = [[0.0, 0.0]] * 5 + [[-0.01, 0.0]] * 6  # never moves 1 m
    found = sh.heading_mismatches([scenario(1, standing), scenario(2, driving), scenario(3, parked)], dt=0.5)
    assert [f["scenario_id"] for f in found] == [1]
    assert found[0]["start_heading_deg"] == pytest.approx(180.0) and found[0]["motion_deg"] == pytest.approx(0.0)
    assert found[0]["difference_deg"] == pytest.approx(180.0) and found[0]["start_speed"] == pytest.approx(0.02)
    # the goal (2.5, 0) is 2.51 m away, straight behind the backward start heading
    assert found[0]["goal_distance"] == pytest.approx(2.51) and abs(found[0]["goal_bearing_deg"]) == pytest.approx(
        180.0
    )
    assert sh.heading_mismatches([scenario(1, standing)], dt=0.5, max_angle=180.0) == []


def test_distance_to_polyline_by_hand():
    from sharedspace_env.scenarios import distance_to_polyline

    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    points = np.array([[5.0, 3.0], [12.0, 5.0], [-3.0, -4.0], [10.0, 10.0]])
    np.testing.assert_allclose(distance_to_polyline(points, path), [3.0, 2.0, 5.0, 0.0])
    np.testing.assert_allclose(distance_to_polyline(np.array([3.0, 4.0]), path[:1]), [5.0])


def _collision_result(tmp_path, extra, outcome="collision"):
    """A result JSON + CSV of the constant-speed policy on a car driving +x at 2 m/s from (0, 0), in a
    directory of its own (the env memoises recordings by path)."""
    from predictor.data import AgentClass
    from predictor.data.synthetic import SceneBuilder, write_csv
    from sharedspace_env.env import PAPER_CONFIG

    b = SceneBuilder(21)
    b.add((0.0, 0.0), (2.0, 0.0), cls=AgentClass.VEHICLE)
    b.add((-5.0, -3.0), (0.0, 0.0))
    b.add((30.0, 3.0), (0.0, 0.0))
    b.add(*extra[0], **extra[1])
    tmp_path = tmp_path / str(len(list(tmp_path.iterdir())))
    tmp_path.mkdir()
    write_csv(b.build(), tmp_path / "scene.csv")
    config = {
        "recording": str(tmp_path / "scene.csv"),
        "scenario_protocol": "all",
        "split": "all",
        "forecaster": "none",
        **json.loads(json.dumps(PAPER_CONFIG)),
    }
    protocol = {
        "env_id": "sharedspace_env:SharedSpace-v0",
        "env_config": config,
        "policy": "constant-speed",
        "safety_filter": None,
    }
    (tmp_path / "r_test.json").write_text(json.dumps({"protocol": protocol, "table": {}}))
    (tmp_path / "r_test.csv").write_text(f"scenario_id,start_offset,outcome\n0,,{outcome}\n")
    return str(tmp_path / "r_test.json")


def test_collision_sites_replays_collisions_and_flags_appeared_pedestrians(tmp_path):
    cs = collision_sites
    standing = _collision_result(tmp_path, (((12.0, 0.0), (0.0, 0.0)), {}))
    sites, steps, _ = cs.sites_of(standing, all_steps=True)
    assert len(sites) == 1 and not sites[0].appeared and sites[0].off_path < 1e-6  # on the recorded path
    assert sites[0].position[0] == pytest.approx(10.7, abs=1.0) and steps.size == sites[0].step
    # a pedestrian entering the recording where the car is at frame 9 (x = 9): no one could see them
    appearing = _collision_result(tmp_path, (((9.0, 0.0), (0.0, 0.0)), {"first": 9}))
    (site,), _, _ = cs.sites_of(appearing, all_steps=False)
    assert site.appeared and site.step == 4
    text = cs.markdown({"constant speed": ([site], np.zeros(0))}, {"constant speed": [appearing]})
    assert (
        "## constant speed" in text
        and "- appeared: 1 collisions" in text
        and "| r_test | 0 |  | 4 | 2.00 | yes |" in text
    )
    assert "- no collisions" in cs.markdown({"none": ([], np.zeros(0))}, {"none": [appearing]})
    with pytest.raises(UserError, match="did not replay as recorded"):
        cs.sites_of(_collision_result(tmp_path, (((12.0, 0.0), (0.0, 0.0)), {}), outcome="success"), all_steps=True)
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(UserError, match="bad.json: not a result file of agents.evaluate"):
        cs.sites_of(str(tmp_path / "bad.json"), all_steps=False)


def test_the_study_recipe_list_names_shipped_recipes_and_matches_the_training_records():
    from agents.recipes import BOOKKEEPING, load_recipe, recipe_names
    from sharedspace_env.config import DEPRECATED_KEYS

    assert {e.recipe for e in recipes.STUDY_RECIPES} <= set(recipe_names())
    assert len({e.prefix for e in recipes.STUDY_RECIPES}) == len(recipes.STUDY_RECIPES)
    # every committed training record was trained with its prefix's recipe (the forecaster, seed and run aside)
    records = sorted((ROOT / "results/agents/training").glob("*.json"))
    assert records
    for path in records:
        config = json.loads(path.read_text())["config"]
        entry = max((e for e in recipes.STUDY_RECIPES if path.stem.startswith(e.prefix)), key=lambda e: len(e.prefix))
        recipe = load_recipe(entry.recipe).config
        trained = {k: v for k, v in config.items() if k not in BOOKKEEPING}
        env_config = {**trained["env_config"], "forecaster": "pcg_cached"}
        for old, (section, key) in DEPRECATED_KEYS.items():  # records older than the nested config schema
            if old in env_config:
                env_config[section] = {**env_config.get(section, {}), key: env_config.pop(old)}
        assert {**trained, "env_config": env_config} == recipe, path.name
    with pytest.raises(UserError, match=r"prefix 'ppo2pat_': not in the study's recipe list.*did you mean 'ppo2path_'"):
        recipes.by_prefix("ppo2pat_")


def test_readme_tables_relabel_generated_rows(tmp_path):
    rt = readme_tables
    root = Path(__file__).resolve().parents[1]
    (tmp_path / "human_test.json").write_text((root / "results/agents/human_test.json").read_text())
    per_seed = (
        "| policy | seeds | episodes / seed | success | collision | timeout | nav time s | path m | intrusion % |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
        "| rec: trained with pcg_cached, tested with pcg | 3 | {n} | 0.94 ± 0.03 [0.90, 0.98] "
        "| 0.03 ± 0.02 [0.00, 0.05] | "
        "0.02 ± 0.01 [0.00, 0.03] | 12.94 ± 0.67 [12.0, 13.9] | 51.52 ± 1.70 [50.0, 53.0] | 1.09 ± 0.31 [0.8, 1.4] |\n"
    )
    (tmp_path / "driving_tables_test.md").write_text(per_seed.format(n=58))
    (tmp_path / "driving_tables_test_offsets.md").write_text(
        per_seed.format(n=174)
        + "\nnotes\n\n| policy | episodes | success | collision | timeout | collisions while reversing |\n"
        "|---|---|---|---|---|---|\n| rec: trained with pcg_cached, tested with pcg | 522 "
        "| 493 (0.944 [0.926, 0.958]) | "
        "19 (0.036 [0.024, 0.050]) | 8 (0.015 [0.008, 0.025]) | 3 / 19 |\n"
    )
    head = rt.headline_table(
        tmp_path,
        [
            ("published: human", "published", "Human driver (replay)"),
            ("ours ({seeds} seeds)", "seeds", "rec: trained with pcg_cached, tested with pcg"),
            ("human replay", "result", "human_test.json"),
        ],
    )
    assert head[2:] == [
        "| published: human | 1.00 | 0.00 | 0.00 | 16.10 ± 5.57 | 45.83 ± 6.59 | 2.54 ± 3.93 |",
        "| ours (3 seeds) | 0.94 ± 0.03 | 0.03 ± 0.02 | 0.02 ± 0.01 | 12.94 ± 0.67 | 51.52 ± 1.70 | 1.09 ± 0.31 |",
        "| human replay | 1.00 [0.94, 1.00] | 0.00 [0.00, 0.06] | 0.00 [0.00, 0.06] | 16.10 ± 5.57 | 45.83 ± 6.59 "
        "| 2.54 ± 3.93 |",
    ]
    planned = rt.larger_table(tmp_path, [("PCG ({planned})", "rec: trained with pcg_cached, tested with pcg")])
    assert planned[2].startswith("| PCG (3 seeds) |")  # a complete group says so
    assert rt._labelled("x ({planned})", "2") == "x (2 of the 3 planned seeds)"
    larger = rt.larger_table(tmp_path, [("PCG ({seeds} seeds)", "rec: trained with pcg_cached, tested with pcg")])
    assert larger == [
        rt.LARGER_HEADER,
        "|---|---|---|---|",
        "| PCG (3 seeds) | 0.944 [0.926, 0.958] | 0.036 [0.024, 0.050] | 0.015 [0.008, 0.025] |",
    ]
    with pytest.raises(UserError, match="driving_tables_test.md: no row labelled 'missing'"):
        rt.headline_table(tmp_path, [("x", "seeds", "missing")])
    with pytest.raises(UserError, match="cannot be read"):
        rt.larger_table(tmp_path / "nowhere", [])


@pytest.mark.parametrize("document", ["README.md", "docs/driving_study.md", "docs/predictor_study.md"])
def test_committed_documents_carry_the_generated_tables(document):
    # a table edited by hand, or results regenerated without `python -m studies.driving.tables`, fails here
    from agents.analysis.tables import splice

    lines = (ROOT / document).read_text().splitlines()
    spliced, replaced = splice(lines, ROOT, study_tables.SOURCES)
    assert replaced >= 2
    assert spliced == lines


def test_ppo_sweep_ranks_settings_on_validation_by_hand(tmp_path, capsys):
    sw = ppo_sweep
    sweep = sw.load_sweep()
    assert sweep["settings"]["base"] == {} and sweep["metric_from"] <= sweep["stop_at"] < sweep["total_timesteps"]
    # every setting is a valid TrainConfig that differs from the study's settings only where it says
    base = sw.train_config(sweep, "base", 0, tmp_path)
    for setting, change in sweep["settings"].items():
        cfg = sw.train_config(sweep, setting, 0, tmp_path)
        assert {k: getattr(cfg, k) for k in change} == change
        assert cfg.replace(**{k: getattr(base, k) for k in change}, run_dir=base.run_dir) == base
    with pytest.raises(UserError, match="unknown setting 'nope'"):
        sw.train_config(sweep, "nope", 0, tmp_path)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**sweep, "settings": {**sweep["settings"], "base": {"ent_coef": 0.1}}}))
    with pytest.raises(UserError, match='must hold "base": {}'):
        sw.load_sweep(bad)

    small = {
        **sweep,
        "metric_from": 200_000,
        "stop_at": 300_000,
        "settings": {"base": {}, "ent01": {"ent_coef": 0.01}, "lr5e4": {"learning_rate": 5e-4}},
    }
    records = tmp_path / "records"
    records.mkdir()

    def record(name, successes, collisions, reached=300_000, finished=False):
        pairs = enumerate(zip(successes, collisions, strict=True))
        history = [_entry(100_000 * (i + 1), s, c, round(1 - s - c, 3)) for i, (s, c) in pairs]
        (records / f"{name}.json").write_text(
            json.dumps(
                {
                    "run": name,
                    "selection": {"history": history},
                    "finished": finished,
                    "training_time": {"num_timesteps": reached},
                }
            )
        )

    # the metric averages the evaluations at 200k and 300k only (100k is before metric_from)
    record("sweep_base_s0", [0.1, 0.90, 0.94], [0.5, 0.08, 0.04])  # 0.92, collision 0.06
    record("sweep_base_s1", [0.1, 0.94, 0.96], [0.5, 0.04, 0.02])  # 0.95 -> base 0.935 ± 0.015
    record("sweep_ent01_s0", [1.0, 0.96, 0.98], [0.0, 0.02, 0.02])  # 0.97
    record("sweep_lr5e4_s0", [0.9, 0.95], [0.05, 0.05], reached=200_000)  # not at the stop yet: left out
    # stage 2: a run trained to the end; its stage-1 metric is still its 200k-300k evaluations
    record(
        "sweep_ent01_s1",
        [0.5, 0.90, 0.90, 0.92, 0.94, 0.96, 0.98],
        [0.5, 0.1, 0.1, 0.08, 0.06, 0.04, 0.02],
        reached=700_000,
        finished=True,
    )
    sw.main(
        [
            "table",
            "--sweep",
            str(_write(tmp_path / "small.json", small)),
            "--records",
            str(records),
            "--out",
            str(tmp_path / "t.md"),
        ]
    )
    rows = [
        line
        for line in (tmp_path / "t.md").read_text().splitlines()
        if line.startswith("| 1 ") or line.startswith("| 2 ")
    ]
    # ent01: s0 0.97, s1 (0.90 + 0.90) / 2 = 0.90 -> 0.935 ± 0.035, collision (0.02 + 0.1) / 2 = 0.06,
    # timeout (0.01 + 0) / 2
    assert rows == [
        f"| 1 | base | {sweep['descriptions']['base']} | 0, 1 | 576 | 0.935 ± 0.015 | 0.045 | 0.020 | - "
        "| 0.100, 0.920, 0.950 |",
        f"| 2 | ent01 | {sweep['descriptions']['ent01']} | 0, 1 | 576 | 0.935 ± 0.035 | 0.060 | 0.005 | +0.000 "
        "| 0.750, 0.930, 0.940 |",
    ]
    out = capsys.readouterr().out
    assert "Not yet at 300,000 steps: lr5e4." in out
    # last 5 of sweep_ent01_s1: 0.90, 0.92, 0.94, 0.96, 0.98 -> 0.940; collision 0.06; timeout 0
    assert "| ent01 | 1 | 0.940 ± 0.000 | 0.060 | 0.000 |" in out.splitlines()
    # --seeds 0: stage 1's ranking, seed 0 alone (ent01 0.97 above base 0.92); the stage-2 table keeps every
    # finished run
    sw.main(
        ["table", "--sweep", str(_write(tmp_path / "small.json", small)), "--records", str(records), "--seeds", "0"]
    )
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(" | ")[:6] for line in lines if line.startswith("| 1 ") or line.startswith("| 2 ")] == [
        ["| 1", "ent01", sweep["descriptions"]["ent01"], "0", "288", "0.970"],
        ["| 2", "base", sweep["descriptions"]["base"], "0", "288", "0.920"],
    ]
    assert "| ent01 | 1 | 0.940 ± 0.000 | 0.060 | 0.000 |" in lines


def _write(path: Path, data: dict) -> Path:
    path.write_text(json.dumps(data))
    return path


def test_every_shell_script_parses_and_names_existing_modules_and_files():
    scripts = sorted((ROOT / "studies").rglob("*.sh"))
    assert {p.name for p in scripts} >= {
        "driving_study.sh",
        "driving_tables.sh",
        "driving_summary.sh",
        "safety_study.sh",
        "seed_groups.sh",
        "run.sh",
        "tables.sh",
        "bundle.sh",
    }
    import importlib.util

    for script in scripts:
        subprocess.run(["bash", "-n", str(script)], check=True)
        text = script.read_text()
        for module in re.findall(r"-m ((?:agents|studies|predictor|sharedspace_env)[\w.]*)", text):
            assert importlib.util.find_spec(module) is not None, f"{script.name}: python -m {module}"
        for path in re.findall(r"(?<![\w/$])((?:studies|agents)/[\w/.-]+\.(?:sh|py|json))", text):
            assert (ROOT / path).is_file(), f"{script.name}: {path}"
        assert "scripts/" not in text, script.name


def test_the_recipe_list_command_answers_the_shell_scripts(capsys):
    recipes.main(["prefix", "off-path"])
    recipes.main(["summary", "ppo2_highway_"])
    assert capsys.readouterr().out == "ppo2path_\ndriving_study_highway\n"
    recipes.main(["labels"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(recipes.STUDY_RECIPES) and lines[15] == f"ppo2rs_|{recipes.HEADLINE_LABEL}"


def test_every_result_file_the_documents_cite_exists():
    # results/ keeps what the docs cite: a path (or glob) named in the README, docs/ or a model card matches a file
    import glob

    documents = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
                 *sorted((ROOT / "agents/policies").glob("*/MODEL_CARD.md"))]
    cited = 0
    for document in documents:
        for path in re.findall(r"results/agents/[\w\-.*\[\]/]+", document.read_text()):
            path = path.rstrip(".,)")
            assert glob.glob(str(ROOT / path)), f"{document.name} cites {path}, which matches no file"
            cited += 1
    assert cited > 20


@pytest.mark.parametrize("module", [collision_sites, fit_pedestrians, pedestrian_gif, pedestrian_tables, ppo_sweep,
                                    readme_tables, recipes, start_headings, study_tables],
                         ids=lambda m: m.__name__)
def test_every_study_tool_has_help(module, capsys):
    with pytest.raises(SystemExit) as exc:
        module.main(["--help"])
    assert exc.value.code == 0 and f"python -m {module.__name__}" in capsys.readouterr().out


def test_predictor_protocol_table_reads_each_variant_that_was_run(tmp_path):
    from studies.predictor.readme_tables import protocol_table

    def metrics(ade):
        cell = {"ade": {"mean": ade, "std": 0.001, "n": 3}, "fde": {"mean": 2 * ade, "std": 0.002, "n": 3}}
        return {"metrics": {"deterministic": cell, "joint": cell}}

    def write(name, models):
        (tmp_path / f"{name}.json").write_text(json.dumps({"header": {"command": "x"}, "models": models}))

    write("tables", {"vanilla-lstm": metrics(0.242), "pcg": metrics(0.247), "pcg@noise": metrics(0.318)})
    assert protocol_table(tmp_path) == []  # the leak-free row alone compares nothing
    write("protocol-a", {"pcg": metrics(0.236)})
    (tmp_path / "pcg-independent-sampling.json").write_text(json.dumps({"models": {"pcg": {"metrics": {
        "deterministic": {"ade": {"mean": 0.249, "n": 1}, "fde": {"mean": 0.589, "n": 1}},
        "joint": {"ade": {"mean": 0.255, "n": 1}, "fde": {"mean": 0.579, "n": 1}}}}}}))
    lines = protocol_table(tmp_path)
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| protocol")]
    assert rows[0].startswith("| leak-free (ours) | 0.242±0.001 / 0.484±0.002 |")
    assert rows[1] == ("| a: chained from the true first future position | n/a | n/a | 0.236±0.001 / 0.472±0.002 "
                       "| 0.236±0.001 / 0.472±0.002 |")
    assert rows[2] == "| leak-free, independent sampling (the paper's), seed 0 | | | 0.249 / 0.589 | 0.255 / 0.579 |"


# --- learning curves -------------------------------------------------------------------------------


def test_trailing_mean_averages_the_last_window_values():
    from studies.driving.learning_curves import trailing_mean

    assert trailing_mean([1.0, 0.0, 1.0, 1.0], 2) == [1.0, 0.5, 0.5, 1.0]
    assert trailing_mean([0.5, 1.0], 10) == [0.5, 0.75]
    with pytest.raises(UserError, match="--window"):
        trailing_mean([1.0], 0)


def test_learning_curves_read_records_and_run_directories_and_refuse_test_evaluations(tmp_path):
    from studies.driving.learning_curves import main, read_history

    history = [{"num_timesteps": 100_000 * (i + 1), "success_rate": s, "split": "validation"}
               for i, s in enumerate([0.5, 0.9, 1.0])]
    record = tmp_path / "ppo_x_s0.json"
    record.write_text(json.dumps({"run": "ppo_x_s0", "selection": {"history": history}}))
    run_dir = tmp_path / "ppo_x_s1"
    run_dir.mkdir()
    (run_dir / "selection.json").write_text(json.dumps({"history": history[:2]}))
    assert read_history(record) == ("ppo_x_s0", [(100_000, 0.5), (200_000, 0.9), (300_000, 1.0)])
    assert read_history(run_dir) == ("ppo_x_s1", [(100_000, 0.5), (200_000, 0.9)])
    out = tmp_path / "curves.png"
    main([str(record), str(run_dir), "--out", str(out), "--window", "2"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    bad = tmp_path / "test_split.json"
    bad.write_text(json.dumps({"run": "r", "selection": {"history": [dict(history[0], split="test")]}}))
    with pytest.raises(UserError, match="learning curves use validation"):
        read_history(bad)
    with pytest.raises(UserError, match="neither a training record"):
        read_history(tmp_path / "missing.json")


# --- longer training: the runs' table and the budget rule ---------------------------------------------


def _write_run(records, results, name, successes, steps=10_000_000, wall=2000.0, tested=None, counts=(50, 5, 3)):
    history = [{"num_timesteps": 100_000 * (i + 1), "success_rate": s, "split": "validation"}
               for i, s in enumerate(successes)]
    record = {"run": name, "selection": {"history": history, "best": max(history, key=lambda h: h["success_rate"])},
              "training_time": {"num_timesteps": steps, "total_wall_time_s": wall}}
    (records / f"{name}.json").write_text(json.dumps(record))
    if tested:
        for suffix, n in (("", 58), ("_offsets", 174)):
            outcomes = zip(("success", "collision", "timeout"), counts, strict=True)
            table = {"episodes": n, **{k: {"count": c} for k, c in outcomes}}
            (results / f"{name}_eval-{tested}_test{suffix}.json").write_text(
                json.dumps({"policy": name, "protocol": {}, "table": table}))


def test_longer_training_table_and_budget_rule(tmp_path):
    from studies.driving import longer_training as lt

    records, results = tmp_path / "records", tmp_path / "results"
    records.mkdir(), results.mkdir()
    for seed, tail in enumerate([0.98, 0.99, 1.0]):
        _write_run(records, results, f"ppo10m_pcg_cached_s{seed}", [0.2] + [tail] * 10, tested="pcg")
    _write_run(records, results, "ppo40m_pcg_cached_s0", [0.1] * 5 + [1.0] * 10, steps=40_000_000, wall=8000.0,
               tested="pcg")
    _write_run(records, results, "ppo10m_none_s0", [0.5] * 3)  # not evaluated yet
    (records / "ppo2rs_pcg_cached_s0.json").write_text("{}")  # another study's record: not read
    runs = lt.load_runs(records, results)
    assert [r.name for r in runs] == ["ppo10m_none_s0", "ppo10m_pcg_cached_s0", "ppo10m_pcg_cached_s1",
                                      "ppo10m_pcg_cached_s2", "ppo40m_pcg_cached_s0"]
    assert runs[1].last_success == pytest.approx(0.98)  # the first evaluation is outside the last 10
    lines = lt.table_lines(runs)
    assert lines[2].startswith(
        "| ppo10m_pcg_cached_s0 | 10,000,000 | 0.56 | 5,000 | 0.2 M | 0.980 | 50 / 5 / 3 of 58 |")
    assert "| **ppo10m_pcg_cached** (3 of 3 planned seeds) |" in lines[5]
    assert "150 / 15 / 9 of 174 | 150 / 15 / 9 of 522 |" in lines[5]
    assert lines[-1].endswith("| 0.500 ± 0.000 | not evaluated | not evaluated |")  # none comes last
    # 10 M: 0.990; 40 M seed 0 at 1.000 with two seeds missing: between 0.333 and 1.000, not decided yet
    verdict = lt.budget_verdict(runs)
    assert "10 M steps: 0.990 over 3 of 3 seeds" in verdict and "between 0.333 and 1.000" in verdict
    assert "**10 M steps**, so far" in verdict
    # both missing seeds in at 1.000: 40 M wins (1.000 >= 0.990 + 0.010); one at 0.98: 10 M, final
    for seed in (1, 2):
        _write_run(records, results, f"ppo40m_pcg_cached_s{seed}", [1.0] * 10, steps=40_000_000)
    assert "**40 M steps**: no result" in lt.budget_verdict(lt.load_runs(records, results))
    _write_run(records, results, "ppo40m_pcg_cached_s2", [0.98] * 10, steps=40_000_000)
    assert "**10 M steps**: no result" in lt.budget_verdict(lt.load_runs(records, results))
    # a rerun of a seed is listed after its group's pooled row, not pooled and not in the rule
    _write_run(records, results, "ppo40m_pcg_cached_s2_rerun", [1.0] * 10, steps=40_000_000, wall=4000.0,
               tested="pcg", counts=(58, 0, 0))
    runs = lt.load_runs(records, results)
    assert "**10 M steps**: no result" in lt.budget_verdict(runs)
    lines = lt.table_lines(runs)
    pooled = next(i for i, line in enumerate(lines) if line.startswith("| **ppo40m_pcg_cached** (3 of 3"))
    assert lines[pooled + 1].startswith(
        "| ppo40m_pcg_cached_s2_rerun (seed 2 run again, not pooled) | 40,000,000 | 1.11 | 10,000 |")
    assert lines[pooled].endswith("| 0.993 ± 0.009 | not evaluated | not evaluated |")  # seeds 1, 2 untested

    (records / "ppo10m_none_s1.json").write_text("{}")
    with pytest.raises(UserError, match="ppo10m_none_s1.json: not a training record"):
        lt.load_runs(records, results)
    with pytest.raises(SystemExit, match="empty: no training record"):
        lt.main(["--records", str(tmp_path / "empty"), "--results", str(results)])
