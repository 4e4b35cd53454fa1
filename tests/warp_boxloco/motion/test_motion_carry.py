"""Carry pose, walk-and-carry augmentation and the pick-up / put-down reference, checked geometrically."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.motion import quat as Q
from warp_boxloco.motion.carry import PALM_HALF, carry_arm_pose, carry_augment, pickup_reference
from warp_boxloco.motion.metrics import foot_metrics, joint_limit_violations
from warp_boxloco.motion.skeleton import humanoid_skeleton
from warp_boxloco.motion.synth import synthesize_clip


def _palms(clip):
    """World palm-surface centres (T, 2, 3) and inward normals (T, 2, 3) of the left and right hand."""
    xpos, xquat = clip.fk()
    skel = clip.skeleton
    out, normals = [], []
    for name in ("lwrist", "rwrist"):
        b = skel.index(name) + 1
        centre = xpos[:, b] + Q.rotate(xquat[:, b], skel.boxes[b][0])
        # the palm is the hand box's -z face (palms down in the T-pose)
        n = Q.rotate(xquat[:, b], np.array([0.0, 0.0, -1.0]))
        out.append(centre + PALM_HALF * n)
        normals.append(n)
    return np.stack(out, 1), np.stack(normals, 1)


@pytest.mark.parametrize("width", [0.3, 0.4, 0.5])
def test_carry_pose_holds_box_of_width(width):
    """The carry pose puts the palms (within 15 degrees) face to face, `width` apart, in front of the chest."""
    skel = humanoid_skeleton()
    clip = carry_augment(synthesize_clip(3.0, 2), width)
    palms, normals = _palms(clip)
    np.testing.assert_allclose(np.linalg.norm(palms[:, 0] - palms[:, 1], axis=1), width, atol=1e-3)
    chest = skel.index("chest") + 1
    xpos, xquat = clip.fk()
    side_l = Q.rotate(xquat[:, chest], np.array([0.0, -1.0, 0.0]))  # inward for the left palm
    assert np.all(np.sum(normals[:, 0] * side_l, axis=1) > np.cos(np.radians(15)))  # palm within 15 deg of inward
    ahead = Q.rotate(Q.conj(xquat[:, chest]), 0.5 * (palms[:, 0] + palms[:, 1]) - xpos[:, chest])[:, 0]
    assert np.all(ahead > 0.15)
    assert joint_limit_violations(clip) == 0
    pose = carry_arm_pose(width)
    assert set(pose) == {"lclavicle", "lshoulder", "lelbow", "lwrist", "rclavicle", "rshoulder", "relbow", "rwrist"}


@pytest.mark.parametrize("height", [0.3, 0.5, 0.7])
def test_pickup_reference_reaches_and_holds_box(height):
    """Pick-up: feet stay put, limits hold, COM over the feet, palms on the box sides from grasp on."""
    clip = pickup_reference(height, box_width=0.4)
    skel = clip.skeleton
    assert joint_limit_violations(clip) == 0
    fm = foot_metrics(clip)
    assert fm["skate_count"] > 0 and fm["skate_sum_m_s"] / fm["skate_count"] < 1e-9 and fm["penetration_m"] < 1e-9
    xpos, xquat = clip.fk()
    com = np.sum((xpos + Q.rotate(xquat, skel.coms)) * skel.masses[:, None], axis=1) / skel.masses.sum()
    la = skel.index("lankle") + 1
    pos, half = skel.boxes[la]
    heel, toe = xpos[:, la, 0] + pos[0] - half[0], xpos[:, la, 0] + pos[0] + half[0]
    assert np.all(com[:, 0] > heel) and np.all(com[:, 0] < toe)
    palms, _ = _palms(clip)
    held = clip.labels["phase"] >= 3
    box = clip.labels["box_pos"]
    # while held, the box centre is midway between the palms and the palms are one box width apart
    np.testing.assert_allclose(0.5 * (palms[held, 0] + palms[held, 1]), box[held], atol=0.01)
    np.testing.assert_allclose(np.linalg.norm(palms[held, 0] - palms[held, 1], axis=1), 0.4, atol=0.01)
    # at grasp the box still sits on the platform (bottom at platform height), then it is lifted
    i = int(np.argmax(held))
    assert abs(box[i, 2] - 0.15 - height) < 1e-9 and box[-1, 2] > height + 0.3
    down = pickup_reference(height, put_down=True)
    np.testing.assert_allclose(down.root_pos, clip.root_pos[::-1])


def test_pickup_unreachable_height():
    """A box too low for any feasible crouch gives a clear error naming the height."""
    with pytest.raises(ValueError, match="height 0.15 m"):
        pickup_reference(0.0)


def test_pyvista_strip(tmp_path):
    """The pyvista strip of the pick-up reference renders one panel per frame, not a blank image."""
    pytest.importorskip("pyvista")
    pytest.importorskip("pxr")
    import imageio.v3 as iio

    from warp_boxloco.motion.__main__ import pyvista_strip

    out = pyvista_strip(pickup_reference(0.5).slice(0, 60, 20), str(tmp_path / "s.png"), frames=2, size=(320, 384))
    img = iio.imread(out["out"])
    assert img.shape[:2] == (384, 640) and img.std() > 5
