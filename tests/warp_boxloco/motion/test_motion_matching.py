"""Motion-matching baseline: replays its own data exactly and follows unseen root paths."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.corpus import synthesize_corpus
from warp_boxloco.motion.matching import MatchConfig, MatchingDatabase, match_trajectory
from warp_boxloco.motion.metrics import foot_metrics, joint_limit_violations
from warp_boxloco.motion.synth import synthesize_clip


@pytest.fixture(scope="module")
def db():
    """A database of three minutes of synthesized motion."""
    return MatchingDatabase.build(synthesize_corpus(3.0, seed=0, clip_seconds=60.0))


def test_replays_database_path(db):
    """Started on a database frame and asked for that clip's own path, it replays the clip exactly."""
    clip = synthesize_corpus(3.0, seed=0, clip_seconds=60.0)[1].slice(200, 500)
    start = int(np.flatnonzero((db.clip_id == 1) & (db.frame_id == 200))[0])
    out = match_trajectory(db, clip.root_pos[:, :2], Q.yaw(clip.root_quat), MatchConfig(foot_lock=False),
                           start_index=start)
    assert out.labels["jump"].sum() == 0
    np.testing.assert_allclose(out.root_pos, clip.root_pos, atol=1e-9)
    np.testing.assert_allclose(out.joint_quat, clip.joint_quat, atol=1e-12)
    # the synthesized data does not slide, so foot locking leaves the pose (it only cancels the sub-mm
    # motion of heel corners still within 1 cm of the ground while the foot rolls over its toe)
    locked = match_trajectory(db, clip.root_pos[:, :2], Q.yaw(clip.root_quat), start_index=start)
    np.testing.assert_allclose(locked.fk()[0], clip.fk()[0], atol=1e-3)


def test_follows_unseen_path(db):
    """On the root path of a clip from another seed it stays close in position and heading."""
    tgt = synthesize_clip(20.0, 123)
    out = match_trajectory(db, tgt.root_pos[:, :2], Q.yaw(tgt.root_quat))
    assert out.num_frames == tgt.num_frames
    err = np.linalg.norm(out.root_pos[:, :2] - tgt.root_pos[:, :2], axis=1)
    dyaw = np.abs((Q.yaw(out.root_quat) - Q.yaw(tgt.root_quat) + np.pi) % (2 * np.pi) - np.pi)
    assert err.mean() < 0.2 and np.degrees(dyaw).mean() < 10.0
    # foot locking: feet labelled in contact (by the played database frames) stop sliding
    loose = match_trajectory(db, tgt.root_pos[:, :2], Q.yaw(tgt.root_quat), MatchConfig(foot_lock=False))
    fm, fl = foot_metrics(out), foot_metrics(loose)
    skate, skate_loose = (100 * m["skate_sum_m_s"] / m["skate_count"] for m in (fm, fl))
    assert skate < 1.0 < skate_loose and joint_limit_violations(out) == 0
    assert fm["penetration_m"] < 1e-3  # feet dipped by blended poses are lifted onto the ground
    np.testing.assert_array_equal(out.root_pos, loose.root_pos)  # the IK only moves the legs
    # standing still where the path stands still: a constant path gives almost no travel
    still = match_trajectory(db, np.zeros((90, 2)), np.zeros(90))
    assert np.linalg.norm(still.root_pos[-1, :2]) < 0.15
