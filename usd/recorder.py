"""Recorders that write files on close(): `UsdRecorder` (USD, UsdSkel, BVH) and `PyvistaPreview` (a movie).

Both follow the Recorder protocol of `warp_boxloco.recording` (begin_frame, log_state, end_frame, close).
"""

from __future__ import annotations

import os
import tempfile

from warp_boxloco.recording import RecordingRecorder


class UsdRecorder(RecordingRecorder):
    """Collects frames and writes `path` (Xform animation) on close, plus `.skel.usd` and `.bvh` if asked.

    Args:
        path: output stage (.usd crate for long recordings, .usda for small fixtures).
        skel: also write the UsdSkel variant beside it (`<stem>.skel<ext>`).
        bvh: also write `<stem>.bvh` (Y-up centimetres).
        **kwargs: as RecordingRecorder (fps, body_names, body_parent, body_shapes, objects, statics).
    """

    def __init__(self, path: str, *, skel: bool = False, bvh: bool = False, **kwargs) -> None:  # noqa: ANN003
        super().__init__(**kwargs)
        self.path, self.skel, self.bvh = path, skel, bvh

    def close(self) -> None:
        """Write the files (each atomically)."""
        from usd.animation import write_animation_files

        write_animation_files(self.recording, self.path, skel=self.skel, bvh=self.bvh)


class PyvistaPreview(RecordingRecorder):
    """Collects frames and renders `out` (.mp4, .gif or .png) on close, through a temporary USD stage.

    Args:
        out: the preview file.
        **kwargs: as RecordingRecorder.
    """

    def __init__(self, out: str, **kwargs) -> None:  # noqa: ANN003
        super().__init__(**kwargs)
        self.out = out
        self.info: dict | None = None

    def close(self) -> None:
        """Render the preview."""
        from usd.animation import write_animation
        from usd.preview import render

        with tempfile.TemporaryDirectory() as tmp:
            anim = os.path.join(tmp, "anim.usd")
            write_animation(self.recording, anim)
            self.info = render(anim, self.out, progress=False)
