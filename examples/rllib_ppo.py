"""RLlib's PPO with one shared policy over the env's dynamic agents (needs the [ecosystem] extra).

    pip install "torch==2.13.0" -e ".[ecosystem]"      # in a venv: ray[rllib] pins gymnasium 1.2.2
    python examples/rllib_ppo.py --iterations 3 --scenario bottleneck

Every vehicle is its own RLlib agent (ids never reused) and all map to the policy "shared". Each iteration
prints the returns of the vehicles that ended in it (RLlib's episode return exists only once a whole episode,
every vehicle up to the horizon, has ended: NaN in the first iterations of a long episode). The env runs in
the driver (num_env_runners=0) or one env per runner process (--runners N).
"""
from __future__ import annotations

import argparse
import math

from ray.rllib.callbacks.callbacks import RLlibCallback


class VehicleReturns(RLlibCallback):
    """Logs each ended vehicle's return (RLlibCoinEnv's infos["vehicle_return"]) as it ends."""

    def on_episode_step(self, *, episode, metrics_logger=None, **kwargs) -> None:
        for info in episode.get_infos(-1).values():
            if "vehicle_return" in info:
                metrics_logger.log_value("vehicle_return", float(info["vehicle_return"]), reduce="mean", window=10**6,
                                         clear_on_reduce=True)
                metrics_logger.log_value("vehicles_ended", 1, reduce="sum", clear_on_reduce=True)


def build_config(scenario: str, runners: int, env_config: dict, batch: int = 400):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from coin_sumo.wrappers.rllib import RLlibCoinEnv

    return (
        PPOConfig()
        .environment(RLlibCoinEnv, env_config={"scenario": scenario, **env_config})
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
        .env_runners(num_env_runners=runners, num_envs_per_env_runner=1, rollout_fragment_length=batch // 4)
        .training(train_batch_size_per_learner=batch, minibatch_size=batch // 4, num_epochs=2, lr=3e-4)
        .callbacks(VehicleReturns)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64])))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="bottleneck")
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--runners", type=int, default=0, help="env runner processes (0: sample in the driver)")
    p.add_argument("--horizon", type=int, default=200)
    p.add_argument("--num-agents", type=int, default=None, help="vehicles at once (default: the scenario's)")
    p.add_argument("--max-agent-steps", type=int, default=None, help="steps after which a vehicle times out")
    p.add_argument("--batch", type=int, default=400, help="env steps per training iteration")
    args = p.parse_args(argv)

    import ray

    env_config = {"horizon": args.horizon, "seed": 0}
    if args.num_agents is not None:
        env_config["num_agents"] = args.num_agents
    if args.max_agent_steps is not None:
        env_config["max_agent_steps"] = args.max_agent_steps
    ray.init(num_cpus=max(1, args.runners + 1), include_dashboard=False, log_to_driver=False)
    try:
        algo = build_config(args.scenario, args.runners, env_config, args.batch).build_algo()
        for i in range(args.iterations):
            r = algo.train()
            er, ln = r["env_runners"], r["learners"]["shared"]
            ended = int(er.get("vehicles_ended", 0))
            vret = er.get("vehicle_return", math.nan) if ended else math.nan
            print(f"iteration {i + 1}: env steps {int(r['num_env_steps_sampled_lifetime'])}, "
                  f"vehicles ended {ended}, their mean return {vret:.2f}, "
                  f"episodes {int(er.get('num_episodes_lifetime', 0))}, "
                  f"mean episode return {er.get('episode_return_mean', math.nan):.2f}, "
                  f"total loss {float(ln['total_loss']):.3f}")
        algo.stop()
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
