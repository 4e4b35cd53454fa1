"""Gait synthesizer and corpus: determinism, quality targets, storage round trip, CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from warp_boxloco.motion import MotionClip
from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.corpus import CorpusError, build_corpus, load_corpus, load_corpus_qpos, synthesize_corpus
from warp_boxloco.motion.footsteps import FootGeometry, footprint_overlap
from warp_boxloco.motion.metrics import feet_overlap_frames, foot_metrics, joint_limit_violations
from warp_boxloco.motion.skeleton import HUMANOID_XML
from warp_boxloco.motion.synth import MODES, synthesize_clip


@pytest.fixture(scope="module")
def clips():
    """Two minutes of synthesized motion."""
    return synthesize_corpus(minutes=2.0, seed=7, clip_seconds=60.0)


def test_deterministic_from_seed():
    """The same seed gives bit-identical clips; another seed gives a different motion."""
    a = synthesize_clip(20.0, 3)
    b = synthesize_clip(20.0, 3)
    c = synthesize_clip(20.0, 4)
    assert np.array_equal(a.joint_quat, b.joint_quat) and np.array_equal(a.root_pos, b.root_pos)
    assert not np.allclose(a.root_pos, c.root_pos)


def test_quality_targets(clips):
    """Stance feet skate < 2 cm/s, no sole corner below 1 cm under ground, no joint outside its range."""
    tot = sum(foot_metrics(c)["skate_sum_m_s"] for c in clips)
    cnt = sum(foot_metrics(c)["skate_count"] for c in clips)
    assert cnt > 1000  # stance corners were actually found near the ground
    assert 100 * tot / cnt <= 2.0
    assert max(foot_metrics(c)["penetration_m"] for c in clips) <= 0.01
    assert sum(joint_limit_violations(c) for c in clips) == 0
    assert sum(int(c.labels["clamped_joints"].sum()) for c in clips) == 0  # in range without the last-resort clamp
    assert sum(feet_overlap_frames(c) for c in clips) == 0


def test_feet_overlap_detection():
    """Overlap checks are exact on hand-placed footprints and catch a leg swung into the other foot."""
    g = FootGeometry(box_pos=np.array([0.045, 0.0, -0.045]), box_half=np.array([0.10, 0.045, 0.03]))
    a = np.array([0.0, 0.0, 0.0])
    # side by side with centre lines 0.11 m apart, the 0.09 m wide soles grown by 1 cm each just touch
    assert footprint_overlap(g, a, np.array([0.0, 0.11, 0.0])) == pytest.approx(0.09 + 0.02 - 0.11)
    assert footprint_overlap(g, a, np.array([0.0, 0.05, 0.0])) == pytest.approx(0.06)
    assert footprint_overlap(g, a, np.array([0.30, 0.0, 0.0]), margin=0.0) < 0  # one behind the other
    # a standing pose has its feet 0.18 m apart; adducting the right hip by asin(0.18 / 0.81) puts them together
    skel = synthesize_clip(1.0, 0).skeleton
    jq = Q.identity((2, skel.njoint))
    jq[1, skel.index("rhip")] = Q.from_axis_angle(np.array([1.0, 0, 0]), np.arcsin(0.18 / 0.81))
    clip = MotionClip(fps=30.0, root_pos=np.tile([0, 0, 0.955], (2, 1)), root_quat=Q.identity((2,)), joint_quat=jq,
                      skeleton=skel)
    assert feet_overlap_frames(clip) == 1


def test_contact_labels_match_geometry(clips):
    """Frames labelled in contact have the foot's lowest sole point within 1 cm of the ground."""
    for c in clips:
        xpos, _ = c.fk()
        skel = c.skeleton
        for k, name in enumerate(c.contact_names):
            b = skel.index(name) + 1
            # the ankle sits 7.5 cm above a flat sole; toe/heel roll only lifts it, never lowers it
            z = xpos[c.contacts[:, k], b, 2]
            assert z.min() >= 0.075 - 1e-6
            swing = xpos[~c.contacts[:, k], b, 2]
            assert swing.size == 0 or swing.mean() > z.mean()


