"""Training windows from a corpus of `warp_boxloco.motion.MotionClip`s, sampled on the training device.

All clip frames are concatenated once into device tensors (root position, root and joint rotation
matrices); a batch is a gather of 2N+1 consecutive frames at random valid starts followed by
`encode_windows`, so no window is ever stored and any start frame can be drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from .longform import Normalizer, WaypointLimits
from .representation import Layout, encode_windows, quat_to_matrix


class WindowDataError(ValueError):
    """The corpus cannot train this model (too short, wrong frame rate or skeleton)."""


class WindowSampler:
    """Random training windows of a clip corpus."""

    def __init__(self, clips: Sequence, layout: Layout, device: torch.device | str = "cpu", fps: float = 30.0) -> None:
        """Index the corpus.

        Args:
            clips: MotionClips (root_pos (T, 3), root_quat (T, 4), joint_quat (T, M, 4), fps).
            layout: feature layout; `layout.n_joints` must equal the clips' joint count.
            device: where batches are built.
            fps: required frame rate (the representation is defined at 30 fps).

        Raises:
            WindowDataError: a clip has the wrong joint count or frame rate, or no clip is long enough.
        """
        self.layout = layout
        self.device = torch.device(device)
        n2 = 2 * layout.n_seg
        pos, rq, jq, starts, contacts = [], [], [], [], []
        offset = 0
        for c in clips:
            name = getattr(c, "name", "") or "<unnamed>"
            if c.joint_quat.shape[1] != layout.n_joints:
                raise WindowDataError(
                    f"clip {name}: {c.joint_quat.shape[1]} joints, the model expects {layout.n_joints}")
            if abs(c.fps - fps) > 1e-6:
                raise WindowDataError(f"clip {name}: {c.fps} fps, the representation needs {fps} (resample it first)")
            t = c.root_pos.shape[0]
            if t >= n2 + 1:
                starts.append(np.arange(offset, offset + t - n2))
            names = list(getattr(c, "contact_names", []) or [])
            if c.contacts is not None and all(f in names for f in ("lankle", "rankle")):
                contacts.append(c.contacts[:, [names.index("lankle"), names.index("rankle")]])
            pos.append(c.root_pos)
            rq.append(c.root_quat)
            jq.append(c.joint_quat)
            offset += t
        if not starts:
            raise WindowDataError(f"no clip has the {n2 + 1} frames of one window")
        f32 = dict(dtype=torch.float32, device=self.device)
        self.root_pos = torch.as_tensor(np.concatenate(pos), **f32)  # (F, 3)
        self.root_rot = quat_to_matrix(torch.as_tensor(np.concatenate(rq), **f32))  # (F, 3, 3)
        self.joint_rot = quat_to_matrix(torch.as_tensor(np.concatenate(jq), **f32))  # (F, M, 3, 3)
        self.starts = torch.as_tensor(np.concatenate(starts), dtype=torch.long, device=self.device)  # (S,)
        self.n_frames = offset
        # (F, 2) foot contact labels [lankle, rankle], or None unless every clip has them
        self.contacts = (torch.as_tensor(np.concatenate(contacts), device=self.device)
                         if len(contacts) == len(pos) else None)

    def windows(self, start_idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, 2N, D) and conditions (B, 18) of the windows starting at frames `start_idx` (B,)."""
        idx = start_idx[:, None] + torch.arange(2 * self.layout.n_seg + 1, device=self.device)  # (B, 2N+1)
        return encode_windows(self.layout, self.root_pos[idx], self.root_rot[idx], self.joint_rot[idx])

    def window_contacts(self, start_idx: torch.Tensor) -> torch.Tensor | None:
        """Foot contacts (B, 2N, 2) of frames 1..2N of the windows at `start_idx`, or None without labels."""
        if self.contacts is None:
            return None
        return self.contacts[start_idx[:, None] + torch.arange(1, 2 * self.layout.n_seg + 1, device=self.device)]

    def sample_starts(self, batch: int, generator: torch.Generator | None = None,
                      shard: tuple[int, int] = (0, 1)) -> torch.Tensor:
        """Random valid window starts (B,) on the device.

        Args:
            batch: B.
            generator: random source.
            shard: (rank, world size): draw only from every world-size-th start beginning at rank (the
                rank's share of the corpus in data-parallel training); (0, 1) is the whole corpus.
        """
        rank, world = shard
        n = (self.starts.shape[0] - rank + world - 1) // world  # starts rank, rank + world, ...
        pick = torch.randint(0, n, (batch,), generator=generator).to(self.device)
        return self.starts[rank + world * pick]

    def sample(self, batch: int, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A random batch of windows: (B, 2N, D), (B, 18)."""
        return self.windows(self.sample_starts(batch, generator))

    def normalizer(self, max_windows: int = 20000, seed: int = 0, per_frame: bool = True) -> Normalizer:
        """Mean/std over (a random subset of) all windows; a 1e-2 std floor keeps constant features finite.

        Args:
            max_windows: windows sampled for the statistics.
            seed: their random choice.
            per_frame: statistics per frame of the segment, (N, D) (see `Normalizer`); False: per feature (D,).
        """
        g = torch.Generator().manual_seed(seed)
        n = min(max_windows, self.starts.shape[0])
        pick = torch.randperm(self.starts.shape[0], generator=g)[:n].to(self.device)
        xs, cs = [], []
        for chunk in pick.split(4096):
            x, c = self.windows(self.starts[chunk])
            n_stat = self.layout.n_seg if per_frame else 1  # rows of the statistics table
            xs.append(x.reshape(-1, n_stat, x.shape[-1]))
            cs.append(c)
        x, c = torch.cat(xs), torch.cat(cs)
        x_std, c_std = x.std(0, correction=0).clamp_min(1e-2), c.std(0, correction=0).clamp_min(1e-2)
        x_mean = x.mean(0)
        if not per_frame:
            x_mean, x_std = x_mean[0], x_std[0]
        return Normalizer(x_mean, x_std, c.mean(0), c_std)

    def limits(self) -> WaypointLimits:
        """Per-segment step statistics of the corpus as waypoint limits."""
        s = self.starts[:: max(1, math.ceil(self.starts.shape[0] / 50000))]
        _, c = self.windows(s)
        c = c.reshape(-1, 2, 9).cpu()  # waypoints in the start frame: positions then 6D yaw
        step1 = c[:, 0, :2]  # (S, 2) first step in F0
        yaw1 = torch.atan2(c[:, 0, 4], c[:, 0, 3])  # 6D = (col0, col1): col0 = (cos, sin, 0)
        yaw2 = torch.atan2(c[:, 1, 4], c[:, 1, 3])
        d = c[:, 1, :2] - c[:, 0, :2]  # second step in F0, rotated into F1 below
        cy, sy = torch.cos(yaw1), torch.sin(yaw1)
        step2 = torch.stack([cy * d[:, 0] + sy * d[:, 1], -sy * d[:, 0] + cy * d[:, 1]], -1)
        dyaw = torch.remainder(yaw2 - yaw1 + math.pi, 2 * math.pi) - math.pi
        steps = torch.cat([step1, step2]).numpy()
        dsteps = (step2.norm(dim=-1) - step1.norm(dim=-1)).numpy()
        return WaypointLimits.from_steps(steps, dsteps, torch.cat([yaw1, dyaw]).numpy())
