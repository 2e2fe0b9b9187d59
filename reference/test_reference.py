"""Unit tests of the reference learner's maths (no simulator needed): pytest test_reference.py"""

import math

import numpy as np
import pytest
import torch

from train import Policy, a3c_loss, discounted_returns, per_sample_norm, supcon_loss


# --- discounted returns ---------------------------------------------------------------------
def test_discounted_returns_by_hand():
    # rewards -0.01, -0.01, +10 with gamma 0.9:
    #   R_2 = 10
    #   R_1 = -0.01 + 0.9 * 10    = 8.99
    #   R_0 = -0.01 + 0.9 * 8.99  = 8.081
    got = discounted_returns([-0.01, -0.01, 10.0], 0.9)
    np.testing.assert_allclose(got, [8.081, 8.99, 10.0], rtol=0, atol=1e-12)


def test_discounted_returns_bootstrap_zero_at_timeout():
    # a timeout episode: the last reward (-0.01 - 0.1) is not followed by any value estimate
    got = discounted_returns([-0.01, -0.11], 0.99)
    np.testing.assert_allclose(got, [-0.01 + 0.99 * -0.11, -0.11], atol=1e-12)


# --- A3C loss -------------------------------------------------------------------------------
def test_a3c_loss_two_steps_by_hand():
    # step 0: logits (0,0,0)      -> pi = (1/3,1/3,1/3), action 2, log pi = -ln 3, H = ln 3
    # step 1: logits (ln 2, 0, 0) -> pi = (1/2,1/4,1/4), action 0, log pi = -ln 2, H = 1.5 ln 2
    # rewards (-0.01, 10), gamma 0.99 -> R = (9.89, 10); V = (1, 2) -> advantage (8.89, 8)
    logits = torch.tensor([[0.0, 0.0, 0.0], [math.log(2.0), 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    values = torch.tensor([1.0, 2.0], dtype=torch.float64, requires_grad=True)
    actions = torch.tensor([2, 0])
    returns = torch.from_numpy(discounted_returns([-0.01, 10.0], 0.99))
    np.testing.assert_allclose(returns.numpy(), [9.89, 10.0], atol=1e-12)
    total, pl, vl, ent = a3c_loss(logits, values, actions, returns, entropy_coef=0.01, value_coef=0.5)
    ln2, ln3 = math.log(2.0), math.log(3.0)
    exp_pl = 8.89 * ln3 + 8.0 * ln2                   # = 9.76666325 + 5.54517744 = 15.31184069
    exp_vl = 0.5 * (8.89 ** 2 + 8.0 ** 2)             # = 71.51605
    exp_ent = ln3 + 1.5 * ln2                          # = 2.13833...
    assert pl.item() == pytest.approx(exp_pl, abs=1e-10)
    assert vl.item() == pytest.approx(exp_vl, abs=1e-10)
    assert ent.item() == pytest.approx(exp_ent, abs=1e-10)
    assert total.item() == pytest.approx(exp_pl + exp_vl - 0.01 * exp_ent, abs=1e-10)
    assert total.item() == pytest.approx(86.80650736, abs=1e-6)  # 15.31184069 + 71.51605 - 0.02138333


def test_a3c_policy_term_does_not_train_the_critic():
    logits = torch.randn(4, 3, dtype=torch.float64, requires_grad=True)
    values = torch.randn(4, dtype=torch.float64, requires_grad=True)
    actions = torch.tensor([0, 1, 2, 1])
    returns = torch.randn(4, dtype=torch.float64)
    _, pl, vl, _ = a3c_loss(logits, values, actions, returns, 0.01, 0.5)
    (g,) = torch.autograd.grad(pl, values, allow_unused=True)
    assert g is None or torch.all(g == 0)
    (g,) = torch.autograd.grad(vl, values)
    # d/dV 0.5 * (R - V)^2 = -(R - V)
    torch.testing.assert_close(g, -(returns - values.detach()))


# --- SupCon ---------------------------------------------------------------------------------
def supcon_numpy(features, labels, tau):
    """Straight loops in float64, from Khosla et al. (2020), eq. 2 (L_out)."""
    z = features / np.linalg.norm(features, axis=1, keepdims=True)
    b = len(labels)
    losses = []
    for i in range(b):
        pos = [p for p in range(b) if p != i and labels[p] == labels[i]]
        if not pos:
            continue  # anchors without a positive are left out of the mean
        denom = sum(math.exp(z[i] @ z[k] / tau) for k in range(b) if k != i)
        losses.append(-sum(math.log(math.exp(z[i] @ z[p] / tau) / denom) for p in pos) / len(pos))
    return sum(losses) / len(losses)


def test_supcon_matches_numpy_reference():
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(7, 5))
    labels = np.array([0, 1, 0, 2, 1, 0, 3])  # labels 2 and 3 have one sample: anchors without positives
    expected = supcon_numpy(feats, labels, 0.5)
    got = supcon_loss(torch.from_numpy(feats), torch.from_numpy(labels), 0.5)
    assert got.item() == pytest.approx(expected, rel=1e-10)
    # the paper's temperature, on non-negative (post-ReLU) features as in the learner
    feats = np.abs(rng.normal(size=(9, 6)))
    labels = np.array([1, 1, 0, 0, 0, 2, 3, 3, 1])
    expected = supcon_numpy(feats, labels, 0.07)
    got = supcon_loss(torch.from_numpy(feats), torch.from_numpy(labels), 0.07)
    assert got.item() == pytest.approx(expected, rel=1e-9)


def test_supcon_tiny_case_by_hand():
    # three unit vectors: e1, e1, e2, labels (0, 0, 1); tau = 1.
    # anchors 0 and 1: positive each other (dot 1), negative e2 (dot 0): -log(e / (e + 1))
    # anchor 2 has no positive and is not counted.
    f = torch.tensor([[1.0, 0.0], [2.0, 0.0], [0.0, 3.0]], dtype=torch.float64)
    got = supcon_loss(f, torch.tensor([0, 0, 1]), 1.0)
    assert got.item() == pytest.approx(-math.log(math.e / (math.e + 1.0)), abs=1e-12)


def test_supcon_no_positive_is_zero_and_differentiable():
    f = torch.randn(3, 4, requires_grad=True)
    loss = supcon_loss(f, torch.tensor([0, 1, 2]), 0.07)
    assert loss.item() == 0.0
    loss.backward()
    assert f.grad is not None and torch.all(f.grad == 0)


def test_supcon_gradient_is_finite():
    f = torch.rand(80, 256, requires_grad=True)
    labels = torch.randint(0, 4, (80,))
    supcon_loss(f, labels, 0.07).backward()
    assert torch.isfinite(f.grad).all()


# --- per-sample normalisation ---------------------------------------------------------------
def test_norm_equals_batchnorm_without_running_stats_at_batch_one():
    torch.manual_seed(0)
    gn, bn = per_sample_norm(8), torch.nn.BatchNorm2d(8, track_running_stats=False)
    with torch.no_grad():
        w, b = torch.randn(8), torch.randn(8)
        gn.weight.copy_(w), gn.bias.copy_(b), bn.weight.copy_(w), bn.bias.copy_(b)
    x = torch.randn(1, 8, 6, 6)
    torch.testing.assert_close(gn(x), bn(x), atol=1e-5, rtol=1e-5)


def test_batching_does_not_change_the_network():
    torch.manual_seed(0)
    net = Policy(n_targets=4)
    x = torch.rand(5, 16, 42, 42)
    instr = torch.tensor([0, 1, 2, 3, 1])
    with torch.no_grad():
        batch_feats = net.features(x)
        batch_logits, batch_values, _ = net.step(x, instr, net.zero_state(5))
        for i in range(5):
            one = net.features(x[i : i + 1])
            torch.testing.assert_close(one[0], batch_feats[i], atol=1e-5, rtol=1e-5)
            logits, values, _ = net.step(x[i : i + 1], instr[i : i + 1], net.zero_state(1))
            torch.testing.assert_close(logits[0], batch_logits[i], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(values[0], batch_values[i], atol=1e-5, rtol=1e-5)


def test_unroll_equals_step_by_step_acting():
    # re-computing an episode as one batch of T frames + LSTM unroll == the actor's T steps
    torch.manual_seed(1)
    net = Policy(n_targets=4)
    x = torch.rand(6, 16, 42, 42)
    instr = torch.full((6,), 2, dtype=torch.int64)
    with torch.no_grad():
        logits_u, values_u = net.unroll(x, instr)
        state = net.zero_state(1)
        for t in range(6):
            logits, values, state = net.step(x[t : t + 1], instr[t : t + 1], state)
            torch.testing.assert_close(logits[0], logits_u[t], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(values[0], values_u[t], atol=1e-5, rtol=1e-5)


def test_network_shapes_and_parameter_count():
    net = Policy(n_targets=4)
    conv = sum(p.numel() for p in net.conv.parameters())
    # conv weights+biases and norm scale+shift per channel
    expected_conv = (16 * 9 * 32 + 32) + (32 * 9 * 32 + 32) + (32 * 9 * 64 + 64) + (64 * 9 * 64 + 64) \
        + 2 * (32 + 32 + 64 + 64)
    assert conv == expected_conv
    logits, values = net.unroll(torch.rand(3, 16, 42, 42), torch.zeros(3, dtype=torch.int64))
    assert logits.shape == (3, 3) and values.shape == (3,)
