"""scripts/: the validation summary of training runs and the table splicer of the docs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def vs():
    return _load("validation_summary")


def _entry(step, success, collision, timeout):
    return {"num_timesteps": step, "success_rate": success, "collision_rate": collision,
            "timeout_rate": timeout, "mean_return": 0.0, "episodes": 144, "split": "validation"}


def _write_run(root: Path, name: str, history: list[dict]) -> None:
    (root / name).mkdir(parents=True)
    best = max(history, key=lambda e: e["success_rate"])
    (root / name / "selection.json").write_text(json.dumps({"rule": "max", "best": best, "history": history}))


def test_table_by_hand(vs, tmp_path, capsys):
    _write_run(tmp_path, "rec_pcg_s0", [_entry(100_000, 0.5, 0.25, 0.25), _entry(200_000, 0.9, 0.1, 0.0), _entry(300_000, 0.7, 0.2, 0.1)])
    _write_run(tmp_path, "rec_pcg_s1", [_entry(100_000, 0.8, 0.2, 0.0), _entry(200_000, 0.6, 0.3, 0.1), _entry(300_000, 0.7, 0.1, 0.2)])
    _write_run(tmp_path, "other", [_entry(100_000, 1.0, 0.0, 0.0)])  # no _s<seed>: ignored
    out = tmp_path / "summary.md"
    vs.main(["--runs", str(tmp_path), "--last", "2", "--out", str(out)])
    rows = [line for line in out.read_text().splitlines() if line.startswith("| rec_pcg")]
    # selected: s0 at 200k (0.9 / 0.1 / 0.0), s1 at 100k (0.8 / 0.2 / 0.0) -> means 0.85 / 0.15 / 0.0
    # last 2: s0 (0.9 + 0.7) / 2 = 0.8, s1 (0.6 + 0.7) / 2 = 0.65 -> 0.725 ± 0.075;
    # collision (0.15 + 0.2) / 2 = 0.175; timeout (0.05 + 0.15) / 2 = 0.1
    assert rows == ["| rec_pcg | 2 | 200k, 100k | 0.850 | 0.150 | 0.000 | 0.725 ± 0.075 | 0.175 | 0.100 | 3 |"]
    assert capsys.readouterr().out == out.read_text()


def test_bad_history_names_the_file(vs, tmp_path):
    (tmp_path / "rec_s0").mkdir()
    (tmp_path / "rec_s0" / "selection.json").write_text("{not json")
    with pytest.raises(SystemExit, match="rec_s0/selection.json"):
        vs.main(["--runs", str(tmp_path)])


def test_no_runs_is_an_error(vs, tmp_path):
    with pytest.raises(SystemExit, match="no run directory"):
        vs.main(["--runs", str(tmp_path)])


def test_splice_replaces_only_generated_tables(tmp_path):
    st = _load("splice_tables")
    (tmp_path / "results/agents").mkdir(parents=True)
    (tmp_path / "results/agents/validation_summary.md").write_text(
        "intro\n\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| new | 3 | 1k | 1 |\n\nmore\n")
    doc = tmp_path / "doc.md"
    doc.write_text("text\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| old | 1 | 2k | 0 |\n"
                   "| old2 | 1 | 2k | 0 |\nafter\n| other | table |\n|---|---|\n")
    st.main([str(doc), "--root", str(tmp_path)])
    assert doc.read_text() == ("text\n| run group | seeds | selected at | x |\n|---|---|---|---|\n| new | 3 | 1k | 1 |\n"
                               "after\n| other | table |\n|---|---|\n")
    (tmp_path / "results/agents/validation_summary.md").write_text("no table\n")
    with pytest.raises(SystemExit, match="validation_summary.md: no table"):
        st.main([str(doc), "--root", str(tmp_path)])
