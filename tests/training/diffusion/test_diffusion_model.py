"""Denoiser and DDPM/DDIM schedule: shapes, FiLM conditioning, exact sampler algebra, overfitting one clip."""

from __future__ import annotations

import math

import numpy as np
import torch

from training.diffusion.data import WindowSampler
from training.diffusion.longform import MotionGenerator
from training.diffusion.model import DiffusionConfig, MotionDenoiser
from training.diffusion.representation import decode_window
from training.diffusion.schedule import CosineSchedule, ddim_sample, ddim_timesteps, guided
from training.diffusion.train import TrainConfig, train

TINY = DiffusionConfig(n_joints=19, d_model=32, n_layer=2, n_head=2)


def test_denoiser_shapes_and_film():
    """Output matches the input shape; with FiLM at its zero init the condition has no effect, once trained it does."""
    torch.manual_seed(0)
    model = MotionDenoiser(TINY).eval()
    z, t, c = torch.randn(5, 30, TINY.layout.dim), torch.randint(0, 1000, (5,)), torch.randn(5, 18)
    out = model(z, t, c)
    assert out.shape == (5, 30, 9 + 9 + 6 * 19)
    torch.testing.assert_close(model(z, t, torch.randn(5, 18)), out)  # zero-init FiLM = identity
    with torch.no_grad():
        for blk in model.blocks:
            blk.film1.proj.weight.normal_(0, 0.1)
    assert not torch.allclose(model(z, t, torch.randn(5, 18)), model(z, t, c))
    drop = torch.tensor([True, False, True, False, False])
    out_d = model(z, t, c, drop)
    torch.testing.assert_close(out_d[~drop], model(z, t, c)[~drop])  # only dropped rows change
    assert MotionDenoiser(TINY.__class__(bidirectional=False, d_model=32, n_layer=1, n_head=2))(
        torch.randn(2, 30, 9 + 6 * 19), t[:2], c[:2]).shape == (2, 30, 9 + 6 * 19)


