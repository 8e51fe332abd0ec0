"""The ``precision`` setting of the TD3 family (coin_sumo/precision.py): "auto" resolution from the CPU
flags, bad values refused, and the bf16 path against the fp32 path (values and gradients at stated
tolerances, fp32 master weights / Adam state / losses, the numba kernels fed float32, save/load).

Tolerances: bf16 keeps 8 significant bits (relative rounding 2^-9 ~ 0.2% per value), so a loss
over a batch agrees with fp32 to ~1e-3 relative and a whole gradient vector to a few percent in norm;
the bounds below are about 3x the errors measured at these sizes (critic losses <= 1e-4 relative,
actor losses <= 1.2e-2 (near 0: ITD3's is -0.003), gradients 0.4-3.2% in relative norm, cosine > 0.9995).
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from method_harness import feed_random_frames

from coin_sumo.coin.networks import gat_attention, masked_softmax
from coin_sumo.methods.registry import make_method
from coin_sumo.precision import PRECISIONS, bf16_capability, resolve_precision

torch.set_num_threads(1)

#: a /proc/cpuinfo with each set of bf16 flags (the rest of a real flags line around them)
CPUINFO = "processor\t: 0\nmodel name\t: Test CPU\nflags\t\t: fpu sse2 avx2 avx512f {extra} avx512vl\n\n"


@pytest.mark.parametrize("extra, engine, flags", [("amx_bf16 avx512_bf16 amx_tile", True, ["amx_bf16", "avx512_bf16"]),
                                                  ("avx512_bf16", False, ["avx512_bf16"]),
                                                  ("", False, [])])
def test_auto_is_bf16_only_with_a_matrix_engine(tmp_path, extra, engine, flags):
    """AMX-BF16 is a bf16 matrix engine ("auto" -> bf16); avx512_bf16 alone (Zen 4) is reported, not chosen."""
    info = tmp_path / "cpuinfo"
    info.write_text(CPUINFO.format(extra=extra))
    cap = bf16_capability("cpu", info)
    assert cap["matrix_engine"] is engine and cap["cpu_flags"] == flags and cap["bf16_supported"] is bool(flags)
    assert resolve_precision("auto", "cpu", info) == ("bf16" if engine else "fp32")
    for fixed in ("fp32", "bf16"):  # an explicit setting is never changed by the hardware
        assert resolve_precision(fixed, "cpu", info) == fixed
    assert bf16_capability("cpu", tmp_path / "missing")["cpu_flags"] == []


@pytest.mark.parametrize("name", ["itd3", "traco", "coin", "coin-gcn"])
def test_bad_precision_is_one_clear_error(name):
    with pytest.raises(ValueError) as err:
        make_method(name, device="cpu", precision="fp16", buffer_size=1000)
    msg = str(err.value)
    assert "\n" not in msg and "precision must be one of" in msg and all(p in msg for p in PRECISIONS)
    assert make_method(name, device="cpu", precision="bf16", buffer_size=1000).precision == "bf16"
    assert make_method(name, device="cpu", buffer_size=1000).precision == "fp32"  # the default stays fp32


def _loss_and_grads(m, batch, precision: str, which: str):
    """One loss (critic or actor) and the flattened gradients of the module it trains, in ``precision``."""
    m.precision = precision
    mod = m.critic if which == "critic" else m.actor
    mod.zero_grad(set_to_none=True)
    state = m.gen.get_state()  # the same noise and CVAE samples in both precisions
    with m.precision_context():
        loss, _ = (m.critic_loss if which == "critic" else m.actor_loss)(batch)
    m.gen.set_state(state)
    loss.backward()
    return loss.detach(), torch.cat([p.grad.flatten() for p in mod.parameters() if p.grad is not None])


@pytest.mark.parametrize("name, over", [("itd3", {}), ("traco", {}), ("coin", {"widths": "paper"}),
                                        ("coin-gcn", {"widths": "paper"}), ("coin-sage", {"widths": "paper"}),
                                        ("coin-no-vae-gat", {"widths": "paper"}), ("coin-attn-local", {"widths": "paper"})])
def test_bf16_losses_and_gradients_match_fp32(name, over):
    """Critic and actor losses and their gradients, bf16 autocast against fp32 on the same batch
    (COIN and its graph variants at the paper's widths); the losses come out float32."""
    m = make_method(name, device="cpu", seed=0, batch_size=64, learning_starts=64, warmup_transitions=0,
                    buffer_size=5000, **over)
    feed_random_frames(m, 40, n_agents=12, seed=0)
    batch = m.replay.sample(64, "cpu", others=m.sample_others, others_next_obs=m.sample_others_next_obs)
    for which in ("critic", "actor"):
        l32, g32 = _loss_and_grads(m, batch, "fp32", which)
        l16, g16 = _loss_and_grads(m, batch, "bf16", which)
        assert l16.dtype == torch.float32 and g16.dtype == torch.float32
        torch.testing.assert_close(l16, l32, rtol=3e-3 if which == "critic" else 3e-2, atol=1e-3)
        assert float((g16 - g32).norm() / g32.norm()) < 0.1, which
        assert float(F.cosine_similarity(g16, g32, dim=0)) > 0.998, which
        assert not torch.equal(g16, g32)  # the bf16 path really ran in bf16


@pytest.mark.parametrize("name", ["itd3", "traco", "coin"])
def test_input_and_output_layers_stay_fp32_under_bf16(name):
    """The layers reading raw observations, states and actions compute in float32 under bf16 autocast
    (their output rounded once to bf16), the value/action heads give float32; a hidden layer gives bf16."""
    from coin_sumo.precision import FP32Linear

    m = make_method(name, device="cpu", precision="bf16", buffer_size=1000)
    kept = m.fp32_layers()
    assert kept and all(isinstance(layer, FP32Linear) for layer in kept)
    names = {n for n, mod in list(m.actor.named_modules()) + list(m.critic.named_modules()) if mod in kept}
    assert "net.0" in names or "mu.0" in names  # the actor's input layer
    for layer in kept:  # heads: fp32 out; input layers: the fp32 product rounded once to bf16
        x = torch.randn(3, layer.in_features)
        with m.precision_context():
            y = layer(x)
        exact = torch.nn.functional.linear(x, layer.weight, layer.bias)
        head = layer.out_features <= m.act_dim
        assert y.dtype == (torch.float32 if head else torch.bfloat16)
        torch.testing.assert_close(y, exact if head else exact.bfloat16())
        assert torch.equal(layer(x), exact)  # outside autocast: a plain fp32 Linear
    hidden = next(mod for mod in m.critic.modules() if type(mod) is torch.nn.Linear)
    with m.precision_context():
        assert hidden(torch.randn(3, hidden.in_features)).dtype == torch.bfloat16


def test_gat_attention_feeds_the_kernel_float32():
    """bf16 scores (what autocast produces) are upcast at the numba kernel's boundary: the weights are
    float32, equal the kernel on the upcast scores and the eager masked softmax, and the gradient flows back."""
    g = torch.Generator().manual_seed(1)
    s32 = torch.randn(3, 5, 2, generator=g)
    s16 = s32.bfloat16().requires_grad_(True)
    allowed = torch.rand(3, 5, 5, generator=g) > 0.3
    allowed |= torch.eye(5, dtype=torch.bool)
    got = gat_attention(s16, allowed, 0.2)
    assert got.dtype == torch.float32
    ref = masked_softmax(F.leaky_relu(s16.float()[:, :, 0:1] + s16.float()[:, None, :, 1], 0.2), allowed)
    torch.testing.assert_close(got, ref)
    got.sum().backward()
    assert s16.grad is not None and s16.grad.dtype == torch.bfloat16


@pytest.mark.parametrize("name", ["itd3", "coin"])
def test_bf16_updates_keep_fp32_state_and_resume_exactly(name):
    """Master weights, gradients and Adam moments stay float32 under bf16; the checkpoint records the
    setting, and a bf16 method saved and loaded into a fresh one continues with bitwise the same updates
    and actions as the original."""
    over = {"batch_size": 32, "learning_starts": 32, "warmup_transitions": 0, "precision": "bf16", "policy_delay": 2,
            "buffer_size": 2000}
    if name == "coin":
        over.update(widths="narrow", hidden=32)
    m = make_method(name, device="cpu", seed=3, **over)
    feed_random_frames(m, 30, n_agents=6, seed=3)
    for _ in range(3):
        m.update()
    for opt in (m.actor_opt, m.critic_opt):
        for group in opt.param_groups:
            for p in group["params"]:
                assert p.dtype == torch.float32 and (p.grad is None or p.grad.dtype == torch.float32)
                st = opt.state[p]
                assert all(v.dtype == torch.float32 for k, v in st.items() if k in ("exp_avg", "exp_avg_sq"))
    state = copy.deepcopy(m.state_dict())
    assert state["config"]["precision"] == "bf16"
    twin = make_method(name, device="cpu", seed=99, **{**over, "checkpoint_replay": False})
    twin.load_state_dict(state)
    twin.replay = copy.deepcopy(m.replay)  # the same samples (the replay is not in the checkpoint by default)
    a, b = m.update(), twin.update()
    assert a == b
    obs = np.random.default_rng(0).uniform(0, 1, (4, m.obs_dim)).astype(np.float32)
    np.testing.assert_array_equal(m.act(obs, ["a", "b", "c", "d"], deterministic=True),
                                  twin.act(obs, ["a", "b", "c", "d"], deterministic=True))
