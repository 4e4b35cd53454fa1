"""Walk-and-carry augmentation and the pick-up / put-down reference clip (paper Fig. 6, section 5.1).

* `carry_arm_pose(box_width)`: shoulder/elbow rotations that press the palms on the sides of a box held
  in front of the chest (two-link arm IK in the chest frame, elbows behind; the forearm twist at the
  ball-joint elbow turns the palms to face inwards, the wrist hinge stays at 0).
* `carry_augment(clip, box_width)`: the same motion with the arms fixed in that pose (the chest still
  moves, so the box rides with the torso), as the paper's walk-and-carry data.
* `pickup_reference(platform_height, ...)`: stand, crouch while the hands go to the box sides on the
  platform, grasp, stand up while the hands bring the box to the carry pose, hold. The crouch (pelvis
  drop, hip shift, trunk pitch) is the cheapest pose found by a grid search whose hands reach the box
  with the feet flat, every joint within range and the centre of mass over the feet. The hands follow
  IK targets in the chest frame every frame, so the box keeps its width between the palms. Labels
  "box_pos" (T, 3), "box_quat" (T, 4) give the box pose, "box_size" (T, 3) its full size (depth, width,
  height), "platform_height" (T,) and "phase" (T,) 0 stand, 1 crouch, 2 grasp, 3 lift, 4 hold;
  `put_down=True` returns the time reverse.
"""

from __future__ import annotations

import numpy as np

from . import quat as Q
from .clip import MotionClip
from .skeleton import Skeleton, fk, humanoid_skeleton

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])
_MIRROR = np.array([1.0, -1.0, 1.0, -1.0])
PALM_HALF = 0.02  # hand box half thickness: palm surface to hand centre [m]
CARRY_BOX_CENTRE = np.array([0.27, 0.0, -0.05])  # box centre in the chest frame while carrying [m]


def _arm_geometry(skel: Skeleton) -> tuple[np.ndarray, float, float, float]:
    """Left shoulder position in the chest frame (clavicle at rest), upper arm, forearm, hand-centre lengths."""
    c, s, e, w = (skel.index(n) for n in ("lclavicle", "lshoulder", "lelbow", "lwrist"))
    shoulder = skel.offsets[c] + skel.offsets[s]
    hand = np.linalg.norm(skel.boxes[w + 1][0]) if (w + 1) in skel.boxes else 0.075
    return shoulder, float(np.linalg.norm(skel.offsets[e])), float(np.linalg.norm(skel.offsets[w])), float(hand)


