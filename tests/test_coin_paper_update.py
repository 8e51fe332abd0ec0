"""The paper-order reading of COIN's update (coin_sumo/coin/paper_update.py) takes the fast path's step.

Two COINs from one seed, fed the same frames: one steps with ``COIN.update()`` (fused heads, split CVAE
layers, the shared TD3 loop), the other with ``paper_update`` (readable heads, one Linear per CVAE layer,
the equations in the paper's order). Both draw the same batch and the same noise from their own replay
and generator, so the losses and every parameter after the steps (actor, critics, targets) agree to
float32 rounding.
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from method_harness import feed_random_frames  # noqa: E402

from coin_sumo.coin import COIN  # noqa: E402
from coin_sumo.coin.paper_update import paper_update  # noqa: E402

torch.set_num_threads(1)

TINY = dict(hidden=16, local_hidden=8, node_feat_dim=8, gat_dim=7, gat_mlp_hidden=6, latent_dim=4, batch_size=16,
            buffer_size=5000, warmup_transitions=0, learning_starts=16, policy_delay=2, vae_pairs=3)


def pair(seed: int, **over) -> tuple[COIN, COIN]:
    ms = []
    for _ in range(2):
        m = COIN(config=COIN.Config(**{**TINY, **over}), device="cpu", seed=seed)
        feed_random_frames(m, 30, n_agents=6, seed=seed)
        ms.append(m)
    return ms[0], ms[1]


def all_parameters(m: COIN) -> dict[str, torch.Tensor]:
    return {f"{name}.{k}": v.clone() for name in ("actor", "critic", "actor_target", "critic_target")
            for k, v in getattr(m, name).state_dict().items()}


@pytest.mark.parametrize("seed, over", [(0, {}), (1, {"others_next_actions": "stored", "graph_radius": 25.0}),
                                        (2, {"obs_norm": True, "baseline": False})])
def test_paper_update_equals_the_fast_update(seed, over):
    fast, paper = pair(seed, **over)
    before = all_parameters(fast)
    for step in range(2):  # step 0: the critic alone; step 1 (policy_delay 2): critic, actor and targets
        got, want = paper_update(paper), fast.update()
        keys = [k for k in ("critic_loss", "critic_loss_local", "critic_loss_global", "baseline_loss", "vae_recon",
                            "vae_kl", "q_local", "q_global", "v_baseline") + (("actor_loss", "advantage_global")
                                                                              if step == 1 else ())]
        for k in keys:
            assert got[k] == pytest.approx(want[k], rel=1e-4, abs=1e-5), (step, k)
    assert paper.n_updates == fast.n_updates == 2
    p_fast, p_paper = all_parameters(fast), all_parameters(paper)
    for k, v in p_fast.items():
        torch.testing.assert_close(p_paper[k], v, rtol=1e-4, atol=2e-6, msg=k)
    moved = [k for k, v in p_fast.items() if not torch.equal(v, before[k])]  # every network took its step
    assert {k.split(".")[0] for k in moved} == {"actor", "critic", "actor_target", "critic_target"}


def test_paper_update_refuses_what_it_does_not_write_out():
    m = COIN(config=COIN.Config(**{**TINY, "local": "attn"}), device="cpu", seed=0)
    with pytest.raises(ValueError, match="local='cvae'"):
        paper_update(m)
