"""The data summary command (python -m predictor.data / sharedspace data)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from predictor.data.__main__ import main
from predictor.data.summary import summarize, third_differences, tracking_smoothness
from predictor.data.synthetic import SceneBuilder, random_plaza, write_csv


def picture(path):
    from matplotlib.image import imread

    img = imread(path)
    assert img.shape[0] > 300 and img[..., :3].std() > 0.01  # a real picture, not blank


def test_summary_on_a_csv(tmp_path, capsys):
    p = tmp_path / "plaza.csv"
    write_csv(random_plaza(num_frames=200, pedestrians=30, seed=1), p)
    out_png = tmp_path / "plot.png"
    assert main(["--data", str(p), "--plot", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "dataset     plaza (1 scene" in text
    assert "pedestrian 30, vehicle 2, cyclist 1" in text
    assert "dt = 0.5 s (2 Hz)" in text and "smoothness" in text and "by time" in text
    for row in ("train", "validation", "test", "all"):
        assert f"\n  {row} " in text
    picture(out_png)


def csv_with_scenes(tmp_path):
    parts = []
    for k, (sid, n) in enumerate((("north", 30), ("south", 24), ("east", 40), ("west", 20))):
        rec = replace(random_plaza(num_frames=n, pedestrians=10, seed=k), scene_id=sid)
        p = tmp_path / f"_{sid}.csv"
        write_csv(rec, p, with_velocity=False)
        lines = p.read_text().splitlines()
        parts += lines if not parts else lines[1:]
    path = tmp_path / "clips.csv"
    path.write_text("\n".join(parts) + "\n")
    return path


def test_summary_of_a_multi_scene_csv_and_one_scene(tmp_path, capsys):
    p = csv_with_scenes(tmp_path)
    out_png = tmp_path / "grid.png"
    assert main(["--data", str(p), "--plot", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "dataset     clips (4 scenes" in text and "in 4 scenes of " in text
    assert "by scene" in text and "test" in text
    picture(out_png)
    assert main(["--data", str(p), "--per-scene"]) == 0
    table = capsys.readouterr().out.split("\nscenes\n")[1].splitlines()
    assert table[0].split() == ["scene", "split", "frames", "seconds", "peds", "cars", "windows", "targets"]
    assert [row.split()[0] for row in table[1:]] == ["north", "south", "east", "west"]
    assert table[1].split()[1] == "test"  # the default scene split: the first 31 % of scenes
    assert main(["--data", str(p), "--scene", "east"]) == 0
    text = capsys.readouterr().out
    assert "dataset     clips (1 scene" in text and "frames      " in text
    assert main(["--data", str(p), "--scene", "middle"]) == 2
    err = capsys.readouterr().err
    assert "no scene 'middle'" in err and "north, south, east, west" in err and "Traceback" not in err


def test_resample_option(tmp_path, capsys):
    p = tmp_path / "plaza.csv"
    write_csv(random_plaza(num_frames=200, pedestrians=30, seed=1), p)
    assert main(["--data", str(p), "--resample", "4"]) == 0
    assert "dt = 0.25 s (4 Hz)" in capsys.readouterr().out


def test_bad_csv_is_a_clear_error(tmp_path, capsys):
    p = tmp_path / "bad.csv"
    p.write_text("frame_id,agent_id,pos_x,pos_y,label,timestamp\n0,1,x,0,ped,0\n")
    assert main(["--data", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv, line 2, column 'pos_x'" in err and "Traceback" not in err


def test_short_scene_gets_a_note(tmp_path, capsys):
    p = tmp_path / "short.csv"
    write_csv(random_plaza(num_frames=80, pedestrians=20, seed=2), p)
    assert main(["--data", str(p)]) == 0
    assert "note        " in capsys.readouterr().out


def test_third_differences_and_smoothness():
    b = SceneBuilder(10)
    b.add((0.0, 0.0), (1.0, 0.5))  # constant velocity: third differences are 0
    b.add((5.0, 5.0), (0.0, 1.0), first=2, last=4)  # only 3 frames: none
    b.add((9.0, 9.0), (3.0, 0.0), cls="vehicle")  # not a pedestrian
    rec = b.build()
    d = third_differences(rec)
    assert d.shape == (7,) and np.allclose(d, 0)
    pos = rec.positions.copy()
    pos[5, 0, 0] += 0.01  # a 1 cm blip enters four differences with weights 1, 3, 3, 1
    from predictor.data import Recording

    bumped = Recording.from_arrays(np.where(rec.present[..., None], pos, np.nan), agent_class=rec.agent_class)
    np.testing.assert_allclose(np.sort(third_differences(bumped))[-4:], [0.01, 0.01, 0.03, 0.03], atol=1e-12)
    assert tracking_smoothness(bumped) == (pytest.approx(0.01), 7)


@pytest.mark.hbs
def test_summary_on_hbs(hbs, capsys):
    assert main([]) == 0
    text = capsys.readouterr().out
    assert "pedestrian 1115, vehicle 331, cyclist 29" in text
    assert "test 1081" in text and "3620 at dt = 0.5 s" in text
    s = summarize(hbs)
    assert (s.rows["test"].windows, s.rows["train"].windows, s.rows["validation"].windows) == (1081, 2142, 224)


@pytest.mark.dut
def test_summary_on_dut(dut, tmp_path, capsys):
    out_png = tmp_path / "dut.png"
    assert main(["--data", "dut", "--no-download", "--plot", str(out_png)]) == 0
    text = capsys.readouterr().out
    assert "dataset     dut (26 scenes" in text and "pedestrian 1186, vehicle 58, cyclist 0" in text
    assert "by scene" in text and "test 89 windows (9 scenes)" in text
    picture(out_png)
    assert summarize(dut).smoothness[0] > 0.05  # DUT's tracks are far rougher than HBS's (about 0.02 m)
    assert main(["--data", "dut", "--scene", "intersection_02", "--no-download"]) == 0
    text = capsys.readouterr().out
    assert "dataset     dut (1 scene" in text and "pedestrian 4, vehicle 3" in text


def test_help_runs_as_module():
    r = subprocess.run([sys.executable, "-m", "predictor.data", "--help"], capture_output=True, text=True, check=True)
    for opt in ("--plot", "--data", "--scene", "--resample", "--no-download"):
        assert opt in r.stdout
