"""A folder of the user's own motion files used as the corpus: retargeted, resampled, contacts labelled."""

from __future__ import annotations

import numpy as np
import pytest

from warp_boxloco.motion.bvh import write_bvh
from warp_boxloco.motion.corpus import CorpusError, load_corpus
from warp_boxloco.motion.metrics import height_contacts
from warp_boxloco.motion.skeleton import humanoid_skeleton
from warp_boxloco.motion.synth import synthesize_clip


def test_plain_folder_of_bvh_and_qpos_files_loads_as_walking_clips(tmp_path):
    """A 60 fps BVH of the humanoid and a 30 fps qpos .npy come back as 30 fps humanoid clips whose poses
    are the source's, with height-based contact labels; a carry selection is empty."""
    src = synthesize_clip(4.0, 21)  # 30 fps, with contact labels
    fast = src.resample(60.0)
    fast.contacts = None
    write_bvh(fast, tmp_path / "a_walk.bvh")
    np.save(tmp_path / "b_walk.npy", src.to_qpos())
    (tmp_path / "notes.md").write_text("not motion")  # other files are ignored
    clips = load_corpus(tmp_path)
    assert [c.name for c in clips] == ["a_walk", "b_walk"]
    for c in clips:
        assert c.fps == 30.0 and c.skeleton.joint_names == humanoid_skeleton().joint_names
        assert c.contacts.shape == (c.num_frames, 2) and c.contact_names == ["lankle", "rankle"]
        np.testing.assert_array_equal(c.contacts, height_contacts(c))
    n = min(clips[0].num_frames, src.num_frames)
    np.testing.assert_allclose(clips[0].to_qpos()[:n, :3], src.to_qpos()[:n, :3], atol=1e-4)
    np.testing.assert_allclose(clips[1].to_qpos(), src.to_qpos(), atol=1e-6)
    assert load_corpus(tmp_path, box_width=0.4) == [] and len(load_corpus(tmp_path, box_width="all")) == 2


def test_bad_files_in_a_plain_folder_name_the_file(tmp_path):
    """A broken BVH is an error naming the file and line; a missing folder is named too."""
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(CorpusError, match=r"broken\.bvh: line \d+: unexpected end of file"):
        load_corpus(tmp_path)
    with pytest.raises(CorpusError, match=r"empty/index\.json: no corpus folder here"):
        load_corpus(tmp_path / "empty")


def test_one_motion_file_is_a_corpus_of_one_clip(tmp_path):
    """`--corpus walk.bvh` takes the file alone (the same clip as from its folder); a file of another kind is
    an error naming it, not a missing index.json inside it."""
    src = synthesize_clip(3.0, 5)
    write_bvh(src, tmp_path / "walk.bvh")
    np.save(tmp_path / "other.npy", src.to_qpos())
    (one,) = load_corpus(tmp_path / "walk.bvh")
    from_folder = {c.name: c for c in load_corpus(tmp_path)}["walk"]
    assert one.name == "walk" and one.num_frames == from_folder.num_frames
    np.testing.assert_array_equal(one.to_qpos(), from_folder.to_qpos())
    (tmp_path / "notes.md").write_text("not motion")
    with pytest.raises(CorpusError, match=r"notes\.md: not a corpus folder or a motion file"):
        load_corpus(tmp_path / "notes.md")
