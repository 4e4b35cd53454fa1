"""The synthesizer's style: the shipped fit reproduces from DeepMimic, and synthesized walking shows it."""

from __future__ import annotations

import json

import pytest

from warp_boxloco.motion.deepmimic import pybullet_motion_dir
from warp_boxloco.motion.style import fit_style, measure
from warp_boxloco.motion.synth import STYLE_JSON, GaitConfig, scripted_commands, synthesize_clip


@pytest.mark.skipif(pybullet_motion_dir() is None, reason="pybullet (optional extra 'deepmimic') not installed")
def test_shipped_fit_reproduces():
    """Fitting the installed DeepMimic walk/turn clips gives exactly the shipped gait_style.json values."""
    shipped = json.loads(STYLE_JSON.read_text())["fitted"]
    fit = fit_style(pybullet_motion_dir())["fitted"]
    assert fit.keys() == shipped.keys()
    for k, v in fit.items():
        assert v == pytest.approx(shipped[k], rel=1e-9), k


def test_synthesized_walk_shows_fitted_style():
    """A steady synthesized walk at the fit's speed has the fitted arm swing, elbow, lean, twist, step, stance."""
    cfg = GaitConfig()
    st = cfg.style
    v = st.style_speed
    clip = synthesize_clip(12.0, 0, cfg, commands=scripted_commands(cfg, 12.0, vx=v))
    cycle = int(round(2.0 / cfg.cadence(v) * cfg.fps))
    m = measure(clip.slice(150, 150 + cycle))
    fitted = json.loads(STYLE_JSON.read_text())["fitted"]
    assert m["arm_swing_per_m_at_lead"] == pytest.approx(fitted["arm_swing_per_m"], rel=0.15)
    assert m["arm_lead_s"] == pytest.approx(fitted["arm_lead"], abs=1.0 / cfg.fps)
    assert m["elbow"] == pytest.approx(fitted["elbow_walk"], rel=0.1)
    assert m["elbow_per_swing"] == pytest.approx(fitted["elbow_per_swing"], rel=0.15)
    assert m["trunk_lean"] == pytest.approx(fitted["trunk_lean_base"] + st.trunk_lean_per_speed * v, rel=0.15)
    assert m["pelvis_twist_per_m"] == pytest.approx(fitted["pelvis_twist_per_m"], rel=0.2)
    # walk ratio (step length per step/min) over one gait cycle at the speed of the straight walk it came from
    v = json.loads(STYLE_JSON.read_text())["clips"]["humanoid3d_walk.txt"]["speed"]
    clip = synthesize_clip(12.0, 0, cfg, commands=scripted_commands(cfg, 12.0, vx=v))
    cadence = cfg.cadence(v)
    m = measure(clip.slice(150, 150 + int(round(2.0 / cadence * cfg.fps))))
    assert m["step_length"] / (60.0 * cadence) == pytest.approx(fitted["walk_ratio"], rel=0.1)
    assert m["stance_centre"] == pytest.approx(fitted["stance_centre"], rel=0.1)


@pytest.mark.skipif(pybullet_motion_dir() is None, reason="pybullet (optional extra 'deepmimic') not installed")
def test_curves_close_to_deepmimic_walk():
    """Phase-aligned joint curves of the synthesized walk stay within the shipped validation RMS of DeepMimic's."""
    from warp_boxloco.motion.style import validate_style

    shipped = json.loads(STYLE_JSON.read_text())["validation_rms"]
    got = validate_style(pybullet_motion_dir())
    for k, v in got.items():
        assert v == pytest.approx(shipped[k], abs=1e-6), k
    # and they are close in absolute terms: pelvis height within 2 cm, elbow 5 deg, legs and arms 20 deg RMS
    assert got["pelvis_height"] < 2.0 and got["elbow_flexion"] < 5.0
    assert max(got["hip_flexion"], got["knee_flexion"], got["ankle_pitch"], got["shoulder_swing"]) < 20.0
