"""Record deterministic rollouts of a tracking policy as a `warp_boxloco.recording.Recording`."""

from __future__ import annotations

import torch

from training.envs.walk import WalkEnv
from training.moe import ActorCritic
from training.ppo import EmpiricalNormalizer


@torch.no_grad()
def record_rollout(
    env: WalkEnv,
    policy: ActorCritic,
    normalizer: EmpiricalNormalizer,
    seconds: float,
    world: int = 0,
    start_frames: torch.Tensor | None = None,
) -> tuple[object, dict[str, float]]:
    """Run the policy mean from fresh episodes and record one world until it ends or `seconds` pass.

    Args:
        env: environment (its worlds are reset).
        policy, normalizer: the trained policy and its observation statistics.
        seconds: longest recording [s].
        world: which world to record.
        start_frames: (N,) reference start frames; default: sampled as in training.

    Returns:
        The Recording (one frame per control step, the first being the start state) and a summary:
        recorded seconds, mean reward, and whether the episode ended by a failure.
    """
    import warp_boxloco as wb
    from warp_boxloco.mjcf import load_spec
    from warp_boxloco.recording import RecordingRecorder, shapes_from_spec

    names, parents, shapes = shapes_from_spec(load_spec())
    rec = RecordingRecorder(env.cfg.policy_hz, names, parents, shapes, world=world)

    def snap(t: float) -> None:
        wb.kinematics(env.model, env.state)
        rec.begin_frame(t)
        rec.log_state(env.model, env.state)
        rec.end_frame()

    obs = env.reset(start_frames)
    snap(0.0)
    rewards, failed = [], False
    for i in range(int(round(seconds * env.cfg.policy_hz))):
        obs, reward, done, extras = env.step(policy.actor(normalizer(obs)), auto_reset=False)
        snap((i + 1) / env.cfg.policy_hz)
        rewards.append(float(reward[world]))
        if bool(done[world]):
            failed = int(extras["code"][world]) in (1, 3)
            break
    rec.close()
    return rec.recording, {
        "seconds": len(rewards) / env.cfg.policy_hz,
        "mean_reward": sum(rewards) / max(len(rewards), 1),
        "failed": failed,
    }
