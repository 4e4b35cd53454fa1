"""pyvista previews: a PNG shows the character where its pose says, movies render and read back."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyvista")
pytest.importorskip("pxr")


@pytest.fixture(scope="module")
def anim(rec, tmp_path_factory) -> str:
    """The `rec` fixture exported as an Xform animation stage."""
    from usd.animation import write_animation

    path = str(tmp_path_factory.mktemp("preview") / "anim.usd")
    write_animation(rec, path)
    return path


def test_png_shows_the_character_at_its_pose(rec, anim, tmp_path):
    """The frame differs from the background, and the character's pixels cover its projected bodies."""
    import imageio.v3 as iio

    from usd.preview import BACKGROUND, Previewer, render

    out = str(tmp_path / "p.png")
    render(anim, out, frame=10, progress=False)
    img = iio.imread(out)[..., :3].astype(float)
    bg = np.array(BACKGROUND) * 255
    assert img.std() > 10 and np.mean(np.any(np.abs(img - bg) > 30, axis=-1)) > 0.05
    # Silhouette: the pixels that change when the character's meshes are hidden.
    pv_ = Previewer(anim)
    try:
        pv_.show(10)
        full = pv_.image().astype(float)
        for actor, prim, _ in pv_.actors:
            if str(prim.GetPath()).startswith("/World/Character/"):
                actor.visibility = False
        pv_.show(10)
        empty = pv_.image().astype(float)
        proj = pv_.project(rec.body_pos[10])  # (B, 2) pixel (column, row)
    finally:
        pv_.close()
    assert np.abs(full - img).max() <= 2  # the file is the rendered frame
    mask = np.any(np.abs(full - empty) > 20, axis=-1)  # (H, W)
    assert mask.sum() > 500
    cols, rows = np.nonzero(mask.T)
    # Every body origin lies inside the silhouette's bounding box, and most of them on character pixels.
    assert cols.min() - 3 <= proj[:, 0].min() and proj[:, 0].max() <= cols.max() + 3
    assert rows.min() - 3 <= proj[:, 1].min() and proj[:, 1].max() <= rows.max() + 3
    ij = np.round(proj).astype(int)
    near = [mask[max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4].any() for c, r in ij]
    assert np.mean(near) > 0.8
    # ...and the silhouette is no bigger than the bodies' spread plus the limb thickness (~0.2 m on screen).
    span = np.ptp(proj, axis=0)
    assert np.ptp(cols) < span[0] + 120 and np.ptp(rows) < span[1] + 120


def test_movie_renders_every_frame(rec, anim, tmp_path):
    """An MP4 of the recording has one frame per time code (read back with imageio)."""
    import imageio.v3 as iio

    from usd.preview import render

    out = str(tmp_path / "m.mp4")
    info = render(anim, out, progress=False)
    frames = iio.imread(out)  # (T, H, W, 3)
    assert info["frames"] == rec.num_frames == len(frames)
    assert frames.shape[1:3] == (608, 800) and frames.std() > 10


def test_missing_file_is_a_clear_error(tmp_path):
    """Previewing a missing stage raises PreviewError naming it."""
    from usd.preview import PreviewError, render

    with pytest.raises(PreviewError, match="nope.usd"):
        render(str(tmp_path / "nope.usd"), str(tmp_path / "x.png"))


def test_pyvista_preview_recorder_renders_on_close(rec, tmp_path):
    """PyvistaPreview collects frames through the Recorder protocol and renders a PNG on close()."""
    import imageio.v3 as iio

    from usd.recorder import PyvistaPreview

    out = str(tmp_path / "r.png")
    r = PyvistaPreview(
        out, fps=rec.fps, body_names=rec.body_names, body_parent=rec.body_parent, body_shapes=rec.body_shapes
    )
    for f in range(3):
        r.begin_frame(f / rec.fps)
        r.log_poses(rec.body_pos[f], rec.body_quat[f])
        r.end_frame()
    r.close()
    assert r.info["frames"] == 1 and iio.imread(out).std() > 10
