"""Timing records of the bench in the evaluation report: CPU and CUDA keys, card names, carried over by a
CPU-only evaluation."""

from __future__ import annotations

import json

from training.diffusion.bench import write_timing
from training.diffusion.evaluate import _earlier_cuda_timing


def _record(sec: float, foot_lock: bool, card: str, commit: str = "abc") -> dict:
    return {"seconds": sec, "foot_lock": foot_lock, "steps": 10, "guidance": 2.0, "precision": "fp32", "repeats": 9,
            "threads": 16, "card": card, "commit": commit, "command": "python -m training.diffusion.bench ..."}


def test_cuda_and_cpu_timings_go_into_their_own_keys(tmp_path):
    """A CUDA timing fills `cuda`, `cuda_device` and `cuda_detail` (with and without the cleanup) and keeps the
    CPU key; a CPU timing replaces only `cpu`; the extra report gets the same records."""
    path = tmp_path / "diffusion.json"
    path.write_text(json.dumps({"seconds_per_10s_motion": {"cpu": 0.36, "cuda": None}, "commit": "x"}))
    write_timing(str(path), "cuda", _record(0.0950, True, "NVIDIA H200"), note="H200, not H100")
    write_timing(str(path), "cuda", _record(0.0474, False, "NVIDIA H200"))
    write_timing(str(path), "cpu", _record(0.21, True, "some CPU x2", commit="def"))
    t = json.loads(path.read_text())["seconds_per_10s_motion"]
    assert t["cpu"] == 0.21 and t["cuda"] == 0.0950 and t["cuda_device"] == "NVIDIA H200"
    d = t["cuda_detail"]
    assert d["seconds_without_foot_lock"] == 0.0474 and d["steps"] == 10 and d["guidance"] == 2.0
    assert d["commit"] == "abc" and d["note"] == "H200, not H100" and d["card"] == "NVIDIA H200"
    assert t["cpu_detail"]["commit"] == "def" and t["cpu_detail"]["replaced_seconds"] == 0.36
    extra = json.loads((tmp_path / "diffusion_extra.json").read_text())
    assert extra["cuda_timing"]["seconds_per_10s_motion"] == 0.0950
    assert extra["cpu_timing"]["seconds_per_10s_motion"] == 0.21
    kept = _earlier_cuda_timing(str(path))  # what a CPU-only evaluation carries over
    assert kept["cuda"] == 0.0950 and kept["cuda_device"] == "NVIDIA H200"
    assert kept["cuda_detail"]["commit"] == "abc" and "kept_by_cpu_evaluation" in kept["cuda_detail"]
    assert "cpu" not in kept
    assert _earlier_cuda_timing(str(tmp_path / "missing.json")) == {}