def test_cosine_schedule_matches_formula():
    """abar_t = f(t+1)/f(0) with f(t) = cos^2(((t/T)+s)/(1+s) pi/2), monotone from ~1 to ~0."""
    s = CosineSchedule(1000)
    f = lambda t: math.cos(((t / 1000) + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    for t in (0, 10, 500, 900):
        assert abs(float(s.alpha_bar[t]) - f(t + 1) / f(0)) < 1e-5
    ab = s.alpha_bar.numpy()
    assert np.all(np.diff(ab) < 0) and ab[0] > 0.999 and ab[-1] < 1e-6
    x0, noise, t = torch.randn(4, 3), torch.randn(4, 3), torch.tensor([0, 1, 500, 999])
    z = s.q_sample(x0, t, noise)
    a = s.alpha_bar[t][:, None]
    torch.testing.assert_close(z, a.sqrt() * x0 + (1 - a).sqrt() * noise)


def test_ddim_with_exact_x0_reproduces_the_sample():
    """DDIM returns x0 whatever the step count when the network predicts x0 exactly, and it visits the planned steps."""
    sched = CosineSchedule(1000)
    x0 = torch.randn(3, 30, 8)
    seen = []

    def oracle(z: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        seen.append(int(t))
        return x0

    for steps in (1, 4, 10):
        seen.clear()
        torch.testing.assert_close(ddim_sample(oracle, sched, x0.shape, steps, torch.Generator().manual_seed(0)), x0)
        assert seen == ddim_timesteps(1000, steps) and seen[0] == 999 and len(seen) == steps
        assert steps == 1 or seen[-1] == 0


def test_guidance_combines_conditional_and_unconditional():
    """Classifier-free guidance gives x_u + w (x_c - x_u); w = 1 is the plain conditional prediction."""
    torch.manual_seed(1)
    model = MotionDenoiser(TINY).eval()
    with torch.no_grad():
        for blk in model.blocks:
            blk.film2.proj.weight.normal_(0, 0.1)
        model.null_cond.normal_()
    z, c, t = torch.randn(2, 30, TINY.layout.dim), torch.randn(2, 18), torch.tensor(300)
    xc = model(z, t.expand(2), c)
    xu = model(z, t.expand(2), c, torch.ones(2, dtype=torch.bool))
    torch.testing.assert_close(guided(model, z, t, c, 1.0), xc)
    torch.testing.assert_close(guided(model, z, t, c, 2.5), xu + 2.5 * (xc - xu), atol=1e-5, rtol=1e-5)


def test_overfit_one_clip_reproduces_it(corpus, tmp_path):
    """A tiny model trained on one 31-frame clip samples it back (10 DDIM steps): root within 2 cm, joints 5 deg."""
    clip = corpus[0].slice(200, 231)
    cfg = TrainConfig(max_steps=300, minutes=3.0, batch_size=16, d_model=64, n_layer=2, out=str(tmp_path),
                      cond_drop=0.0, mirror=False, lr=2e-3, warmup_steps=20, ema=0.9, log_every=1000)
    summary = train(cfg, [clip], "test")
    assert summary["step"] == 300
    gen = MotionGenerator.load(str(tmp_path / "diffusion.pt"))
    x, c = WindowSampler([clip], gen.layout).windows(torch.tensor([0]))
    xs = gen.sample_windows(c, steps=10, generator=torch.Generator().manual_seed(5))
    p, _, j = decode_window(gen.layout, xs, c)
    p0, _, j0 = decode_window(gen.layout, x, c)
    assert float((p - p0).norm(dim=-1).max()) < 0.02
    rel = j.transpose(-1, -2) @ j0
    ang = torch.rad2deg(torch.acos(((rel.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)))
    assert float(ang.max()) < 5.0 and float(ang.mean()) < 0.5
    swing = torch.rad2deg(torch.acos(((( j0[:, :1].transpose(-1, -2) @ j0).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2)
                                     .clamp(-1, 1)))
    assert float(swing.max()) > 20.0  # the clip really moves, so the bound above is not trivial


def test_foot_contact_loss_soles_match_numpy_fk_and_loss_is_zero_on_data(corpus):
    """Sole points from the decoded features equal numpy FK of the clip; the loss is 0 on data, positive off it."""
    from training.diffusion.losses import FootContactLoss
    from training.diffusion.representation import Layout
    from warp_boxloco.motion import quat as Q

    layout = Layout(19)
    data = WindowSampler(corpus, layout)
    norm = data.normalizer()
    loss = FootContactLoss(layout, norm, corpus[0].skeleton, "cpu")
    starts = torch.tensor([0, 333])
    x, c = data.windows(starts)
    soles = loss.sole_points(x, c)  # (2, 30, 2, 3) in the start heading frame
    clip = corpus[0]
    xpos, xquat = clip.fk()
    for b, s in enumerate(starts.tolist()):
        qz = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), -Q.yaw(clip.root_quat[s]))
        p0 = np.array([*clip.root_pos[s, :2], 0.0])
        for k, foot in enumerate(("lankle", "rankle")):
            body = clip.skeleton.index(foot) + 1
            pos, half = clip.skeleton.boxes[body]
            world = xpos[s + 1 : s + 31, body] + Q.rotate(xquat[s + 1 : s + 31, body], pos - np.array([0, 0, half[2]]))
            np.testing.assert_allclose(soles[b, :, k].numpy(), Q.rotate(qz, world - p0), atol=1e-5)
    xn, cn, contacts = norm.normalize(x), (c - norm.c_mean) / norm.c_std, data.window_contacts(starts)
    assert contacts.shape == (2, 30, 2) and contacts.any()
    assert float(loss(xn, xn, cn, contacts)) == 0.0
    assert float(loss(xn + 0.05 * torch.randn_like(xn), xn, cn, contacts)) > 0.01
