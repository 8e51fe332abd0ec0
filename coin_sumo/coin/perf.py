"""Timing of one whole COIN update (target: docs/design.md section 9, <= 100 ms at batch 256, N = 40 on the 2-core CPU).

``coin_update_timing()`` fills a COIN's joint-frame replay with synthetic frames of ``n_agents`` agents
each (plausible world-frame states; the networks' cost does not depend on the values), then times

- whole updates exactly as ``TD3Core.update`` runs them (sampling included), split into critic-only
  steps and steps where the delayed actor is due, and their mean over one policy-delay cycle;
- the parts of one update, each timed on its own: replay sampling, the targets (Eqs. 8, 11: target
  actor on o' and o'_-i, target local critics, target centralised network), the local critics' loss
  forward+backward (Eq. 7), the centralised network's loss forward+backward (Q^G_1, Q^G_2, V^b and the
  CVAE's ELBO: Eqs. 3, 9, 10), the critic optimiser step, the actor step (Eq. 12 + optimiser) and
  the soft target updates.

Medians of ``repeats`` runs after ``warmup`` runs; ``min`` shows the least-contended run (the
machine is shared, so contention inflates medians; the process CPU time and the load average are
reported beside them). Never used for timed assertions in tests.
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from coin_sumo.methods.nets import soft_update
from coin_sumo.methods.replay import frame_from_arrays


def fill_replay(method: Any, n_agents: int, n_frames: int, seed: int = 0) -> None:
    """Observe ``n_frames`` synthetic joint frames of ``n_agents`` agents each."""
    rng = np.random.default_rng(seed)
    for t in range(n_frames):
        n = n_agents
        st = np.zeros((n, 10), np.float32)
        st[:, :2] = rng.uniform(-60, 60, (n, 2))
        h = rng.uniform(-np.pi, np.pi, n)
        st[:, 2], st[:, 3] = np.cos(h), np.sin(h)
        st[:, 4:6] = rng.normal(0, 6, (n, 2))
        st[:, 6:] = rng.normal(0, 20, (n, 4))
        nst = st.copy()
        nst[:, :2] += 0.1 * st[:, 4:6]
        fr = frame_from_arrays([f"f{t}_{i}" for i in range(n)], rng.uniform(0, 1, (n, 91)), st,
                               rng.uniform(-1, 1, (n, 2)), rng.normal(0, 1, n), rng.uniform(0, 1, (n, 91)), nst,
                               terminated=rng.uniform(size=n) < 0.02)
        method.observe(fr)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time(fn: Callable[[], Any], device: torch.device, repeats: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        fn()
    _sync(device)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        walls.append(time.perf_counter() - t0)
    w = np.asarray(walls) * 1e3
    return {"median": float(np.median(w)), "min": float(w.min())}


def coin_update_timing(batch_size: int = 256, n_agents: int = 40, threads: int | None = 2, repeats: int = 20,
                       warmup: int = 3, device: str = "cpu", method: str = "coin", seed: int = 0,
                       config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Time one whole COIN update and its parts at ``batch_size`` and ``n_agents`` agents per frame.

    :param threads: torch intra-op threads (None = leave as is); the target (docs/design.md section 9) is for 2.
    :param method: "coin" or any registered COIN variant name.
    :param config: extra config overrides for the method.
    :return: dict of milliseconds (``*_ms`` = median, ``*_ms_min`` = fastest run), the setting, and
        ``replay_bytes_per_transition``.
    """
    from coin_sumo.coin.variants import VARIANTS

    if threads is not None:
        torch.set_num_threads(threads)
    cls = VARIANTS[method]
    frames = max(8, (4 * batch_size) // max(n_agents, 1) + 8)
    cfg = cls.Config(**{"batch_size": batch_size, "buffer_size": frames * n_agents + 16, "warmup_transitions": 0,
                        "learning_starts": batch_size, **(config or {})})
    m = cls(config=cfg, device=device, seed=seed)
    dev = m.device
    fill_replay(m, n_agents, frames, seed)
    from coin_sumo.coin.coin import resolved_widths

    out: dict[str, Any] = {"method": method, "batch_size": batch_size, "n_agents": n_agents,
                           "threads": torch.get_num_threads(), "device": str(dev), "widths": resolved_widths(m.config),
                           "replay_bytes_per_transition": m.replay_bytes_per_agent_transition()}

    # ---- whole updates, as TD3Core.update runs them ----
    d = m.config.policy_delay
    critic_steps, actor_steps, critic_cpu, actor_cpu = [], [], [], []
    for i in range(warmup * d + repeats * d):
        _sync(dev)
        t0, c0 = time.perf_counter(), time.process_time()
        m.update()
        _sync(dev)
        dt, dc = (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3
        if i >= warmup * d:
            due = m.n_updates % d == 0
            (actor_steps if due else critic_steps).append(dt)
            (actor_cpu if due else critic_cpu).append(dc)
    out["update_ms_critic_only"] = float(np.median(critic_steps))
    out["update_ms_with_actor"] = float(np.median(actor_steps))
    out["update_ms_mean_over_delay_cycle"] = float(((d - 1) * np.median(critic_steps) + np.median(actor_steps)) / d)
    out["update_ms_with_actor_min"] = float(np.min(actor_steps))
    out["update_ms_critic_only_min"] = float(np.min(critic_steps))
    # process CPU time (all threads): insensitive to time slices lost to other processes on a shared machine
    out["update_cpu_ms_critic_only"] = float(np.median(critic_cpu))
    out["update_cpu_ms_with_actor"] = float(np.median(actor_cpu))
    out["load_average_1min"] = float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else float("nan")

    # ---- parts ----
    sample = lambda: m.replay.sample(batch_size, dev, others=True,  # noqa: E731
                                     others_next_obs=m.sample_others_next_obs)  # as update() samples
    batch = sample()

    def local_fb() -> None:
        y_i, _ = m.targets(batch)
        q1, q2 = m.critic.local_q(batch.obs, batch.actions)
        ((q1 - y_i).pow(2).mean() + (q2 - y_i).pow(2).mean()).backward()

    def central_fb() -> None:
        """The centralised network's share of the critic loss (critic_loss minus the local critics)."""
        loss, _ = m.critic_loss(batch)
        loss.backward()

    def actor_step() -> None:
        loss, _ = m.actor_loss(batch)
        m.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        m.actor_opt.step()

    def soft() -> None:
        soft_update(m.critic_target, m.critic, m.config.tau)
        soft_update(m.actor_target, m.actor, m.config.tau)

    parts = {"sample": sample, "targets": lambda: m.targets(batch), "local_critic_fwd_bwd": local_fb,
             "critic_loss_fwd_bwd": central_fb, "critic_optimizer_step": m.critic_opt.step,
             "actor_step": actor_step, "soft_target_update": soft}
    m.critic_opt.zero_grad()
    central_fb()  # gradients exist for the optimiser step
    for name, fn in parts.items():
        r = _time(fn, dev, repeats, warmup)
        out[f"{name}_ms"], out[f"{name}_ms_min"] = r["median"], r["min"]
        m.critic.zero_grad(set_to_none=False)
    # the centralised network alone = the whole critic loss minus targets and the local critics
    out["central_critic_fwd_bwd_ms"] = out["critic_loss_fwd_bwd_ms"] - out["local_critic_fwd_bwd_ms"]
    return out


def format_timing(res: dict[str, Any]) -> str:
    """Human-readable lines for ``coin-bench perf``."""
    keys = [k for k in res if k.endswith("_ms") or (k.startswith("update_ms") and not k.endswith("_min"))]
    w = res.get("widths", {})
    head = (f"COIN update ({res['method']}, batch {res['batch_size']}, N={res['n_agents']}, "
            f"CVAE/node-MLP/GAT widths {w.get('local_hidden')}/{w.get('gat_mlp_hidden')}/{w.get('gat_dim')}, "
            f"{res['threads']} threads, {res['device']}, load average {res['load_average_1min']:.1f}); "
            f"replay {res['replay_bytes_per_transition']:.0f} B/transition; process CPU time per update: "
            f"{res['update_cpu_ms_critic_only']:.0f} ms critic-only, {res['update_cpu_ms_with_actor']:.0f} ms with actor")
    return "\n".join([head] + [f"  {k:<36s} {res[k]:8.1f} ms  (min {res.get(k + '_min', float('nan')):.1f})"
                               for k in keys])


def main(argv: list[str] | None = None) -> None:
    """``python -m coin_sumo.coin.perf [--widths paper|narrow] [--threads 2] [--method coin]``."""
    import argparse

    p = argparse.ArgumentParser(description="time one whole COIN update at batch 256, N = 40")
    p.add_argument("--widths", default="paper", choices=["paper", "narrow"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--method", default="coin")
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args(argv)
    print(format_timing(coin_update_timing(threads=args.threads, method=args.method, repeats=args.repeats,
                                           config={"widths": args.widths})))


if __name__ == "__main__":  # python -m coin_sumo.coin.perf
    main()
