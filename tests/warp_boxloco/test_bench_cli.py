"""The simulator benchmark's command line: its JSON contract, the alternating repeats and no leftover files."""

import glob
import json
import os
import tempfile

import numpy as np
import pytest

from warp_boxloco import bench


def test_contact_bench_json_repeats_and_cleans_up(capsys):
    pattern = os.path.join(tempfile.gettempdir(), "boxloco_contact_*.xml")
    before = set(glob.glob(pattern))
    assert bench.main(["contact", "--device", "cpu", "--nworld", "2", "--nstep", "4", "--repeat", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("device", "nworld", "steps_per_second", "baseline", "baseline_steps_per_second", "ratio"):
        assert key in out
    assert out["baseline"] == "mujoco_c_1_thread" and out["nworld"] == 2 and out["repeat"] == 3
    assert len(out["ratios"]) == 3 and np.isclose(out["ratio"], np.median(out["ratios"]))
    assert out["ours"]["flags"] == 0 and out["ours"]["contacts_mean"] > 0
    assert set(glob.glob(pattern)) == before  # the scene file written for the run is gone


def test_bench_bad_model_is_a_clear_error(tmp_path, capsys):
    """A malformed or missing --model ends the benchmark with one line naming the file and the problem."""
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint type='weird'/></body></worldbody></mujoco>\n")
    assert bench.main(["physics", "--device", "cpu", "--nworld", "2", "--model", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"error: {bad}:1: <joint>: unknown joint type 'weird'" in err and "Traceback" not in err
    missing = tmp_path / "missing.xml"
    assert bench.main(["physics", "--device", "cpu", "--nworld", "2", "--model", str(missing)]) == 2
    assert f"error: {missing}: cannot read MJCF file" in capsys.readouterr().err


def test_bench_unknown_grouped_stage_is_a_usage_error(capsys):
    """--grouped names stages of SimOptions.grouped_stages: another name is argparse's error, naming it."""
    with pytest.raises(SystemExit) as exc:
        bench.main(["physics", "--device", "cpu", "--nworld", "2", "--grouped", "trunk_rows,pgs"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --grouped: unknown stage 'pgs'" in err and "Traceback" not in err
