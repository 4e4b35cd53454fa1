"""Foot-contact loss: the generated stance foot should move as the data's does (not slide; measured in evaluate.py).

The x0 estimate and the clean window are decoded to root trajectories and joint rotations, the foot
soles are placed by forward kinematics along the leg chains (rotation matrices, differentiable), and
the difference of their sole velocities is penalised on frames where the clip labels that foot in
contact. Matching the data's velocity rather than driving it to zero keeps heel/toe roll (the sole
centre moves a little while the foot rolls) unbiased. Computed in float32 outside autocast: bf16
positions would be too coarse for millimetre foot motion. A bidirectional model is decoded both ways
(blended and egocentric-only) and the two losses averaged, so that the network is trained alike for
both decodings and the ablation of evaluate.py compares them fairly.
"""

from __future__ import annotations

import torch

from .longform import Normalizer
from .representation import FPS, Layout, decode_window, quat_to_matrix

FEET = ("lankle", "rankle")


class FootContactLoss:
    """Mean squared sole velocity error [m^2/s^2] of feet labelled in contact, for a batch of x0 estimates."""

    def __init__(self, layout: Layout, norm: Normalizer, skeleton: object, device: torch.device | str) -> None:
        """Prepare the leg chains.

        Args:
            layout: feature layout of the model.
            norm: the feature normaliser (estimates are normalised).
            skeleton: `warp_boxloco.motion.Skeleton` of the clips (joint_parent, offsets, rest_quat, boxes).
            device: where the loss is computed.
        """
        self.layout, self.norm = layout, norm
        f32 = dict(dtype=torch.float32, device=device)
        feet = [skeleton.index(f) + 1 for f in FEET]  # body indices (root = 0)
        need: set[int] = set()
        for b in feet:
            while b > 0:  # ancestors of each foot, joint j moves body j + 1
                need.add(b)
                b = int(skeleton.joint_parent[b - 1])
        self.chain = sorted(need)  # parents come before children in MJCF order
        self.parent = {b: int(skeleton.joint_parent[b - 1]) for b in self.chain}
        self.offset = {b: torch.as_tensor(skeleton.offsets[b - 1], **f32) for b in self.chain}
        self.rest = {b: quat_to_matrix(torch.as_tensor(skeleton.rest_quat[b - 1], **f32)) for b in self.chain}
        self.feet = feet
        # sole centre: the foot box's bottom face centre in the ankle body frame
        self.sole = []
        for b in feet:
            pos, half = skeleton.boxes[b]
            self.sole.append(torch.as_tensor([pos[0], pos[1], pos[2] - half[2]], **f32))

    def sole_points(self, x: torch.Tensor, cond: torch.Tensor, bidirectional: bool | None = None) -> torch.Tensor:
        """Sole centres (B, 2N, 2, 3) in the window's start frame of un-normalised features x and conditions.

        Args:
            x: (B, 2N, D) features.
            cond: (B, 18) conditions.
            bidirectional: root decoding (None: the layout's own, blended when it has the goal-centric root).
        """
        bi = self.layout.bidirectional if bidirectional is None else bidirectional
        pos, rot, joints = decode_window(self.layout, x, cond, bi, chain=bi)  # as generation decodes
        xb, rb = {0: pos}, {0: rot}
        for b in self.chain:
            p = self.parent[b]
            xb[b] = xb[p] + (rb[p] @ self.offset[b][:, None])[..., 0]
            rb[b] = rb[p] @ self.rest[b] @ joints[:, :, b - 1]
        return torch.stack([xb[b] + (rb[b] @ s[:, None])[..., 0] for b, s in zip(self.feet, self.sole, strict=True)], 2)

    def velocity(self, x_norm: torch.Tensor, c: torch.Tensor, bidirectional: bool | None = None) -> torch.Tensor:
        """Sole velocities (B, 2N-1, 2, 3) [m/s] of normalised features and un-normalised conditions."""
        n = self.norm
        soles = self.sole_points(n.denormalize(x_norm.float()), c, bidirectional)  # (B, 2N, 2, 3)
        return (soles[:, 1:] - soles[:, :-1]) * FPS

    def __call__(
        self, pred: torch.Tensor, x0: torch.Tensor, cond: torch.Tensor, contacts: torch.Tensor,
        denom: torch.Tensor | float | None = None,
    ) -> torch.Tensor:
        """Loss of normalised x0 estimates and clean windows (B, 2N, D).

        Args:
            pred: (B, 2N, D) normalised x0 estimates.
            x0: (B, 2N, D) normalised clean windows.
            cond: (B, 18) normalised conditions.
            contacts: (B, 2N, 2) bool stance labels of frames 1..2N.
            denom: the number of stance intervals to divide by (None: this batch's, `stance_count`); a
                data-parallel rank passes the mean count over ranks, so that the averaged gradient equals
                the gradient of the whole (concatenated) batch.
        """
        modes = (True, False) if self.layout.bidirectional else (False,)
        m = (contacts[:, 1:] & contacts[:, :-1]).float()  # (B, 2N-1, 2) stance at both ends
        den = m.sum().clamp_min(1.0) if denom is None else torch.as_tensor(denom, device=m.device).clamp_min(1.0)
        total = pred.new_zeros((), dtype=torch.float32)
        with torch.autocast(pred.device.type, enabled=False):
            c = cond.float() * self.norm.c_std + self.norm.c_mean
            for bi in modes:
                with torch.no_grad():
                    v_data = self.velocity(x0, c, bi)
                dv = self.velocity(pred, c, bi) - v_data  # (B, 2N-1, 2, 3)
                total = total + (dv.pow(2).sum(-1) * m).sum() / den
        return total / len(modes)

    @staticmethod
    def stance_count(contacts: torch.Tensor) -> torch.Tensor:
        """Number of (interval, foot) pairs in stance at both ends, the loss's normaliser, of (B, 2N, 2) labels."""
        return (contacts[:, 1:] & contacts[:, :-1]).sum().float()
