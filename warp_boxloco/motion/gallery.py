"""The rendered strips committed under `docs/motion/` (walk, turn, side step, carry, pick-up).

`python -m warp_boxloco.motion.gallery [OUT_DIR]` re-renders them from scripted commands of the
synthesizer (deterministic), so the pictures always show the current gait.
"""

from __future__ import annotations

import math
import pathlib
import sys

from .carry import carry_augment, pickup_reference
from .render import render_strip
from .synth import GaitConfig, scripted_commands, synthesize_clip


def render_gallery(out: str | pathlib.Path) -> list[pathlib.Path]:
    """Render the strips into `out`; returns the files written."""
    out = pathlib.Path(out)
    cfg = GaitConfig()
    files = []

    def clip(seconds: float, **kw: float):  # noqa: ANN202
        return synthesize_clip(seconds, 0, cfg, commands=scripted_commands(cfg, seconds, **kw))

    walk = clip(8.0, vx=1.2)
    files.append(render_strip(walk.slice(120, 156), out / "walk.png", frames=8, azim_deg=-90, elev_deg=5,
                              title="walk 1.2 m/s (seen from its left)"))
    turn = clip(8.0, vx=0.6, omega=math.radians(60))
    files.append(render_strip(turn.slice(60, 150), out / "turn.png", frames=8, azim_deg=-60, elev_deg=15,
                              title="walking turn: 0.6 m/s, 60 deg/s"))
    side = clip(8.0, vy=0.4)
    files.append(render_strip(side.slice(90, 135), out / "side_step.png", frames=8, azim_deg=0, elev_deg=5,
                              title="side step left 0.4 m/s (seen from behind)"))
    files.append(render_strip(carry_augment(walk, 0.4).slice(120, 156), out / "carry_walk.png", frames=8,
                              azim_deg=-60, elev_deg=10, title="walk and carry, box width 0.4 m"))
    files.append(render_strip(pickup_reference(0.4), out / "pickup_h40.png", frames=8, azim_deg=-70, elev_deg=10,
                              title="pick-up reference, platform 0.4 m"))
    return files


if __name__ == "__main__":
    for f in render_gallery(sys.argv[1] if len(sys.argv) > 1 else "docs/motion"):
        print(f)
