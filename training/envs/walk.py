"""Walk-only tracking environment on the batched Warp simulator (paper section 4.2, walk policy).

Every world tracks a reference clip of the motion corpus. Per control step (30 Hz by default, 4
physics substeps at 120 Hz):

1. action a in [-1, 1]^nact (nact = nv - 6) is low-pass filtered, ``f <- 0.3 f + 0.7 a``, scaled by
   the per-dof residual-torque limits of the MJCF (hip 375, knee 225, ankle 100, spine 150,
   arms 100 N m) and written to ``control.tau_residual``; ``control.pd_target`` holds the reference
   pose of the next frame, so the simulator applies stable PD toward it plus the residual;
2. the simulator steps; Warp kernels compute reward terms and done codes (kernels/reward.py) and
   accumulate the episode returns, the logged statistics and the sampler counts (kernels/episode.py);
3. finished worlds restart on the device at frames drawn ∝ 1 / count, where count accumulates the
   episode lengths started at each frame (the released adaptive reference-state initialisation);
4. Warp kernels build the next reference frame and the observation (kernels/observation.py).

One control step is a fixed sequence of Warp launches on fixed arrays (`_step_launches`; the only
torch op is the copy of the actions into the env's input buffer), so on CUDA it runs as ONE captured
graph. Observations, rewards and done codes live in Warp arrays that torch reads through views
created once (`wp.to_torch`), so nothing goes through the host in the loop. Only `warp_boxloco`'s
public simulator API is used (`load_model`, `state`, `control`, `step`, `kinematics`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import warp as wp

from kernels.episode import NSTAT, action_filter, episode_stats, rng_init, sample_starts
from kernels.observation import observation_lookahead, observation_walk, observation_walk_after_reset, reference_frames
from kernels.reset import reset_worlds
from kernels.reward import reward_walk
from training.envs.reference import ReferenceLibrary, Topology


@dataclasses.dataclass(frozen=True)
class WalkEnvConfig:
    """Task settings of the walk-only tracking environment."""

    policy_hz: float = 30.0
    """Control rate [Hz]; the physics rate comes from the MJCF timestep (120 Hz), substeps = ratio."""
    episode_seconds: float = 10.0
    """Longest episode [s]; clips also end an episode (as a time limit, bootstrapped)."""
    gain_scale: float = 2.0
    """Factor on the MJCF's PD gains kp and kd (kd / kp unchanged), set per world on the model. The MJCF
    carries the paper's gains, tuned for its 43.5 kg character; ours weighs 65.9 kg (ratio 1.5). Measured
    with zero residual from the same 32 start frames: x1 sags 4 cm in 0.2 s and tracks r_joint 0.69 after
    10 steps, x2 tracks 0.89 and stands ~10 % longer (x3 0.92, x5 0.95)."""
    action_filter: float = 0.3
    """Weight of the previous residual in the filter f <- c f + (1 - c) a (paper: 0.3)."""
    k_joint: float = 3.0
    """Joint-tracking reward sharpness (paper: 3)."""
    k_trans: float = 1.0
    """Root-translation reward sharpness (paper: 1)."""
    k_orient: float = 2.0
    """Root-orientation reward sharpness (paper: 2)."""
    w_smooth: float = 1.0
    """Weight of r_smooth added to the multiplicative tracking reward (paper: 1)."""
    max_root_err: float = 0.6
    """Terminate when the root is this far from the reference [m]."""
    min_root_cos: float = 0.94
    """Terminate when cos(half the root orientation error) drops below this (0.94: ~40 deg)."""
    min_root_height: float = 0.45
    """Terminate when the root falls below this height [m] (a fall)."""
    max_joint_err: float = 3.0
    """Terminate when the summed joint error sum sin^2(angle/2) exceeds this."""
    qvel_max: float = 200.0
    """A |qvel| entry above this counts as a diverged (non-finite) world."""
    adaptive_sampling: bool = True
    """Start frames ∝ 1/count (released); False: uniform over the training frames."""
    solver_iterations: int = 10
    """Most PGS sweeps per physics step (`warp_boxloco.SimOptions.solver_iterations`). The simulator's 30 with
    its 1e-5 m/s stop suit resting contact that must not creep; walking feet converge slowly: with the shipped
    policy (32 worlds, 4 s, session 9) the 1e-5 stop took 18.5 sweeps on average and a third of the humanoid's
    row groups ran all 30, and on a GPU a warp of worlds runs as long as its slowest. At 10 sweeps and 1e-4 m/s
    the same rollouts score the same reward terms (0.9734 vs 0.9736 per step)."""
    solver_tolerance: float = 1.0e-4
    """PGS stop [m/s] (`warp_boxloco.SimOptions.solver_tolerance`)."""
    lookahead_points: int = 0
    """Reference root positions and headings beyond the next control step's frame in the observation, 4 slots
    each (`kernels.observation.observation_lookahead`); 0: the next frame alone, as the released code. The
    next frame is 1/60 s ahead at 60 Hz: a policy that sees only it starts walking after the reference does."""
    lookahead_spacing: float = 0.5
    """Time between those points [s] (the first lies this far beyond the next frame)."""

    def __post_init__(self) -> None:
        if self.policy_hz <= 0 or self.episode_seconds <= 0:
            raise ValueError("WalkEnvConfig: policy_hz and episode_seconds must be positive")
        if self.gain_scale <= 0:
            raise ValueError(f"WalkEnvConfig.gain_scale must be positive, got {self.gain_scale}")
        if not 0.0 <= self.action_filter < 1.0:
            raise ValueError(f"WalkEnvConfig.action_filter must be in [0, 1), got {self.action_filter}")
        if self.lookahead_points < 0 or (self.lookahead_points and self.lookahead_spacing <= 0):
            raise ValueError("WalkEnvConfig: lookahead_points must be >= 0 and lookahead_spacing positive, got "
                             f"{self.lookahead_points} and {self.lookahead_spacing}")
        if self.solver_iterations < 1 or self.solver_tolerance < 0:
            raise ValueError("WalkEnvConfig: solver_iterations must be >= 1 and solver_tolerance >= 0, got "
                             f"{self.solver_iterations} and {self.solver_tolerance}")


def _wp(a: np.ndarray, dtype: type, device: str) -> wp.array:
    return wp.array(np.ascontiguousarray(a), dtype=dtype, device=device)


class WalkEnv:
    """Batched walk-tracking environment; VecEnv-like `reset` / `step` on torch tensors.

    Attributes:
        nworld, nobs, nact: batch size, observation width, action width.
        reward_range: (min, max) of one step's reward: each tracking term and r_smooth lies in [0, 1], so
            [min(0, w_smooth), 1 + max(0, w_smooth)] (bounds the values, `PPOConfig.bound_values`).
        obs: (nworld, nobs) torch view of the observation array (updated in place by `step`).
    """

    def __init__(
        self,
        cfg: WalkEnvConfig,
        library: ReferenceLibrary,
        nworld: int,
        device: str = "cpu",
        seed: int = 0,
        model_path: str | None = None,
        train: bool = True,
    ) -> None:
        import warp_boxloco as wb
        from warp_boxloco.mjcf import load_spec

        self.cfg, self.library, self.nworld, self.device = cfg, library, nworld, device
        self.wb = wb
        spec = load_spec(model_path)
        self.topo = topo = Topology.from_spec(spec)
        options = wb.SimOptions(solver_iterations=cfg.solver_iterations, solver_tolerance=cfg.solver_tolerance)
        self.model = wb.load_model(model_path, nworld=nworld, device=device, options=options)
        if cfg.gain_scale != 1.0:
            for name in ("dof_kp", "dof_kd"):
                self.model.set_per_world(name, np.asarray(getattr(spec, name), np.float32)[None] * cfg.gain_scale)
        self.state = self.model.state()
        self.control = self.model.control()
        ratio = 1.0 / (cfg.policy_hz * float(self.model.dt))
        self.substeps = int(round(ratio))
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-3:
            raise ValueError(
                f"policy rate {cfg.policy_hz} Hz is not a whole fraction of the physics rate "
                f"{1.0 / float(self.model.dt):.3f} Hz"
            )
        self.frames_per_step = library.fps / cfg.policy_hz
        self.max_steps = int(round(cfg.episode_seconds * cfg.policy_hz))
        nq, nv = topo.nq, topo.nv
        self.nact = nv - 6
        self.nobs_base = 23 + 2 * (nq - 7) + self.nact  # the next frame's slots; lookahead slots after them
        self.nobs = self.nobs_base + 4 * cfg.lookahead_points
        self.reward_range = (min(0.0, cfg.w_smooth), 1.0 + max(0.0, cfg.w_smooth))
        taumax = np.asarray(spec.dof_taumax[6:], np.float64)
        # dofs without a finite limit get the arm group's 100 N m (none in the shipped humanoid)
        self.tau_scale = torch.tensor(np.where(np.isfinite(taumax), taumax, 100.0), dtype=torch.float32, device=device)

        f32, i32, f64 = wp.float32, wp.int32, wp.float64
        n = nworld
        self.tau_scale_wp = wp.from_torch(self.tau_scale)
        self.ref_qpos = _wp(library.qpos, f32, device)  # (F, nq)
        self.ref_qvel = _wp(library.qvel, f32, device)  # (F, nv)
        self.frame_clip_end = _wp(library.frame_clip_end.astype(np.int32), i32, device)  # (F,)
        self.quat_qadr = _wp(topo.quat_qadr, i32, device)
        self.ball_qadr = _wp(topo.ball_qadr.astype(np.int32), i32, device)
        self.hinge_qadr = _wp(topo.hinge_qadr.astype(np.int32), i32, device)
        # the reference at the next control step is the simulator's PD target itself (no copy)
        self.ref_next = self.control.pd_target  # (n, nq)
        self.ref_next_qvel = wp.zeros((n, nv), dtype=f32, device=device)
        self.action_wp = wp.zeros((n, self.nact), dtype=f32, device=device)  # policy action, step's input
        self.obs_wp = wp.zeros((n, self.nobs), dtype=f32, device=device)
        self.final_obs_wp = wp.zeros((n, self.nobs), dtype=f32, device=device)  # before resets
        self.reward_wp = wp.zeros(n, dtype=f32, device=device)
        self.terms_wp = wp.zeros((n, 4), dtype=f32, device=device)  # r_joint, r_trans, r_orient, r_smooth
        self.done_wp = wp.zeros(n, dtype=i32, device=device)  # codes of kernels/reward.py
        self.done_mask_wp = wp.zeros(n, dtype=wp.bool, device=device)  # code != 0
        self.truncated_wp = wp.zeros(n, dtype=wp.bool, device=device)  # code == 2 (time limit)
        self.ref_time_wp = wp.zeros(n, dtype=f32, device=device)  # frame position in the stacked table
        self.clip_end_wp = wp.zeros(n, dtype=i32, device=device)
        self.ep_step_wp = wp.zeros(n, dtype=i32, device=device)
        self.ep_start_wp = wp.zeros(n, dtype=i32, device=device)
        self.start_wp = wp.zeros(n, dtype=i32, device=device)
        self.act_wp = wp.zeros((n, self.nact), dtype=f32, device=device)  # filtered residual in [-1, 1]
        self.act_prev_wp = wp.zeros((n, self.nact), dtype=f32, device=device)
        self.ep_return_wp = wp.zeros(n, dtype=f64, device=device)  # reward summed this episode
        self.stats_wp = wp.zeros((n, NSTAT), dtype=f64, device=device)  # per-world sums of `stat_keys`
        self.rng_wp = wp.zeros(n, dtype=i32, device=device)  # per-world start-sampler random streams

        # zero-copy torch views, created once
        tt = wp.to_torch
        self.action = tt(self.action_wp)  # (N, nact)
        self.obs = tt(self.obs_wp)  # (N, nobs)
        self.final_obs = tt(self.final_obs_wp)  # (N, nobs)
        self.reward = tt(self.reward_wp)  # (N,)
        self.terms = tt(self.terms_wp)  # (N, 4)
        self.done = tt(self.done_wp)  # (N,) int codes
        self.done_mask = tt(self.done_mask_wp)  # (N,) bool
        self.truncated = tt(self.truncated_wp)  # (N,) bool
        self.ref_time = tt(self.ref_time_wp)
        self.ep_step = tt(self.ep_step_wp)
        self.ep_start = tt(self.ep_start_wp)
        self.start = tt(self.start_wp)
        self.act = tt(self.act_wp)
        self.act_prev = tt(self.act_prev_wp)
        self.ep_return = tt(self.ep_return_wp)  # (N,) float64
        self.stats_per_world = tt(self.stats_wp)  # (N, NSTAT) float64
        self.ref_next_t = tt(self.ref_next)
        self.tau = tt(self.control.tau_residual)  # (N, nv)
        self.pd_target = tt(self.control.pd_target)  # (N, nq)

        # adaptive start-frame sampler (its arrays are updated in place: captured graphs keep pointers)
        self.train = train
        mask = library.start_mask(min_frames=self.frames_per_step, heldout=not train)
        if not mask.any():
            raise ValueError(
                "reference library has no valid start frame for " + ("training" if train else "evaluation")
            )
        self.start_valid = torch.tensor(mask, device=device)  # (F,) bool
        self.last_valid = int(np.nonzero(mask)[0][-1])
        self.nvalid = int(mask.sum())
        self.start_weight = torch.ones(nworld, dtype=torch.float64, device=device)  # (N,) uniform / sampled
        self.counts = torch.ones(library.nframe, dtype=torch.float64, device=device)  # (F,)
        self.cdf = torch.zeros(library.nframe, dtype=torch.float64, device=device)  # (F,)
        self.start_weight_wp = wp.from_torch(self.start_weight)
        self.counts_wp = wp.from_torch(self.counts)
        self.cdf_wp = wp.from_torch(self.cdf)
        self.seed(seed)
        self.update_sampler()

        # statistics, summed on the device per world, read once per iteration
        self.stat_keys = (
            "episodes",
            "failures",
            "timeouts",
            "nonfinite",
            "reward",
            "ep_len",
            "r_joint",
            "r_trans",
            "r_orient",
            "r_smooth",
            "ep_return",
            "w_return",
            "w",
        )
        self._steps = 0
        self._graphs: dict[tuple[bool, bool], object] = {}  # (auto_reset, train) -> captured control step
        self._use_graph = wp.get_device(device).is_cuda

    # ------------------------------------------------------------------ sampling
    def seed(self, seed: int) -> None:
        """Restart the per-world random streams of the start-frame sampler from `seed`."""
        wp.launch(rng_init, dim=self.nworld, device=self.device, inputs=[int(seed) & 0x7FFFFFFF], outputs=[self.rng_wp])

    def update_sampler(self) -> None:
        """Rebuild the start-frame distribution from the episode-length counts (call once per iteration)."""
        if self.cfg.adaptive_sampling:
            w = torch.where(self.start_valid, 1.0 / self.counts, 0.0)  # (F,)
        else:
            w = self.start_valid.double()
        torch.cumsum(w, 0, out=self.cdf)  # in place: the captured step reads this buffer

    def start_probabilities(self) -> torch.Tensor:
        """Current start-frame probabilities (F,)."""
        p = torch.diff(self.cdf, prepend=self.cdf.new_zeros(1))
        return p / self.cdf[-1]

    def _sample_starts(self, force: bool = True) -> None:
        """New start frames (and importance weights) of the done worlds, or of all worlds if `force`."""
        wp.launch(
            sample_starts,
            dim=self.nworld,
            device=self.device,
            inputs=[self.cdf_wp, self.last_valid, self.nvalid, int(force), self.done_wp],
            outputs=[self.rng_wp, self.start_wp, self.start_weight_wp],
        )

    # ------------------------------------------------------------------ stages
    def _observe(self, out: wp.array | None = None) -> None:
        """Reference of the next control step (= the PD target) and the observation into `out` (default obs)."""
        wp.launch(
            reference_frames,
            dim=self.nworld,
            device=self.device,
            inputs=[
                self.ref_qpos,
                self.ref_qvel,
                self.quat_qadr,
                self.ref_time_wp,
                self.clip_end_wp,
                float(self.frames_per_step),
            ],
            outputs=[self.ref_next, self.ref_next_qvel],
        )
        wp.launch(
            observation_walk,
            dim=self.nworld,
            device=self.device,
            inputs=[
                self.ball_qadr,
                self.hinge_qadr,
                self.state.qpos,
                self.state.qvel,
                self.ref_next,
                self.ref_next_qvel,
            ],
            outputs=[self.obs_wp if out is None else out],
        )
        self._observe_lookahead(self.obs_wp if out is None else out)

    def _observe_lookahead(self, out: wp.array) -> None:
        """The lookahead slots of `out` (every world: they depend on the state and the reference time only)."""
        if not self.cfg.lookahead_points:
            return
        wp.launch(
            observation_lookahead,
            dim=self.nworld,
            device=self.device,
            inputs=[
                self.ref_qpos,
                self.ref_time_wp,
                self.clip_end_wp,
                self.state.qpos,
                float(self.frames_per_step),
                float(self.cfg.lookahead_spacing * self.library.fps),
                int(self.cfg.lookahead_points),
                int(self.nobs_base),
            ],
            outputs=[out],
        )

    def _observe_after_reset(self) -> None:
        """`_observe` after `_reset_done`, computed for the restarted worlds only (the others keep final_obs)."""
        wp.launch(
            observation_walk_after_reset,
            dim=self.nworld,
            device=self.device,
            inputs=[
                self.ball_qadr,
                self.hinge_qadr,
                self.ref_qpos,
                self.ref_qvel,
                self.quat_qadr,
                float(self.frames_per_step),
                self.done_wp,
                self.ref_time_wp,
                self.clip_end_wp,
                self.state.qpos,
                self.state.qvel,
                self.final_obs_wp,
            ],
            outputs=[self.ref_next, self.ref_next_qvel, self.obs_wp],
        )
        self._observe_lookahead(self.obs_wp)

    def _reset_done(self) -> None:
        wp.launch(
            reset_worlds,
            dim=self.nworld,
            device=self.device,
            inputs=[self.ref_qpos, self.ref_qvel, self.frame_clip_end, self.done_wp, self.start_wp],
            outputs=[
                self.state.qpos,
                self.state.qvel,
                self.state.flags,
                self.ref_time_wp,
                self.clip_end_wp,
                self.ep_step_wp,
                self.ep_start_wp,
                self.act_wp,
                self.act_prev_wp,
            ],
        )

    def _apply_action(self) -> None:
        c = self.cfg.action_filter
        wp.launch(
            action_filter,
            dim=self.nworld,
            device=self.device,
            inputs=[self.tau_scale_wp, c, 1.0 - c, float(self.frames_per_step), self.action_wp],
            outputs=[self.act_wp, self.act_prev_wp, self.ep_step_wp, self.ref_time_wp, self.control.tau_residual],
        )

    def _physics(self) -> None:
        # one call for the substeps: its later steps skip the opening health check the step before just did
        self.wb.step(self.model, self.state, self.control, nstep=self.substeps)

    def _reward(self) -> None:
        c = self.cfg
        wp.launch(
            reward_walk,
            dim=self.nworld,
            device=self.device,
            inputs=[
                self.ball_qadr,
                self.hinge_qadr,
                c.k_joint,
                c.k_trans,
                c.k_orient,
                c.w_smooth,
                c.max_root_err,
                c.min_root_cos,
                c.min_root_height,
                c.max_joint_err,
                c.qvel_max,
                self.max_steps,
                float(self.frames_per_step),
                self.state.qpos,
                self.state.qvel,
                self.state.flags,
                self.ref_next,
                self.act_wp,
                self.act_prev_wp,
                self.ep_step_wp,
                self.ref_time_wp,
                self.clip_end_wp,
            ],
            outputs=[self.reward_wp, self.terms_wp, self.done_wp],
        )

    def _episode_stats(self) -> None:
        wp.launch(
            episode_stats,
            dim=self.nworld,
            device=self.device,
            inputs=[
                int(self.train),
                self.done_wp,
                self.reward_wp,
                self.terms_wp,
                self.ep_step_wp,
                self.ep_start_wp,
                self.start_weight_wp,
            ],
            outputs=[self.done_mask_wp, self.truncated_wp, self.ep_return_wp, self.stats_wp, self.counts_wp],
        )

    def _after_physics(self, auto_reset: bool) -> None:
        """Reward, statistics, resets and observation: everything of a control step after the substeps."""
        self._reward()
        self._episode_stats()
        if auto_reset:
            self._observe(self.final_obs_wp)
            self._sample_starts(force=False)
            self._reset_done()
            self._observe_after_reset()
        else:
            self._observe()

    def _step_launches(self, auto_reset: bool) -> None:
        """One control step as Warp launches on fixed arrays (what the CUDA graph holds)."""
        self._apply_action()
        self._physics()
        self._after_physics(auto_reset)

    def _step_maybe_graph(self, auto_reset: bool) -> None:
        if self._use_graph:
            key = (auto_reset, bool(self.train))
            graph = self._graphs.get(key)
            if graph is None:
                try:
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._step_launches(auto_reset)
                    graph = self._graphs[key] = cap.graph
                except Exception:  # noqa: BLE001 - a step that cannot be captured still runs eagerly
                    self._use_graph = False
            if graph is not None:
                wp.capture_launch(graph)
                return
        self._step_launches(auto_reset)

    # ------------------------------------------------------------------ API
    def reset(self, start_frames: torch.Tensor | None = None) -> torch.Tensor:
        """Restart every world (at `start_frames` (N,) if given, else sampled); returns obs (N, nobs)."""
        self.done.fill_(1)
        if start_frames is None:
            self._sample_starts(force=True)
        else:
            self.start.copy_(start_frames.to(torch.int32))
        self._reset_done()
        self.done.zero_()
        self.done_mask.zero_()
        self.truncated.zero_()
        self.tau.zero_()
        self.ep_return.zero_()
        self._observe()
        return self.obs

    def step(
        self, actions: torch.Tensor, auto_reset: bool = True, timer: object | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Advance one control step.

        Args:
            actions: (N, nact) policy actions in [-1, 1].
            auto_reset: restart finished worlds (training); False leaves them as they ended (evaluation).
            timer: optional phase timer (``mark(name)``, training/bench.py): the step then runs uncaptured
                in three parts, marked ``env_action``, ``physics`` (the substeps; CUDA graph on GPU) and
                ``env_reward_obs_reset``.

        Returns:
            obs (N, nobs) after resets, reward (N,), done (N,) bool, and extras with ``truncated`` (N,)
            bool, ``final_obs`` (N, nobs) before resets, ``terms`` (N, 4) and ``code`` (N,) int.
            The returned tensors are views that the next call overwrites.
        """
        if actions.data_ptr() != self.action.data_ptr():
            self.action.copy_(actions)
        if timer is None:
            self._step_maybe_graph(auto_reset)
        else:
            self._apply_action()
            timer.mark("env_action")
            self._physics_maybe_graph()
            timer.mark("physics")
            self._after_physics(auto_reset)
            timer.mark("env_reward_obs_reset")
        self._steps += self.nworld
        extras = {"truncated": self.truncated, "final_obs": self.final_obs, "terms": self.terms, "code": self.done}
        return self.obs, self.reward, self.done_mask, extras

    def _physics_graph(self) -> object | None:
        """The substeps alone captured as their own CUDA graph (captured once; None where steps run eagerly)."""
        if not self._use_graph:
            return None
        graph = self._graphs.get("physics")
        if graph is None:
            with wp.ScopedCapture(device=self.device) as cap:
                self._physics()
            graph = self._graphs["physics"] = cap.graph
        return graph

    def _physics_maybe_graph(self) -> None:
        """The substeps alone, as their own CUDA graph on GPU (the benchmark's physics phase)."""
        graph = self._physics_graph()
        if graph is None:
            self._physics()
        else:
            wp.capture_launch(graph)

    def pop_stats(self) -> dict[str, float]:
        """Sums since the last call (one host sync): episodes, failures, timeouts, nonfinite, reward, ep_len and
        ep_return (summed lengths and returns of finished episodes), r_joint, r_trans, r_orient, r_smooth, steps."""
        out = dict(zip(self.stat_keys, self.stats_per_world.sum(0).tolist(), strict=True))
        out["steps"] = float(self._steps)
        self.stats_per_world.zero_()
        self._steps = 0
        return out

    # ------------------------------------------------------------------ checkpointing
    def _state_arrays(self) -> dict[str, wp.array]:
        # what the next step reads: qpos/qvel/flags, the task counters, and the simulator's contact
        # warm-start memory (previous contacts' pairs, points and impulses), without which a resumed
        # run differs at solver tolerance; contacts, qacc and controls are recomputed every step
        arrays = {"state.qpos": self.state.qpos, "state.qvel": self.state.qvel, "state.flags": self.state.flags}
        internal = getattr(self.state, "arrays", None)
        for k in sorted(n for n in dir(internal) if n.startswith("con_prev")):
            if isinstance(getattr(internal, k, None), wp.array):
                arrays[f"warm.{k}"] = getattr(internal, k)
        for k in ("ref_time_wp", "clip_end_wp", "ep_step_wp", "ep_start_wp", "act_wp"):
            arrays[k] = getattr(self, k)
        # since the fused step: the sampler's streams, and what the logged returns of running episodes need
        # (older checkpoints lack them: the streams then stay as seeded)
        for k in ("rng_wp", "start_weight_wp", "ep_return_wp"):
            arrays[k] = getattr(self, k)
        return arrays

    def state_dict(self) -> dict:
        """Everything needed to continue the same episodes: simulator state, task counters, sampler."""
        return {
            "nworld": self.nworld,
            "nframe": self.library.nframe,
            "arrays": {k: torch.from_numpy(v.numpy().copy()) for k, v in self._state_arrays().items()},
            "counts": self.counts.cpu(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()` output of an environment of the same size and reference library.

        Raises:
            ValueError: if the world count or the reference library differ.
        """
        if state["nframe"] != self.library.nframe:
            raise ValueError(
                f"checkpoint was made on a reference library of {state['nframe']} frames, "
                f"this one has {self.library.nframe} (different corpus?)"
            )
        self.counts.copy_(state["counts"].to(self.counts.device))
        self.update_sampler()
        if state["nworld"] != self.nworld:
            # a different batch size (e.g. another number of ranks) starts fresh episodes
            self.reset()
            return
        arrays = self._state_arrays()
        for k, v in state["arrays"].items():
            if k in arrays:
                arrays[k].assign(wp.array(v.numpy(), dtype=arrays[k].dtype, device=self.device))
        self._observe()
