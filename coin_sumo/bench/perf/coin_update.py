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

from coin_sumo.bench.perf.frames import BENCH_FRAMES, feed_synthetic_frames
from coin_sumo.bench.perf.td3_updates import precision_of
from coin_sumo.methods.nets import soft_update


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


def _build_coin(method: str, batch_size: int, n_agents: int, device: str, seed: int,
                config: dict[str, Any] | None) -> Any:
    """A COIN (or variant) whose replay holds enough synthetic ``n_agents``-agent frames for ``batch_size``."""
    from coin_sumo.coin.variants import VARIANTS

    cls = VARIANTS[method]
    frames = max(8, (4 * batch_size) // max(n_agents, 1) + 8)
    cfg = cls.Config(**{"batch_size": batch_size, "buffer_size": frames * n_agents + 16, "warmup_transitions": 0,
                        "learning_starts": batch_size, **(config or {})})
    m = cls(config=cfg, device=device, seed=seed)
    feed_synthetic_frames(m, frames, n_agents, seed, **BENCH_FRAMES)
    return m


def _whole_updates(m: Any, repeats: int, warmup: int) -> dict[str, float]:
    """Whole updates exactly as ``TD3Core.update`` runs them, split by whether the delayed actor step was due."""
    dev, d = m.device, m.config.policy_delay
    wall: dict[bool, list[float]] = {False: [], True: []}
    cpu: dict[bool, list[float]] = {False: [], True: []}
    for i in range(warmup * d + repeats * d):
        _sync(dev)
        t0, c0 = time.perf_counter(), time.process_time()
        m.update()
        _sync(dev)
        if i >= warmup * d:
            due = m.n_updates % d == 0
            wall[due].append((time.perf_counter() - t0) * 1e3)
            cpu[due].append((time.process_time() - c0) * 1e3)
    critic, actor = float(np.median(wall[False])), float(np.median(wall[True]))
    return {"update_ms_critic_only": critic, "update_ms_with_actor": actor,
            "update_ms_mean_over_delay_cycle": ((d - 1) * critic + actor) / d,
            "update_ms_with_actor_min": float(np.min(wall[True])),
            "update_ms_critic_only_min": float(np.min(wall[False])),
            # process CPU time (all threads): insensitive to time slices lost to other processes
            "update_cpu_ms_critic_only": float(np.median(cpu[False])),
            "update_cpu_ms_with_actor": float(np.median(cpu[True]))}


def _update_parts(m: Any, batch_size: int, repeats: int, warmup: int) -> dict[str, float]:
    """Each part of one update timed on its own, on one sampled batch."""
    dev = m.device
    sample = lambda: m.replay.sample(batch_size, dev, others=True,  # noqa: E731
                                     others_next_obs=m.sample_others_next_obs)  # as update() samples
    batch = sample()

    ctx = m.precision_context  # the forwards run in the method's precision, as in update()

    def local_fb() -> None:
        with ctx():
            y_i, _ = m.targets(batch)
            q1, q2 = (q.float() for q in m.critic.local_q(batch.obs, batch.actions))
            loss = (q1 - y_i).pow(2).mean() + (q2 - y_i).pow(2).mean()
        loss.backward()

    def central_fb() -> None:
        """The whole critic loss (the centralised network's share = this minus targets and local critics)."""
        with ctx():
            loss = m.critic_loss(batch)[0]
        loss.backward()

    def targets() -> None:
        with ctx():
            m.targets(batch)

    def actor_step() -> None:
        with ctx():
            loss, _ = m.actor_loss(batch)
        m.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        m.actor_opt.step()

    def soft() -> None:
        soft_update(m.critic_target, m.critic, m.config.tau)
        soft_update(m.actor_target, m.actor, m.config.tau)

    parts = {"sample": sample, "targets": targets, "local_critic_fwd_bwd": local_fb,
             "critic_loss_fwd_bwd": central_fb, "critic_optimizer_step": m.critic_opt.step,
             "actor_step": actor_step, "soft_target_update": soft}
    m.critic_opt.zero_grad()
    central_fb()  # gradients exist for the optimiser step
    out: dict[str, float] = {}
    for name, fn in parts.items():
        r = _time(fn, dev, repeats, warmup)
        out[f"{name}_ms"], out[f"{name}_ms_min"] = r["median"], r["min"]
        m.critic.zero_grad(set_to_none=False)
    out["central_critic_fwd_bwd_ms"] = out["critic_loss_fwd_bwd_ms"] - out["local_critic_fwd_bwd_ms"]
    return out


def coin_update_timing(batch_size: int = 256, n_agents: int = 40, threads: int | None = 2, repeats: int = 20,
                       warmup: int = 3, device: str = "cpu", method: str = "coin", seed: int = 0,
                       config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Time one whole COIN update and its parts at ``batch_size`` and ``n_agents`` agents per frame.

    :param threads: torch intra-op threads (None = leave as is); the target (docs/design.md section 9) is for 2.
    :param method: "coin" or any registered COIN variant name.
    :param config: extra config overrides for the method (``widths``, ``precision``, ...).
    :return: dict of milliseconds (``*_ms`` = median, ``*_ms_min`` = fastest run), the setting, and
        ``replay_bytes_per_transition``.
    """
    from coin_sumo.coin.coin import resolved_widths

    if threads is not None:
        torch.set_num_threads(threads)
    m = _build_coin(method, batch_size, n_agents, device, seed, config)
    out: dict[str, Any] = {"method": method, "batch_size": batch_size, "n_agents": n_agents,
                           "threads": torch.get_num_threads(), "device": str(m.device),
                           "widths": resolved_widths(m.config), "precision": precision_of(m),
                           "replay_bytes_per_transition": m.replay_bytes_per_agent_transition()}
    out.update(_whole_updates(m, repeats, warmup))
    out["load_average_1min"] = float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else float("nan")
    out.update(_update_parts(m, batch_size, repeats, warmup))
    return out


def format_timing(res: dict[str, Any]) -> str:
    """Human-readable lines for ``coin-bench perf``."""
    keys = [k for k in res if k.endswith("_ms") or (k.startswith("update_ms") and not k.endswith("_min"))]
    w = res.get("widths", {})
    head = (f"COIN update ({res['method']}, batch {res['batch_size']}, N={res['n_agents']}, "
            f"CVAE/node-MLP/GAT widths {w.get('local_hidden')}/{w.get('gat_mlp_hidden')}/{w.get('gat_dim')}, "
            f"{res['threads']} threads, {res['device']}, {res.get('precision', 'fp32')}, load average {res['load_average_1min']:.1f}); "
            f"replay {res['replay_bytes_per_transition']:.0f} B/transition; process CPU time per update: "
            f"{res['update_cpu_ms_critic_only']:.0f} ms critic-only, {res['update_cpu_ms_with_actor']:.0f} ms with actor")
    return "\n".join([head] + [f"  {k:<36s} {res[k]:8.1f} ms  (min {res.get(k + '_min', float('nan')):.1f})"
                               for k in keys])


def main(argv: list[str] | None = None) -> None:
    """``python -m coin_sumo.bench.perf.coin_update [--widths paper|narrow] [--threads 2] [--method coin] [--precision bf16]``."""
    import argparse

    p = argparse.ArgumentParser(description="time one whole COIN update at batch 256, N = 40")
    p.add_argument("--widths", default="paper", choices=["paper", "narrow"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--method", default="coin")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--precision", choices=["fp32", "bf16", "auto"], help="the method's precision (default its own)")
    args = p.parse_args(argv)
    cfg: dict[str, Any] = {"widths": args.widths, **({"precision": args.precision} if args.precision else {})}
    print(format_timing(coin_update_timing(threads=args.threads, method=args.method, repeats=args.repeats,
                                           config=cfg)))


if __name__ == "__main__":  # python -m coin_sumo.bench.perf.coin_update
    main()
