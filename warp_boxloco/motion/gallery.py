"""The rendered strips committed under `docs/motion/` (walk, turn, side step, carry, pick-up).

`python -m warp_boxloco.motion.gallery [OUT_DIR]` re-renders the matplotlib strips (stick figures, contact
labels, top view) from scripted commands of the synthesizer (deterministic), so the pictures always show
the current gait; `python -m warp_boxloco.motion render --gallery OUT_DIR` renders the same clips with
the USD package's pyvista preview (shaded bodies).
"""

from __future__ import annotations

import math
import pathlib
import sys

from .carry import carry_augment, pickup_reference
from .clip import MotionClip
from .render import render_strip
from .synth import GaitConfig, scripted_commands, synthesize_clip


def gallery_clips() -> dict[str, tuple[MotionClip, str, dict[str, float]]]:
    """name -> (clip, title, matplotlib view arguments) of every gallery picture."""
    cfg = GaitConfig()

    def clip(seconds: float, **kw: float) -> MotionClip:
        return synthesize_clip(seconds, 0, cfg, commands=scripted_commands(cfg, seconds, **kw))

    walk = clip(8.0, vx=1.2)
    turn = clip(8.0, vx=0.6, omega=math.radians(60))
    side = clip(8.0, vy=0.4)
    return {
        "walk": (walk.slice(120, 156), "walk 1.2 m/s (seen from its left)", {"azim_deg": -90, "elev_deg": 5}),
        "turn": (turn.slice(60, 150), "walking turn: 0.6 m/s, 60 deg/s", {"azim_deg": -60, "elev_deg": 15}),
        "side_step": (side.slice(90, 135), "side step left 0.4 m/s (seen from behind)", {"azim_deg": 0, "elev_deg": 5}),
        "carry_walk": (carry_augment(walk, 0.4).slice(120, 156), "walk and carry, box width 0.4 m",
                       {"azim_deg": -60, "elev_deg": 10}),
        "pickup_h40": (pickup_reference(0.4), "pick-up reference, platform 0.4 m", {"azim_deg": -70, "elev_deg": 10}),
    }


def render_gallery(out: str | pathlib.Path) -> list[pathlib.Path]:
    """Render the matplotlib strips into `out`; returns the files written."""
    out = pathlib.Path(out)
    return [render_strip(c, out / f"{name}.png", frames=8, title=title, **view)
            for name, (c, title, view) in gallery_clips().items()]


if __name__ == "__main__":
    for f in render_gallery(sys.argv[1] if len(sys.argv) > 1 else "docs/motion"):
        print(f)
