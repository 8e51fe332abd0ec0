"""A BenchMARL task for the env (needs BenchMARL, in a venv of its own: docs/ecosystem.md "BenchMARL").

BenchMARL trains TorchRL envs; this task builds TorchRL's PettingZooWrapper over `FixedSlots`, one group
"slot", continuous actions, the slots' `state()` as the global state (MAPPO's critic and the like):

    from benchmarl.experiment import Experiment
    from coin_sumo.wrappers.benchmarl import CoinSumoTask
    task = CoinSumoTask.BOTTLENECK.get_task(config={"horizon": 200, "max_steps": 400})
    Experiment(task=task, algorithm_config=..., model_config=..., seed=0, config=...).run()

`config` takes make_env's keywords, plus `max_steps` (BenchMARL's episode cap; by default the horizon plus
max_agent_steps, an upper bound on the episode's length). Several envs of one worker (BenchMARL's
SerialEnv) share a process: the first runs on libsumo, the others over TraCI.
"""
from __future__ import annotations

import copy
from typing import Callable

from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import coin_sumo
from coin_sumo.wrappers.fixed_slots import FixedSlots


def _keep(spec: Composite, groups, key: str) -> Composite:
    """The spec with only `key` left in each group (and no global state)."""
    spec = spec.clone()
    for group in groups:
        for k in list(spec[group].keys()):
            if k != key:
                del spec[group][k]
    if "state" in spec.keys():
        del spec["state"]
    return spec


class CoinSumoClass(TaskClass):
    """One scenario of the env as a BenchMARL task (its name is the scenario's)."""

    def _env_config(self) -> tuple[str, dict]:
        config = copy.deepcopy(dict(self.config))
        config.pop("max_steps", None)
        return self.name.lower(), config

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], EnvBase]:
        scenario, config = self._env_config()
        return lambda: PettingZooWrapper(env=FixedSlots(coin_sumo.make_env(scenario, **config)), return_state=True,
                                         done_on_any=False, use_mask=False, seed=seed, device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        if "max_steps" in self.config:
            return int(self.config["max_steps"])
        cfg = env._env.env.config
        return int(cfg.horizon + cfg.max_agent_steps)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def observation_spec(self, env: EnvBase) -> Composite:
        return _keep(env.observation_spec, self.group_map(env), "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _keep(env.observation_spec, self.group_map(env), "info")

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "coin_sumo"


class CoinSumoTask(Task):
    """The env's scenarios as BenchMARL tasks: CoinSumoTask.BOTTLENECK.get_task(config={...})."""

    BOTTLENECK = None
    INTERSECTION = None
    ROUNDABOUT = None
    STRAIGHT = None

    @staticmethod
    def associated_class():
        return CoinSumoClass
