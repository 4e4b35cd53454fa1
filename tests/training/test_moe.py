"""Layer-wise mixture of experts: blending, gates, registered experts, init."""

from __future__ import annotations

import torch

from training.moe import ActorCritic, MoEConfig, MoELayer, MoENet


def _explicit_forward(net: MoENet, x: torch.Tensor) -> torch.Tensor:
    """Reference: per sample, blend each layer's *weights* by the gate, then apply (no einsum)."""
    g = torch.softmax(net.gate_net(x), dim=-1)  # (B, E)
    outs = []
    for b in range(x.shape[0]):
        h = x[b]
        for i, layer in enumerate(net.layers):
            w = sum(g[b, e] * layer.weight[e] for e in range(layer.weight.shape[0]))  # (in, out)
            c = sum(g[b, e] * layer.bias[e] for e in range(layer.bias.shape[0]))  # (out,)
            h = h @ w + c
            if i < len(net.layers) - 1:
                h = torch.nn.functional.elu(h)
        outs.append(torch.tanh(h) if net.tanh_out else h)
    return torch.stack(outs)


def test_layer_blend_equals_weighted_sum_of_experts():
    """An MoE layer's output equals the gate-weighted sum of each expert's own affine map."""
    torch.manual_seed(0)
    layer = MoELayer(5, 7, 3, gain=1.0)
    with torch.no_grad():
        layer.bias.normal_()
    x = torch.randn(4, 7)
    g = torch.softmax(torch.randn(4, 5), dim=-1)
    want = sum(g[:, e : e + 1] * (x @ layer.weight[e] + layer.bias[e]) for e in range(5))
    torch.testing.assert_close(layer(x, g), want, rtol=1e-5, atol=1e-6)


def test_network_equals_per_sample_weight_blending():
    """The whole MoE network equals MANN-style per-sample weight blending (tanh output included)."""
    torch.manual_seed(1)
    net = MoENet(11, 4, num_experts=3, expert_hidden=(6, 5), gate_hidden=(8,), out_gain=0.5, tanh_out=True)
    with torch.no_grad():
        for layer in net.layers:
            layer.bias.normal_(std=0.3)
    x = torch.randn(6, 11)
    torch.testing.assert_close(net(x), _explicit_forward(net, x), rtol=1e-5, atol=1e-6)


def test_gates_sum_to_one_and_are_positive():
    """Gate weights are a softmax over the experts: positive, rows sum to 1."""
    torch.manual_seed(2)
    net = MoENet(9, 2, num_experts=8, expert_hidden=(4,), gate_hidden=(16, 16), out_gain=1.0, tanh_out=False)
    g = net.gate(10.0 * torch.randn(32, 9))
    assert g.shape == (32, 8)
    assert bool((g > 0).all())
    torch.testing.assert_close(g.sum(-1), torch.ones(32))


def test_state_dict_holds_all_experts_with_released_sizes():
    """state_dict() holds stacked (E, in, out) expert tensors of the released sizes for actor and critic."""
    ac = ActorCritic(30, 10, MoEConfig())
    sd = ac.state_dict()
    assert sd["actor.layers.0.weight"].shape == (8, 30, 128)
    assert sd["actor.layers.1.weight"].shape == (8, 128, 128)
    assert sd["actor.layers.2.weight"].shape == (8, 128, 10)
    assert sd["critic.layers.2.weight"].shape == (8, 128, 1)
    assert sd["actor.gate_net.4.weight"].shape == (8, 256)
    expert = 8 * (30 * 128 + 128 + 128 * 128 + 128 + 128 * 10 + 10)
    gate = 30 * 256 + 256 + 256 * 256 + 256 + 256 * 8 + 8
    n_actor = sum(v.numel() for k, v in sd.items() if k.startswith("actor."))
    assert n_actor == expert + gate
    # the experts are not tied: different initial weights
    w = sd["actor.layers.1.weight"]
    assert not torch.allclose(w[0], w[1])


def test_orthogonal_init_gains():
    """Expert weights start orthogonal with gain 1 (hidden) and 0.1 (actor tanh output)."""
    torch.manual_seed(3)
    ac = ActorCritic(40, 12, MoEConfig())
    w = ac.actor.layers[1].weight.detach()  # (8, 128, 128)
    for e in range(8):
        torch.testing.assert_close(w[e].t() @ w[e], torch.eye(128), atol=1e-4, rtol=0)
    wo = ac.actor.layers[2].weight.detach()[0]  # (128, 12): orthonormal columns times 0.1
    torch.testing.assert_close(wo.t() @ wo, 0.01 * torch.eye(12), atol=1e-5, rtol=0)


def test_log_prob_matches_torch_normal_and_mlp_option():
    """The diagonal Gaussian log density equals torch.distributions.Normal's; the MLP option runs."""
    torch.manual_seed(4)
    ac = ActorCritic(6, 3, MoEConfig(kind="mlp", mlp_hidden=(16,), learn_std=True, init_log_std=-1.0))
    mean, value = ac(torch.randn(5, 6))
    assert mean.abs().max() < 1 and value.shape == (5,)
    a = torch.randn(5, 3)
    want = torch.distributions.Normal(mean, ac.log_std.exp()).log_prob(a).sum(-1)
    torch.testing.assert_close(ac.log_prob(mean, a), want)
    assert "log_std" in dict(ac.named_parameters())
