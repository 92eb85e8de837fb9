"""The human-driver replay on the 58 HBS test scenarios reproduces the published table exactly.

This checks the scenario extraction (ids, exclusions, start frame, goal), the clock and the metric
definitions at once. Published (Golchoubian et al., T-IV 2024): success 1.00, nav time 16.10 ± 5.57 s,
path length 45.83 ± 6.59 m, intrusion ratio 2.54 ± 3.93 %, min distance during intrusions
0.62 ± 0.29 m, speed at min distance 2.07 ± 1.66 m/s.
"""

from __future__ import annotations

import pytest

from sharedspace_env.__main__ import main
from sharedspace_env.human import HumanDriver, evaluate_human_driver
from sharedspace_env.published import PUBLISHED_HUMAN as PUBLISHED


@pytest.mark.hbs
def test_human_driver_table_matches_published(hbs):
    summary, records = evaluate_human_driver("test", recording=hbs)
    assert summary["episodes"] == 58 == len(records)
    assert summary["success"]["rate"] == 1.0
    assert summary["collision"]["count"] == summary["timeout"]["count"] == summary["out_of_bounds"]["count"] == 0
    for key, (mean, std) in PUBLISHED.items():
        got = summary[key]
        assert (round(got[0], 2), round(got[1], 2)) == (mean, std), f"{key}: {got} vs published {mean} ± {std}"


@pytest.mark.hbs
def test_human_driver_cli(hbs, capsys, tmp_path):
    out = tmp_path / "human.json"
    assert main(["human", "--split", "validation", "--no-progress", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "episodes: 48" in text and "nav time (s)" in text
    assert out.is_file()


def test_human_driver_needs_replay_mode():
    import gymnasium as gym

    from predictor.data.synthetic import car_passing_group

    env = gym.make("sharedspace_env:SharedSpace-v0",
                   config={"recording": car_passing_group(), "scenario_protocol": "all", "split": "all"})
    with pytest.raises(ValueError, match="Replay"):
        HumanDriver(env)


def test_human_driver_cli_on_a_users_csv(tmp_path, capsys):
    from predictor.data.synthetic import random_plaza, write_csv

    path = tmp_path / "plaza.csv"
    write_csv(random_plaza(60, vehicles=3, seed=1), path)
    assert main(["human", "--data", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "split 'all'" in out and "episodes: 3" in out and "success rate                1.00" in out


def test_scenarios_cli(hbs, capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "validation: 48 scenarios" in out and "train: 195 scenarios" in out and "test: 58 scenarios" in out
