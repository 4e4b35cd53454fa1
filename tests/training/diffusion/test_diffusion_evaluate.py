"""Evaluation statistics of generated motion: the seam criterion with the gait phase held equal."""

from __future__ import annotations

import numpy as np
import torch

from training.diffusion.evaluate import seam_continuity, seam_phase_matched
from training.diffusion.longform import Generated


def test_phase_matched_seam_statistic_removes_a_phase_mix_difference():
    """Legs that swing more often at seams (80 % vs 30 % of frames) but move alike in each phase fail the
    plain pooled criterion; reweighting the inside to the seams' phase mix gives the seams' p99."""
    rng = np.random.default_rng(0)
    b, f, m = 64, 300, 19
    near_seam = np.isin(np.arange(f) % 15, (14, 0))
    swing = rng.random((b, f, 2)) < np.where(near_seam, 0.8, 0.3)[None, :, None]
    both_swing = swing[:, :-1] & swing[:, 1:]  # (B, F-1, 2) swing transitions per leg
    inc = rng.uniform(0.0, 1.0, (b, f - 1, m))  # upper body
    for leg, joints in ((0, (0, 1, 2)), (1, (3, 4, 5))):
        for j in joints:
            inc[:, :, j] = np.where(both_swing[..., leg], rng.uniform(5, 15, (b, f - 1)), rng.uniform(0, 3, (b, f - 1)))
    ang = np.radians(np.concatenate([np.zeros((b, 1, m)), np.cumsum(inc, 1)], 1))
    q = np.zeros((b, f, m, 4))
    q[..., 0], q[..., 1] = np.cos(ang / 2), np.sin(ang / 2)
    g = Generated(None, None, torch.as_tensor(q), None, None, contacts=torch.as_tensor(~swing))
    plain = seam_continuity(g)
    out = seam_phase_matched(g, boot=10)
    assert abs(out["seam_p99_deg"] - plain["seam_p99_deg"]) < 1e-3
    assert abs(out["inside_p99_deg"] - plain["inside_p99_deg"]) < 1e-3
    assert out["seam_p99_deg"] > out["inside_p99_deg"] + 1.0  # the phase mix alone fails the plain criterion
    assert abs(out["inside_phase_matched_p99_deg"] - out["seam_p99_deg"]) < 0.3
    sw = out["legs_by_phase"]["swing"]
    assert sw["seam_share"] > 0.5 > 0.2 > sw["inside_share"] - 0.1
    assert abs(sw["seam_p99_deg"] - sw["inside_p99_deg"]) < 0.3
    assert out["bootstrap_seam_minus_inside_p99_deg"]["p5"] > 0.5
    assert seam_phase_matched(Generated(None, None, torch.as_tensor(q), None, None)) is None  # no stance labels
