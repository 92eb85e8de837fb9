"""agents.analysis: validation summaries and training records, failed scenarios, the paired bootstrap of
recipe differences, validation-test agreement, the safety-filter choice and the table splicer."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.analysis import (
    failed_scenarios,
    recipe_differences,
    safety_filter,
    tables,
    training_record,
    val_test_agreement,
    validation_summary,
)
from agents.errors import UserError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def vs():
    return validation_summary


def _entry(step, success, collision, timeout):
    return {"num_timesteps": step, "success_rate": success, "collision_rate": collision,
            "timeout_rate": timeout, "mean_return": 0.0, "episodes": 144, "split": "validation"}


def _write_run(root: Path, name: str, history: list[dict]) -> None:
    (root / name).mkdir(parents=True)
    best = max(history, key=lambda e: e["success_rate"])
    (root / name / "selection.json").write_text(json.dumps({"rule": "max", "best": best, "history": history}))


def test_table_by_hand(vs, tmp_path, capsys):
    _write_run(
        tmp_path,
        "rec_pcg_s0",
        [_entry(100_000, 0.5, 0.25, 0.25), _entry(200_000, 0.9, 0.1, 0.0), _entry(300_000, 0.7, 0.2, 0.1)],
    )
    _write_run(
        tmp_path,
        "rec_pcg_s1",
        [_entry(100_000, 0.8, 0.2, 0.0), _entry(200_000, 0.6, 0.3, 0.1), _entry(300_000, 0.7, 0.1, 0.2)],
    )
    _write_run(tmp_path, "other", [_entry(100_000, 1.0, 0.0, 0.0)])  # no _s<seed>: ignored
    out = tmp_path / "summary.md"
    vs.main(["--runs", str(tmp_path), "--last", "2", "--out", str(out)])
    rows = [line for line in out.read_text().splitlines() if line.startswith("| rec_pcg")]
    # selected: s0 at 200k (0.9 / 0.1 / 0.0), s1 at 100k (0.8 / 0.2 / 0.0) -> means 0.85 / 0.15 / 0.0
    # last 2: s0 (0.9 + 0.7) / 2 = 0.8, s1 (0.6 + 0.7) / 2 = 0.65 -> 0.725 ± 0.075;
    # collision (0.15 + 0.2) / 2 = 0.175; timeout (0.05 + 0.15) / 2 = 0.1
    assert rows == ["| rec_pcg | 2 (0, 1) | 200k, 100k | 0.850 | 0.150 | 0.000 | 0.725 ± 0.075 | 0.175 | 0.100 | 3 |"]
    assert capsys.readouterr().out == out.read_text()


def test_training_records_stand_in_for_lost_run_directories(vs, tmp_path, capsys):
    tr = training_record
    runs, records = tmp_path / "runs", tmp_path / "records"
    _write_run(runs, "rec_pcg_s0", [_entry(100_000, 0.5, 0.25, 0.25), _entry(200_000, 0.9, 0.1, 0.0)])
    _write_run(runs, "rec_pcg_s3", [_entry(100_000, 0.8, 0.2, 0.0), _entry(200_000, 0.6, 0.3, 0.1)])
    with pytest.raises(SystemExit, match="rec_pcg_s0: no final/ policy"):
        tr.main([str(runs / "rec_pcg_s0"), "--out", str(records)])
    for name in ("rec_pcg_s0", "rec_pcg_s3"):
        (runs / name / "final").mkdir()
        (runs / name / "config.json").write_text(json.dumps({"seed": int(name[-1])}))
    with pytest.raises(SystemExit, match="rec_pcg_s0/training_time.json: cannot be read"):
        tr.main([str(runs / "rec_pcg_s0"), "--out", str(records)])
    assert not records.exists()  # all or nothing
    for name in ("rec_pcg_s0", "rec_pcg_s3"):
        (runs / name / "training_time.json").write_text(json.dumps({"total_wall_time_s": 60.0}))
    tr.main([str(runs / "rec_pcg_s0"), str(runs / "rec_pcg_s3"), "--out", str(records)])
    record = json.loads((records / "rec_pcg_s3.json").read_text())
    assert record["run"] == "rec_pcg_s3" and record["config"] == {"seed": 3}
    assert record["training_time"] == {"total_wall_time_s": 60.0}
    assert record["selection"] == json.loads((runs / "rec_pcg_s3" / "selection.json").read_text())
    assert record["finished"] is True
    # a run stopped with agents.train --stop-at is recorded as unfinished; one killed (no final/, not stopped) is not
    _write_run(runs, "rec_pcg_s5", [_entry(100_000, 0.7, 0.2, 0.1)])
    (runs / "rec_pcg_s5" / "config.json").write_text(json.dumps({"seed": 5}))
    timing = {"sessions": [{"steps": 100_000, "until_timesteps": 100_000, "stopped": True}]}
    (runs / "rec_pcg_s5" / "training_time.json").write_text(json.dumps(timing))
    tr.main([str(runs / "rec_pcg_s5"), "--out", str(tmp_path / "stopped")])
    assert json.loads((tmp_path / "stopped" / "rec_pcg_s5.json").read_text())["finished"] is False
    (runs / "rec_pcg_s5" / "training_time.json").write_text(
        json.dumps({"sessions": [{**timing["sessions"][0], "stopped": False}]})
    )
    with pytest.raises(SystemExit, match="rec_pcg_s5: no final/ policy and not stopped"):
        tr.main([str(runs / "rec_pcg_s5"), "--out", str(tmp_path / "stopped")])
    shutil.rmtree(runs / "rec_pcg_s5")

    capsys.readouterr()
    vs.main(["--runs", str(runs), "--last", "1"])
    from_runs = capsys.readouterr().out
    vs.main(["--records", str(records), "--last", "1"])
    from_records = capsys.readouterr().out
    assert (
        f"from the run directories in {runs}." in from_runs
        and f"from the training records in {records}." in from_records
    )
    assert from_records.split("\n", 1)[1] == from_runs.split("\n", 1)[1]  # the same table
    assert "| rec_pcg | 2 (0, 3) | 200k, 100k | 0.850 |" in from_runs
    # a run directory replaces its record: s3 keeps its runs/ history, not the record changed below
    _write_run(runs, "rec_pcg_s4", [_entry(100_000, 1.0, 0.0, 0.0)])
    (records / "rec_pcg_s3.json").write_text(
        json.dumps(
            {
                **record,
                "selection": {"best": _entry(100_000, 0.0, 1.0, 0.0), "history": [_entry(100_000, 0.0, 1.0, 0.0)]},
            }
        )
    )
    vs.main(["--runs", str(runs), "--records", str(records), "--last", "1"])
    assert "| rec_pcg | 3 (0, 3, 4) | 200k, 100k, 100k |" in capsys.readouterr().out
    (records / "rec_pcg_s0.json").write_text(json.dumps({"run": "rec_pcg_s0"}))
    with pytest.raises(SystemExit, match="rec_pcg_s0.json: not a validation history"):
        vs.main(["--records", str(records)])


def test_bad_history_names_the_file(vs, tmp_path):
    (tmp_path / "rec_s0").mkdir()
    (tmp_path / "rec_s0" / "selection.json").write_text("{not json")
    with pytest.raises(SystemExit, match="rec_s0/selection.json"):
        vs.main(["--runs", str(tmp_path)])


def test_no_runs_is_an_error(vs, tmp_path):
    with pytest.raises(SystemExit, match="no run directory"):
        vs.main(["--runs", str(tmp_path)])


def test_splice_replaces_only_generated_tables(tmp_path, capsys):
    st = tables
    (tmp_path / "results/agents").mkdir(parents=True)
    (tmp_path / "results/agents/validation_summary.md").write_text(
        "intro\n\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| new | 3 | 1k | 1 |\n\nmore\n"
    )
    doc = tmp_path / "doc.md"
    doc.write_text(
        "text\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| old | 1 | 2k | 0 |\n"
        "| old2 | 1 | 2k | 0 |\nafter\n| other | table |\n|---|---|\n"
    )
    st.main(
        [
            str(doc),
            "--root",
            str(tmp_path),
            "--source",
            "| run group | seeds | selected at |=results/agents/validation_summary.md",
        ]
    )
    assert capsys.readouterr().out == f"{doc}: 1 table(s) replaced\n"
    assert doc.read_text() == (
        "text\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| new | 3 | 1k | 1 |\n"
        "after\n| other | table |\n|---|---|\n"
    )
    (tmp_path / "results/agents/validation_summary.md").write_text("no table\n")
    with pytest.raises(SystemExit, match="validation_summary.md: no table"):
        st.main(
            [
                str(doc),
                "--root",
                str(tmp_path),
                "--source",
                "| run group | seeds | selected at |=results/agents/validation_summary.md",
            ]
        )
    # a source may be a function giving the table's lines
    lines, n = st.splice(
        ["| a | b |", "|---|---|", "| 1 | 2 |", "end"],
        tmp_path,
        {"| a |": lambda: ["| a | b |", "|---|---|", "| 3 | 4 |"]},
    )
    assert (lines, n) == (["| a | b |", "|---|---|", "| 3 | 4 |", "end"], 1)


def _episodes_csv(path: Path, outcomes: dict[int, str]) -> str:
    rows = ["scenario_id,start_offset,outcome,steps"] + [f"{sid},,{o},10" for sid, o in outcomes.items()]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def test_failed_scenarios_counts_failures_per_group_most_failed_first(tmp_path):
    fs = failed_scenarios
    _episodes_csv(tmp_path / "a_s0.csv", {1: "success", 2: "timeout", 3: "collision"})
    _episodes_csv(tmp_path / "a_s1.csv", {1: "success", 2: "timeout", 3: "success"})
    _episodes_csv(tmp_path / "b_s0.csv", {1: "out_of_bounds", 2: "collision", 3: "success"})
    _episodes_csv(tmp_path / "b_s1.csv", {1: "other", 2: "success", 3: "success"})  # other = x
    table = fs.main([f"A={tmp_path}/a_s*.csv", f"B={tmp_path}/b_s*.csv", "--out", str(tmp_path / "t.md")])
    rows = [line for line in table.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert rows == [
        "| 2 | 5 | 2 (tt) | 1 (c) | 3 of 4 |",
        "| 1 | 5 | 0 | 2 (ox) | 2 of 4 |",
        "| 3 | 5 | 1 (c) | 0 | 1 of 4 |",
    ]
    assert "| scenario | start frame | A (2 runs) | B (2 runs) | runs failing |" in table
    assert (tmp_path / "t.md").read_text() == table


def test_failed_scenarios_names_the_bad_file_and_line(tmp_path):
    fs = failed_scenarios
    (tmp_path / "x.csv").write_text("scenario_id,outcome\n1,success\n")
    with pytest.raises(
        SystemExit, match=r"x\.csv: not an agents.evaluate episode CSV \(missing columns \['start_offset'\]\)"
    ):
        fs.main([f"A={tmp_path}/x.csv"])
    _episodes_csv(tmp_path / "y.csv", {1: "success", 2: "crashed"})
    with pytest.raises(SystemExit, match=r"y\.csv, line 3: unknown outcome 'crashed'"):
        fs.main([f"A={tmp_path}/y.csv"])
    with pytest.raises(SystemExit, match="no file matches"):
        fs.main([f"A={tmp_path}/none*.csv"])
    with pytest.raises(SystemExit, match="expected LABEL=GLOB"):
        fs.main([str(tmp_path / "y.csv")])


def _group(tmp_path: Path, name: str, runs: list[dict[int, str]]) -> str:
    for seed, outcomes in enumerate(runs):
        _episodes_csv(tmp_path / f"{name}_s{seed}.csv", outcomes)
    return f"{name}={tmp_path}/{name}_s*.csv"


def test_recipe_differences_by_hand(tmp_path):
    rd = recipe_differences
    ok = {sid: "success" for sid in range(10)}
    worse = {**ok, 0: "collision", 1: "collision", 2: "timeout"}  # 0.7 / 0.2 / 0.1
    text = rd.main(
        [
            _group(tmp_path, "ref", [ok, ok]),
            _group(tmp_path, "same", [ok, ok]),
            _group(tmp_path, "worse", [worse, worse]),
            "--draws",
            "500",
            "--out",
            str(tmp_path / "d.md"),
        ]
    )
    rows = {line.split(" |")[0][2:]: line for line in text.splitlines() if line.startswith("| ") and "(2)" in line}
    assert rows["ref (2)"] == (
        "| ref (2) | 10 | 1.000 [1.000, 1.000] | 0.000 [0.000, 0.000] | 0.000 [0.000, 0.000] | "
        "reference | reference | reference |"
    )
    assert rows["same (2)"].endswith("| +0.000 [+0.000, +0.000] | +0.000 [+0.000, +0.000] | +0.000 [+0.000, +0.000] |")
    cells = rows["worse (2)"].split(" | ")
    assert cells[2].startswith("0.700 [") and cells[3].startswith("0.200 [") and cells[4].startswith("0.100 [")
    assert cells[5].startswith("-0.300 [") and cells[6].startswith("+0.200 [") and cells[7].startswith("+0.100 [")
    # each draw of the 10 scenarios holds some copies of the 3 failing ones: the interval brackets -0.3, stays <= 0
    low, high = (float(x) for x in cells[5].split("[")[1].rstrip("]").split(", "))
    assert -0.7 <= low < -0.3 < high <= 0.0
    assert (tmp_path / "d.md").read_text() == text
    with pytest.raises(SystemExit, match="at least one group"):
        rd.main([_group(tmp_path, "ref", [ok, ok])])


def test_recipe_differences_pairs_scenarios_and_resamples_runs():
    rd = recipe_differences
    rng = np.random.default_rng(1)
    a = {name: rng.random((1, 40)) < 0.5 for name in rd.RATES}
    scenario_of = np.repeat(np.arange(20), 2)  # two start offsets per scenario
    ref, twin = rd.bootstrap_rates([a, a], scenario_of, draws=300)
    assert ref["success"].std() > 0.05  # scenario resampling moves each rate ...
    assert np.array_equal(ref["success"], twin["success"])  # ... but the same draw serves both groups
    # runs only: the replicates are means of resampled runs (2 runs at rates 0.5 and 1.0)
    two = {name: np.array([[True, False] * 2, [True] * 4]) for name in rd.RATES}
    (runs_only,) = rd.bootstrap_rates([two], np.arange(4), draws=200, resample="runs")
    assert set(np.round(runs_only["success"], 6)) == {0.5, 0.75, 1.0}
    (scen_only,) = rd.bootstrap_rates([two], np.arange(4), draws=200, resample="scenarios")
    assert scen_only["success"].min() >= 0.5 and scen_only["success"].max() <= 1.0
    with pytest.raises(ValueError, match="resample 'seeds'"):
        rd.bootstrap_rates([two], np.arange(4), resample="seeds")


def test_recipe_differences_names_a_file_with_other_episodes(tmp_path):
    rd = recipe_differences
    ok = {sid: "success" for sid in range(4)}
    ref = _group(tmp_path, "ref", [ok])
    _episodes_csv(tmp_path / "short_s0.csv", {0: "success", 1: "success", 2: "success"})
    with pytest.raises(SystemExit, match=r"short_s0\.csv: holds other episodes .*missing \[\(3, ''\)\]"):
        rd.main([ref, f"short={tmp_path}/short_s*.csv"])


def test_recipe_differences_names_the_split_from_the_result_json(tmp_path):
    rd = recipe_differences
    ok = {sid: "success" for sid in range(4)}
    groups = [_group(tmp_path, "a", [ok]), _group(tmp_path, "b", [ok])]
    assert "The split is not recorded" in rd.main(groups)
    for name, split in (("a_s0", "validation"), ("b_s0", "validation")):
        (tmp_path / f"{name}.json").write_text(json.dumps({"protocol": {"split": split}, "table": {}}))
    text = rd.main(groups)
    assert "Episodes of the validation split." in text and "test split" not in text
    (tmp_path / "b_s0.json").write_text(json.dumps({"protocol": {"split": "test"}, "table": {}}))
    with pytest.raises(SystemExit, match=r"different splits \(a_s0\.csv: validation; b_s0\.csv: test\)"):
        rd.main(groups)
    (tmp_path / "b_s0.json").unlink()
    with pytest.raises(SystemExit, match=r"b_s0\.csv: no result JSON beside it"):
        rd.main(groups)
    (tmp_path / "b_s0.json").write_text("{")
    with pytest.raises(SystemExit, match=r"b_s0\.json: not a result file"):
        rd.main(groups)


def _validation_result(
    path: Path, policy: str, options, success: int, collision: int, interventions: int = 0, split: str = "validation"
) -> None:
    table = {
        "episodes": 10,
        "success": {"count": success},
        "collision": {"count": collision},
        "timeout": {"count": 10 - success - collision},
        "safety_interventions": {"count": interventions, "decisions": 100},
    }
    path.write_text(
        json.dumps({"policy": policy, "protocol": {"split": split, "safety_filter": options}, "table": table})
    )


def test_safety_filter_selection_pools_runs_and_breaks_ties_in_order(tmp_path, capsys):
    sel = safety_filter
    wide, tight, near = (
        {"margin": 0.6, "horizon": 1.0},
        {"margin": 0.3, "horizon": 1.0},
        {"margin": 0.0, "horizon": 0.5},
    )
    for run in ("a", "b"):
        _validation_result(tmp_path / f"{run}_nofilter_validation_offsets.json", run, None, 6, 4)
        _validation_result(tmp_path / f"{run}_wide_validation_offsets.json", run, wide, 9, 0, interventions=30)
        _validation_result(tmp_path / f"{run}_tight_validation_offsets.json", run, tight, 9, 0, interventions=10)
    # near: 18 of 20 as well, but with collisions; the no-filter row is never chosen
    _validation_result(tmp_path / "a_near_validation_offsets.json", "a", near, 10, 0)
    _validation_result(tmp_path / "b_near_validation_offsets.json", "b", near, 8, 2)
    out = tmp_path / "chosen.md"
    # wide and tight tie on success and collisions: the preferred setting wins, else fewer changed actions
    assert sel.main([str(tmp_path), "--out", str(out), "--prefer", json.dumps(wide)]) == "margin 0.6 m, horizon 1 s"
    assert json.loads(out.with_suffix(".json").read_text())["chosen"] == wide
    text = out.read_text()
    assert "| margin 0.3 m, horizon 1 s | 2 | 20 | 18 (0.900) | 0 (0.000) | 2 (0.100) | 10.0 % |" in text
    assert "| margin 0.6 m, horizon 1 s (chosen) | 2 | 20 | 18 (0.900) | 0 (0.000) | 2 (0.100) | 30.0 % |" in text
    assert "| no filter | 2 | 20 | 12 (0.600) | 8 (0.400) | 0 (0.000) | - |" in text
    assert sel.main([str(tmp_path)]) == "margin 0.3 m, horizon 1 s"
    # success decides before anything else
    _validation_result(tmp_path / "a_near_validation_offsets.json", "a", near, 10, 0)
    _validation_result(tmp_path / "b_near_validation_offsets.json", "b", near, 9, 1)
    assert sel.main([str(tmp_path), "--prefer", json.dumps(wide)]) == "margin 0 m, horizon 0.5 s"


def test_safety_filter_selection_refuses_test_results(tmp_path):
    sel = safety_filter
    _validation_result(tmp_path / "a_validation_offsets.json", "a", {"margin": 0.3}, 9, 0, split="test")
    with pytest.raises(SystemExit, match="only validation results"):
        sel.main([str(tmp_path)])
    with pytest.raises(SystemExit, match="no \\*_validation_offsets.json"):
        sel.main([str(tmp_path / "empty")])


def test_committed_validation_records_table_regenerates(vs, tmp_path, monkeypatch):
    # results/agents/validation_records.md is the table of the committed training records, nothing else
    root = ROOT
    monkeypatch.chdir(root)  # the table names the records directory as given
    out = tmp_path / "validation_records.md"
    vs.main(["--records", "results/agents/training", "--out", str(out)])
    assert out.read_text() == (root / "results/agents/validation_records.md").read_text()


def _result(path: Path, success: float) -> None:
    path.write_text(json.dumps({"protocol": {"split": "test"}, "table": {"success": {"rate": success}}}))


def test_val_test_agreement_pairs_seeds_and_ranks_by_hand(tmp_path, capsys):
    va = val_test_agreement
    old = tmp_path / "old.md"  # seeds without ids: 0..n-1
    old.write_text(
        "| run group | seeds | selected at | last 5 success | evaluations |\n|---|---|---|---|---|\n"
        "| a_pcg_cached | 2 | 1k, 2k | 0.990 ± 0.001 | 15 |\n"
        "| b_none | 1 | 1k | 0.950 ± 0.000 | 15 |\n"
        "| c_pcg_cached | 1 | 1k | 0.900 ± 0.000 | 15 |\n"
    )
    new = tmp_path / "new.md"  # explicit ids; a later table wins for a group in both
    new.write_text(
        "| run group | seeds (ids) | last 5 success |\n|---|---|---|\n"
        "| c_pcg_cached | 1 (7) | 0.970 ± 0.000 |\n| d_ground_truth | 1 (0) | 0.800 |\n"
    )
    res = tmp_path / "res"
    res.mkdir()
    for name, rate in [
        ("a_pcg_cached_s0_eval-pcg_cached", 0.90),
        ("a_pcg_cached_s1_eval-pcg_cached", 0.92),
        ("a_pcg_cached_s0_eval-pcg", 0.80),
        ("a_pcg_cached_s1_eval-pcg", 0.84),
        ("b_none_s0_eval-none", 0.93),
        ("c_pcg_cached_s7_eval-pcg_cached", 0.95),
        ("c_pcg_cached_s0_eval-pcg_cached", 0.10),  # seed 0 of c is not in the winning table
        ("c_pcg_cached_s7_eval-pcg", 0.94),
    ]:
        _result(res / f"{name}_test_offsets.json", rate)
    out = tmp_path / "agreement.md"
    va.main(["--validation", str(old), str(new), "--results", str(res), "--out", str(out)])
    text = out.read_text()
    assert text == capsys.readouterr().out
    rows = [line for line in text.splitlines() if line.startswith("| ")][1:4]
    assert rows == [
        "| a_pcg_cached | 0, 1 | 0.990 | 0.910 | 0.820 |",  # sorted by validation
        "| c_pcg_cached | 7 | 0.970 | 0.950 | 0.940 |",
        "| b_none | 0 | 0.950 | 0.930 | - |",
    ]
    # validation order a > c > b, test order c > b > a: ranks (3, 2, 1) vs (1, 3, 2) -> rho = -0.5
    assert "| validation vs test, training forecaster | 3 | -0.50 |" in text
    assert "top half" not in text and "online PCG, PCG groups" not in text  # fewer than 3 groups each
    assert "a_pcg_cached (0.990), is test rank 3 of 3 (0.910)" in text and "(test below validation in 3 of 3)" in text
    assert "Not compared (no test result for every seed with the training forecaster): d_ground_truth." in text


def test_val_test_agreement_spearman_and_errors(tmp_path):
    va = val_test_agreement
    assert list(va.ranks(np.array([0.3, 0.1, 0.3, 0.2]))) == [3.5, 1.0, 3.5, 2.0]
    x = np.arange(8.0)
    rho, p = va.spearman(x, x**3)  # monotone: rho 1, and no permutation of 8 does as well but a few
    assert rho == pytest.approx(1.0) and p < 0.01
    assert va.spearman(x, -x)[0] == pytest.approx(-1.0)
    bad = tmp_path / "bad.md"
    bad.write_text("| run group | seeds | last 5 success |\n|---|---|---|\n| a_none | three | 0.9 |\n")
    with pytest.raises(UserError, match=r"bad.md: table row 3 \('a_none'\).*seeds cell"):
        va.read_validation(bad)
    bad.write_text("| run group | seeds | last 5 success |\n|---|---|---|\n| a_none |\n")  # a short row
    with pytest.raises(UserError, match=r"bad.md: table row 3 \('a_none'\)"):
        va.read_validation(bad)
    bad.write_text("| run group | seeds | success |\n|---|---|---|\n| a_none | 3 | 0.9 |\n")
    with pytest.raises(UserError, match="bad.md: the table has no 'last N success' column"):
        va.read_validation(bad)
    (tmp_path / "a_none_s0_eval-none_test_offsets.json").write_text("{}")
    with pytest.raises(UserError, match="a_none_s0_eval-none_test_offsets.json: not a result file"):
        va.mean_test_success(tmp_path, "a_none", [0], "none")
    with pytest.raises(UserError, match="test results for only 0 of the validation groups"):
        va.agreement_markdown({"x_none": ([0], 0.9)}, tmp_path / "empty", [bad])


def test_committed_val_test_agreement_regenerates(tmp_path, monkeypatch):
    # results/agents/val_test_agreement.md comes from the committed validation tables and result files
    root = ROOT
    monkeypatch.chdir(root)  # the text names its inputs as given
    out = tmp_path / "val_test_agreement.md"
    val_test_agreement.main(
        [
            "--validation",
            "results/agents/validation_summary.md",
            "results/agents/validation_records.md",
            "--out",
            str(out),
        ]
    )
    assert out.read_text() == (root / "results/agents/val_test_agreement.md").read_text()


@pytest.mark.parametrize("module", [failed_scenarios, recipe_differences, safety_filter, tables, training_record,
                                    val_test_agreement, validation_summary], ids=lambda m: m.__name__)
def test_every_tool_has_help(module, capsys):
    with pytest.raises(SystemExit) as exc:
        module.main(["--help"])
    assert exc.value.code == 0 and f"python -m {module.__name__}" in capsys.readouterr().out