def left_arm_ik(skel: Skeleton, palm: np.ndarray, inward: np.ndarray, bend: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Left-arm IK in the chest frame.

    Args:
        skel: the humanoid skeleton.
        palm: (N, 3) palm-surface target points in the chest frame.
        inward: (N, 3) unit palm normals (the direction the palm pushes).
        bend: (N, 3) preferred direction of the forearm bend (e.g. forward).

    Returns:
        (shoulder quats (N, 4), elbow quats (N, 4), reach error (N,) [m]); the clavicle is at rest.
    """
    sh, l1, l2, hand = _arm_geometry(skel)
    fore = np.tile(_X, (len(palm), 1))
    normal = inward
    for _ in range(6):  # the wrist target depends on the hand's orientation: fixed-point iterations
        wrist = palm - PALM_HALF * normal - hand * fore
        d = wrist - sh
        dist = np.linalg.norm(d, axis=1)
        reach = np.clip(dist, abs(l1 - l2) + 1e-3, (l1 + l2) * (1 - 1e-6))
        cos_in = np.clip((l1 * l1 + l2 * l2 - reach * reach) / (2 * l1 * l2), -1, 1)
        th = np.pi - np.arccos(cos_in)  # elbow flexion
        a = np.stack([l2 * np.sin(th), l1 + l2 * np.cos(th), np.zeros_like(th)], axis=1)
        ah = Q.normalize(a)
        ae = np.stack([ah[:, 1], -ah[:, 0], np.zeros_like(th)], axis=1)  # in-plane, on the bend side
        u = d / np.maximum(dist, 1e-9)[:, None]
        f = Q.normalize(bend - np.sum(bend * u, axis=1, keepdims=True) * u)
        A = np.stack([ah, ae, np.cross(ah, ae)], axis=2)
        B = np.stack([u, f, np.cross(u, f)], axis=2)
        shoulder = Q.from_matrix(B @ np.transpose(A, (0, 2, 1)))
        flex = Q.from_axis_angle(_Z, -th)
        # forearm twist (the elbow is a ball joint: pronation/supination) turning the palm towards `inward`
        h0 = Q.mul(shoulder, flex)
        fore = Q.rotate(h0, _Y)
        n0 = Q.rotate(h0, -_Z)  # the palm is the hand box's -z face
        want = Q.normalize(inward - np.sum(inward * fore, axis=1, keepdims=True) * fore)
        tau = np.arctan2(np.sum(np.cross(n0, want) * fore, axis=1), np.sum(n0 * want, axis=1))
        elbow = Q.mul(flex, Q.from_axis_angle(_Y, tau))
        normal = Q.rotate(Q.mul(shoulder, elbow), -_Z)
    return shoulder, elbow, dist - reach


def arms_to_palms(skel: Skeleton, palm_l: np.ndarray, box_width: float, bend: np.ndarray | None = None
                  ) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Both arms pressing a box symmetric about the chest's x-z plane; palm_l (N, 3) is the left contact.

    Returns:
        ({joint name: quats (N, 4)} for clavicles, shoulders, elbows, wrists; reach error (N,)).
    """
    n = len(palm_l)
    bend = np.tile(_X + 0.3 * _Z, (n, 1)) if bend is None else bend
    inward = np.tile(-_Y, (n, 1))
    sl, el, err = left_arm_ik(skel, palm_l, inward, bend)
    ident = Q.identity((n,))
    pose = {"lclavicle": ident, "lshoulder": sl, "lelbow": el, "lwrist": ident,
            "rclavicle": ident, "rshoulder": sl * _MIRROR, "relbow": el * _MIRROR, "rwrist": ident}
    return pose, err


def carry_arm_pose(box_width: float, skel: Skeleton | None = None) -> dict[str, np.ndarray]:
    """Arm joint quats {name: (4,)} holding a box of `box_width` [m] at `CARRY_BOX_CENTRE` in the chest frame."""
    skel = skel or humanoid_skeleton()
    palm = CARRY_BOX_CENTRE + np.array([0.0, 0.5 * box_width, 0.0])
    pose, err = arms_to_palms(skel, palm[None], box_width)
    if err[0] > 1e-6:
        raise ValueError(f"box width {box_width} m: the hands cannot reach its sides (short by {err[0]:.3f} m)")
    return {k: v[0] for k, v in pose.items()}


def carry_augment(clip: MotionClip, box_width: float) -> MotionClip:
    """The clip with both arms in the carry pose for `box_width`; labels gain "box_width" (T,)."""
    pose = carry_arm_pose(box_width, clip.skeleton)
    out = clip.copy()
    for name, q in pose.items():
        out.joint_quat[:, clip.skeleton.index(name)] = q
    out.labels["box_width"] = np.full(clip.num_frames, box_width, dtype=np.float32)
    out.name = f"{clip.name}_carry{int(round(box_width * 100))}"
    return out


def _smooth01(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _body_pose(skel: Skeleton, dz: np.ndarray, dx: np.ndarray, phi: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Crouch poses (N,): pelvis drop dz, back shift dx [m], trunk pitch phi [rad]; feet flat at rest spots.

    Returns root_pos (N, 3), root_quat (N, 4), joint_quat (N, J, 4) with legs solved and arms at rest,
    and the legs' reach error (N,).
    """
    from .synth import _leg_ik

    n = len(dz)
    rest_p, _ = fk(skel, np.array([0.0, 0.0, skel.root_rest_height]), Q.identity(), Q.identity((skel.njoint,)))
    root_pos = np.stack([dx, np.zeros(n), skel.root_rest_height - dz], axis=1)
    root_q = Q.from_axis_angle(_Y, 0.4 * phi)
    jq = Q.identity((n, skel.njoint))
    spine = Q.from_axis_angle(_Y, 0.2 * phi)
    for name in ("lowerback", "upperback", "chest"):
        jq[:, skel.index(name)] = spine
    neck = Q.from_axis_angle(_Y, -0.25 * phi)  # keep looking at the box, not the floor
    for name in ("lowerneck", "upperneck"):
        jq[:, skel.index(name)] = neck
    err = np.zeros(n)
    for hip in ("lhip", "rhip"):
        h = skel.index(hip)
        ankle = np.tile(rest_p[h + 3], (n, 1))  # body index of the ankle = joint index + 1
        hip_w = root_pos + Q.rotate(root_q, skel.offsets[h])
        hq, kq, aq, e = _leg_ik(skel, hip, root_q, hip_w, ankle, Q.identity((n,)), np.tile(_X, (n, 1)))
        jq[:, h], jq[:, h + 1], jq[:, h + 2] = hq, kq, aq
        err = np.maximum(err, e)
    return root_pos, root_q, jq, err


def _com(skel: Skeleton, xpos: np.ndarray, xquat: np.ndarray) -> np.ndarray:
    """Centre of mass (..., 3) from FK results and the skeleton's masses."""
    c = xpos + Q.rotate(xquat, skel.coms)
    return np.sum(c * skel.masses[:, None], axis=-2) / skel.masses.sum()


def crouch_for_box(skel: Skeleton, box_centre: np.ndarray, box_width: float) -> tuple[float, float, float]:
    """Cheapest (dz, dx, phi) whose palms reach the box sides; raises ValueError if no pose can.

    Constraints: legs and arms reach (feet flat), every joint inside its range, centre of mass between
    heel and toe (2 cm margin).
    """
    from .metrics import _ball_angles_ok

    dz, dx, phi = np.meshgrid(np.linspace(0, 0.5, 26), np.linspace(-0.3, 0.05, 8), np.radians(np.linspace(0, 80, 17)),
                              indexing="ij")
    dz, dx, phi = dz.ravel(), dx.ravel(), phi.ravel()
    root_pos, root_q, jq, leg_err = _body_pose(skel, dz, dx, phi)
    xpos, xquat = fk(skel, root_pos, root_q, jq)
    chest = skel.index("chest") + 1
    # palm targets (box sides) in each candidate's chest frame
    side = box_centre + np.array([0.0, 0.5 * box_width, 0.0])
    palm = Q.rotate(Q.conj(xquat[:, chest]), side - xpos[:, chest])
    bend = Q.rotate(Q.conj(xquat[:, chest]), np.tile(_X, (len(dz), 1)))
    pose, arm_err = arms_to_palms(skel, palm, box_width, bend)
    for k, v in pose.items():
        jq[:, skel.index(k)] = v
    xpos, xquat = fk(skel, root_pos, root_q, jq)
    com = _com(skel, xpos, xquat)
    la = skel.index("lankle") + 1
    pos, half = skel.boxes[la]
    heel = xpos[:, la, 0] + pos[0] - half[0] + 0.02
    toe = xpos[:, la, 0] + pos[0] + half[0] - 0.02
    ok = (leg_err < 1e-6) & (arm_err < 1e-6) & (com[:, 0] > heel) & (com[:, 0] < toe) & _ball_angles_ok(skel, jq, 0.97)
    if not np.any(ok):
        raise ValueError(f"no crouch reaches a {box_width} m box centred at height {box_centre[2]:.2f} m")
    cost = dz**2 + 0.3 * phi**2 + 0.5 * dx**2
    i = int(np.argmin(np.where(ok, cost, np.inf)))
    return float(dz[i]), float(dx[i]), float(phi[i])


def pickup_reference(platform_height: float, box_width: float = 0.4, box_depth: float = 0.3,
                     box_height: float = 0.3, fps: float = 30.0, put_down: bool = False,
                     skel: Skeleton | None = None) -> MotionClip:
    """The crouch-and-stand pick-up (or put-down) reference for a box on a platform of `platform_height` [m].

    The character stands at the origin facing +x; the box (depth along x) lies on the platform with its
    near face 0.2 m in front of the toes. Timeline: stand 0.4 s, crouch with reaching arms 1.2 s,
    grasp 0.3 s, stand up with the box 1.2 s, hold 0.5 s.
    """
    skel = skel or humanoid_skeleton()
    la = skel.index("lankle") + 1
    pos, half = skel.boxes[la]
    rest_p, _ = fk(skel, np.array([0.0, 0.0, skel.root_rest_height]), Q.identity(), Q.identity((skel.njoint,)))
    toe = rest_p[la, 0] + pos[0] + half[0]
    box_centre = np.array([toe + 0.2 + 0.5 * box_depth, 0.0, platform_height + 0.5 * box_height])
    dz_c, dx_c, phi_c = crouch_for_box(skel, box_centre, box_width)
    seg = [0.4, 1.2, 0.3, 1.2, 0.5]
    # phase boundaries on whole frames and taken from t itself, so every comparison below is exact
    f_edges = np.round(np.cumsum([0.0, *seg]) * fps).astype(int)
    n = int(f_edges[-1]) + 1
    t = np.arange(n) / fps
    edges = t[f_edges]
    seg = np.diff(edges)
    # body interpolation weight: 0 standing, 1 crouched
    w = np.where(t < edges[1], 0.0, np.where(t < edges[2], _smooth01((t - edges[1]) / seg[1]),
                 np.where(t < edges[3], 1.0, 1.0 - _smooth01((t - edges[3]) / seg[3]))))
    root_pos, root_q, jq, _ = _body_pose(skel, w * dz_c, w * dx_c, w * phi_c)
    xpos, xquat = fk(skel, root_pos, root_q, jq)
    chest = skel.index("chest") + 1
    cq, cp = xquat[:, chest], xpos[:, chest]
    # hand targets in the chest frame: hanging -> pre-grasp (5 cm outside) -> grasp -> carry
    sh, l1, l2, hand = _arm_geometry(skel)
    hang = sh + np.array([0.02, 0.02, -(l1 + l2 + hand) * 0.93])
    i_c = int(f_edges[2])
    side = box_centre + np.array([0.0, 0.5 * box_width, 0.0])
    grasp = Q.rotate(Q.conj(cq[i_c]), side - cp[i_c])
    pre = grasp + np.array([0.0, 0.05, 0.0])
    carry = CARRY_BOX_CENTRE + np.array([0.0, 0.5 * box_width, 0.0])
    palm = np.empty((n, 3))
    u1 = _smooth01((t - edges[1]) / seg[1])[:, None]
    u2 = _smooth01((t - edges[2]) / seg[2])[:, None]
    u3 = _smooth01((t - edges[3]) / seg[3])[:, None]
    palm[:] = np.where(t[:, None] < edges[2], hang + (pre - hang) * u1,
                       np.where(t[:, None] < edges[3], pre + (grasp - pre) * u2, grasp + (carry - grasp) * u3))
    bend = Q.rotate(Q.conj(cq), np.tile(_X + 0.3 * _Z, (n, 1)))
    pose, _ = arms_to_palms(skel, palm, box_width, bend)
    for k, v in pose.items():
        jq[:, skel.index(k)] = v
    # the box: on the platform until grasped, then between the palms (following the chest)
    held = t >= edges[3]
    rel = Q.rotate(Q.conj(cq[i_c]), box_centre - cp[i_c])
    centre_rel = rel + (CARRY_BOX_CENTRE - rel) * u3
    box_pos = np.where(held[:, None], cp + Q.rotate(cq, centre_rel), box_centre)
    box_q = np.where(held[:, None], Q.mul(cq, Q.conj(cq[i_c])), Q.identity((n,)))
    phase = np.searchsorted(edges[1:-1], t, side="right").astype(np.int8)
    labels = {"box_pos": box_pos, "box_quat": box_q, "phase": phase,
              "box_size": np.tile([box_depth, box_width, box_height], (n, 1)),
              "platform_height": np.full(n, platform_height)}
    clip = MotionClip(fps=fps, root_pos=root_pos, root_quat=root_q, joint_quat=jq, skeleton=skel,
                      contacts=np.ones((n, 2), dtype=bool), contact_names=["lankle", "rankle"], labels=labels,
                      name=f"pickup_h{int(round(platform_height * 100))}_w{int(round(box_width * 100))}")
    if put_down:
        clip = clip.reversed()
        clip.name = clip.name.replace("pickup", "putdown")
    return clip