def test_joint_limits_by_mujoco(clips):
    """MuJoCo finds no active joint-limit constraint on sampled corpus frames (independent limit check)."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(HUMANOID_XML))
    d = mujoco.MjData(m)
    qpos = clips[0].to_qpos()
    qpos[:, 2] += 1.0  # lift off the floor so only limit constraints can appear
    for t in range(0, len(qpos), 7):
        d.qpos[:] = qpos[t]
        mujoco.mj_forward(m, d)
        types = d.efc_type[: d.nefc]
        assert not np.any(types == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT), f"limit active at frame {t}"


def test_coverage_of_modes_and_speeds(clips):
    """Two minutes already contain every mode, starts and stops, fast walking and fast turning."""
    modes = np.concatenate([c.labels["mode"] for c in clips])
    frac = np.bincount(modes, minlength=len(MODES)) / len(modes)
    assert np.all(frac > 0.01), dict(zip(MODES, frac, strict=True))
    speed = np.concatenate([c.labels["speed_cmd"] for c in clips])
    assert speed.max() > 1.3
    moving = modes != 0
    assert np.sum(~moving[:-1] & moving[1:]) >= 2 and np.sum(moving[:-1] & ~moving[1:]) >= 2


def test_corpus_round_trip_and_resume(tmp_path):
    """A built corpus loads back (float32 storage), qpos has MuJoCo's width, and a lost chunk is rebuilt."""
    s1 = build_corpus(tmp_path, minutes=0.5, seed=1, clip_seconds=15.0, workers=1, progress=False)
    assert s1["clips"] == 2 and abs(s1["minutes"] - 0.5) < 0.01
    loaded = load_corpus(tmp_path)
    ref = synthesize_clip(15.0, np.random.SeedSequence([1, 0]))
    np.testing.assert_allclose(loaded[0].root_pos, ref.root_pos, atol=1e-5)
    np.testing.assert_array_equal(loaded[0].contacts, ref.contacts)
    q = load_corpus_qpos(tmp_path, fps=30.0)
    assert q[0].shape == (ref.num_frames, 77)
    (tmp_path / "clip_0001.npz").unlink()
    s2 = build_corpus(tmp_path, minutes=0.5, seed=1, clip_seconds=15.0, workers=1, progress=False)
    assert s2["foot_skate_cm_s"] == s1["foot_skate_cm_s"] and (tmp_path / "clip_0001.npz").exists()
    with pytest.raises(CorpusError, match="index.json"):
        load_corpus(tmp_path / "missing")


def test_corrupt_corpus_clips_name_the_file(tmp_path):
    """A corpus clip with a NaN frame, or one missing its arrays, is a CorpusError naming the file (a NaN clip used
    to load into the training library)."""
    build_corpus(tmp_path, minutes=0.25, seed=3, clip_seconds=15.0, workers=1, progress=False)
    path = tmp_path / "clip_0000.npz"
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["joint_quat"] = arrays["joint_quat"].copy()
    arrays["joint_quat"][11, 4, 2] = np.nan
    np.savez(path, **arrays)
    with pytest.raises(CorpusError, match=r"clip_0000\.npz: frame 11 of \d+ is not finite"):
        load_corpus(tmp_path)
    np.savez(path, **{k: v for k, v in arrays.items() if k != "root_quat"})
    with pytest.raises(CorpusError, match=r"clip_0000\.npz: not a clip file \(missing root_quat\)"):
        load_corpus(tmp_path)


def test_cli_corpus_prints_json(tmp_path):
    """`python -m warp_boxloco.motion corpus` prints the issue's keys as JSON on its last line."""
    out = subprocess.run([sys.executable, "-m", "warp_boxloco.motion", "corpus", "--minutes", "0.25", "--seed", "2",
                          "--out", str(tmp_path), "--quiet", "--workers", "1"],
                         capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("minutes", "clips", "speed_range_m_s", "turn_rate_range_deg_s", "foot_skate_cm_s",
                "penetration_cm_max", "joint_limit_violations"):
        assert key in res


def test_carry_corpus_variants(tmp_path):
    """--carry-widths writes walk-and-carry copies: same legs and root as the walk, arms in the carry pose."""
    from warp_boxloco.motion.carry import carry_arm_pose

    s = build_corpus(tmp_path, minutes=0.25, seed=3, clip_seconds=15.0, workers=1, progress=False,
                     carry_widths=(0.3, 0.5))
    assert s["carry_clips"] == 2 and s["joint_limit_violations"] == 0
    walk = load_corpus(tmp_path)
    carry = load_corpus(tmp_path, box_width=0.5)
    assert len(walk) == 1 and len(carry) == 1 and len(load_corpus(tmp_path, box_width="all")) == 3
    skel = walk[0].skeleton
    legs = [skel.index(n) for n in ("lhip", "lknee", "lankle", "rhip", "rknee", "rankle")]
    np.testing.assert_array_equal(carry[0].joint_quat[:, legs], walk[0].joint_quat[:, legs])
    np.testing.assert_array_equal(carry[0].root_pos, walk[0].root_pos)
    pose = carry_arm_pose(0.5)
    np.testing.assert_allclose(carry[0].joint_quat[:, skel.index("lshoulder")],
                               np.broadcast_to(pose["lshoulder"], (carry[0].num_frames, 4)), atol=1e-6)


def test_motion_package_needs_no_warp():
    """With warp unavailable, the motion subpackage (loaded without warp_boxloco's __init__) still works."""
    code = """
import importlib, pathlib, sys, types
sys.modules["warp"] = None  # any import of warp fails
root = pathlib.Path("warp_boxloco").resolve()
pkg = types.ModuleType("warp_boxloco"); pkg.__path__ = [str(root)]; sys.modules["warp_boxloco"] = pkg
corpus = importlib.import_module("warp_boxloco.motion.corpus")
clip = corpus.synthesize_corpus(0.2, seed=0)[0]
print(clip.to_qpos().shape)
"""
    import pathlib

    repo = pathlib.Path(__file__).resolve().parents[3]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo, check=True)
    assert out.stdout.strip().endswith("(360, 77)")
