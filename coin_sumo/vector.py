"""Several envs at once, each in its own process (libsumo holds one simulation per process).

    from coin_sumo.vector import SubprocVectorEnv
    vec = SubprocVectorEnv.of("bottleneck", 4, horizon=500)     # 4 worker processes
    results = vec.reset(seed=[0, 1, 2, 3])                        # [(obs, infos)] per env
    while any(vec.agents):
        steps = vec.step([{a: policy(o[a]) for a in ag} for o, ag in zip(obs_list, vec.agents)])
        ...                                                       # [(obs, rew, term, trunc, infos)] per env
    vec.close()

No auto-reset: an env whose episode ended keeps `agents == []` (pass `{}` for it, or `reset(i=...)`
it). Workers are daemon processes started with "spawn" (no libsumo state is inherited), so they die
with their parent; an error in a worker is raised in the parent with the worker's message.
"""
from __future__ import annotations

import functools
import multiprocessing as mp
import traceback
from collections.abc import Callable, Sequence
from typing import Any


def _worker(conn: Any, env_fn: Callable[[], Any]) -> None:
    env = None
    try:
        env = env_fn()
        while True:
            cmd, args = conn.recv()
            if cmd == "close":
                break
            try:
                if cmd == "reset":
                    out = env.reset(**args)
                elif cmd == "step":
                    out = env.step(args) if env.agents else ({}, {}, {}, {}, {})
                else:  # "call": a method or attribute of the env
                    name, a, kw = args
                    attr = getattr(env, name)
                    out = attr(*a, **kw) if callable(attr) else attr
                conn.send(("ok", (out, list(env.agents))))
            except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception:  # noqa: BLE001 - building the env failed
        conn.send(("error", traceback.format_exc().strip().splitlines()[-1]))
    finally:
        if env is not None:
            env.close()
        conn.close()


class SubprocVectorEnv:
    """N envs, one per worker process, stepped together; `agents[i]` are env i's agents to act for."""

    def __init__(self, env_fns: Sequence[Callable[[], Any]], context: str = "spawn"):
        ctx = mp.get_context(context)
        self._conns, self._procs = [], []
        for fn in env_fns:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, fn), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self.agents: list[list[str]] = [[] for _ in env_fns]
        self.closed = False

    @classmethod
    def of(cls, scenario: str, n: int, **make_env_kwargs: Any) -> SubprocVectorEnv:
        """n copies of make_env(scenario, **make_env_kwargs), one per process."""
        from coin_sumo import make_env

        return cls([functools.partial(make_env, scenario, **make_env_kwargs) for _ in range(n)])

    def __len__(self) -> int:
        return len(self._conns)

    def _gather(self, indices: Sequence[int]) -> list[Any]:
        outs, errors = [], []
        for i in indices:
            try:
                status, payload = self._conns[i].recv()
            except EOFError:
                status, payload = "error", "the worker process died"
            if status == "ok":
                out, self.agents[i] = payload
                outs.append(out)
            else:
                errors.append(f"env {i}: {payload}")
                outs.append(None)
        if errors:
            raise RuntimeError("; ".join(errors))
        return outs

    def reset(self, seed: int | Sequence[int | None] | None = None, options: dict | None = None,
              i: int | Sequence[int] | None = None) -> list[tuple[dict, dict]]:
        """Reset every env (or those in i); seed: one per env reset, or one int (env k gets seed + k)."""
        idx = list(range(len(self))) if i is None else ([i] if isinstance(i, int) else list(i))
        seeds = [None if seed is None else seed + k for k in range(len(idx))] if seed is None or isinstance(seed, int) \
            else list(seed)
        if len(seeds) != len(idx):
            raise ValueError(f"{len(seeds)} seeds given for {len(idx)} envs")
        for k, s in zip(idx, seeds):
            self._conns[k].send(("reset", {"seed": s, "options": options}))
        return self._gather(idx)

    def step(self, actions: Sequence[dict]) -> list[tuple[dict, dict, dict, dict, dict]]:
        """One step of every env; actions[i] is env i's action dict (ignored, may be {}, once it ended)."""
        if len(actions) != len(self):
            raise ValueError(f"{len(actions)} action dicts given for {len(self)} envs")
        for conn, act in zip(self._conns, actions):
            conn.send(("step", act))
        return self._gather(range(len(self)))

    def call(self, name: str, *args: Any, **kwargs: Any) -> list[Any]:
        """env.<name>(*args, **kwargs) in every env (or the attribute's value), e.g. call("episode_metrics")."""
        for conn in self._conns:
            conn.send(("call", (name, args, kwargs)))
        return self._gather(range(len(self)))

    def close(self) -> None:
        if self.closed:
            return
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        self.closed = True

    def __enter__(self) -> SubprocVectorEnv:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort at interpreter exit
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass
