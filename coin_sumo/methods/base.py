"""The Method contract: what every learning method in coin-bench is.

A method is ONE class. It declares what it needs from the training loop (on- or off-policy,
centralised states, neighbour information), and it provides:

- ``act(obs, agent_ids, states, deterministic)``: actions for every live agent of the step. Execution is
  decentralised by default: ``states`` and ``agent_ids`` are given so a method can keep per-agent
  bookkeeping (e.g. CoPO's per-agent LCF), not to see other agents. A method whose acting policy is
  defined over its neighbours (TraCo's coordinator) declares ``acts_on_neighbours = True`` and may read
  the other agents' observations and states of the same step;
- ``observe(frame)``: one env step's :class:`JointFrame` (the loop builds it; a method never steps the env);
- ``update_due(env_steps)`` / ``update()``: the method's own update schedule;
- ``state_dict()`` / ``load_state_dict()``: plain tensors and python scalars only, so a checkpoint
  loads with ``torch.load(path, weights_only=True)``;
- optionally ``latents(frame)`` (per-pair latents for analysis, e.g. COIN's z_ij) and
  ``end_episode()`` (a hook the loop calls when an episode ends).

The loop (``coin_sumo.train.train``) and the test protocol (``coin_sumo.evaluate.evaluate``) only use
this interface. ``validate_method_class`` checks a class against it and names what is missing.
"""
from __future__ import annotations

import abc
import dataclasses
import inspect
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch

OBS_DIM = 91  #: local observation size (docs/design.md section 4.3)
STATE_DIM = 10  #: local world-frame state size (docs/design.md section 4.4)
ACT_DIM = 2  #: steering, throttle/brake in [-1, 1]


#: the report's tables a method's rows can go in (``Method.table_group``), in the report's order:
#: "table1" = a method of the paper's Table 1; "ablation" = a COIN variant of the paper's Table 2;
#: "appendix_local" / "appendix_graph" / "appendix_encoder" = a COIN variant of one of the appendix's
#: comparisons (CVAE vs attention, full vs radius graph, GAT vs GCN vs GraphSAGE), each table also
#: showing COIN itself; "extra" = anything else (plugins): rows in Table 1 after the paper's methods.
#: ``coin-bench run --all-methods`` runs the "table1" group, ``--ablations`` COIN and the four COIN-variant groups.
TABLE_GROUPS = ("table1", "ablation", "appendix_local", "appendix_graph", "appendix_encoder", "extra")
#: the groups whose methods are COIN variants compared with COIN in a table of their own
ABLATION_GROUPS = TABLE_GROUPS[1:5]


class ContractError(TypeError):
    """A class does not satisfy the Method contract (the message names what is missing)."""


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; anything else is passed to ``torch.device``."""
    if isinstance(device, torch.device):
        return device
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


@dataclass
class JointFrame:
    """One env step of every agent that acted in it, row i = agent ``ids[i]`` in every array.

    ``next_obs``/``next_states`` are the SAME agents' observations after the step (their final ones
    if they ended: ``terminated`` or ``truncated``). Agents that spawned in this step are not here;
    they enter the next frame.
    """

    ids: list[str]  #: agents that acted this step (row order of every array)
    obs: np.ndarray  #: [N, 91] float32 local observations before the step
    states: np.ndarray  #: [N, 10] float32 world-frame states before the step (SI units)
    actions: np.ndarray  #: [N, 2] float32 actions taken, in [-1, 1]
    rewards: np.ndarray  #: [N] float32 individual rewards
    global_reward: float  #: the step's global reward (mean individual reward of the agents that acted)
    terminated: np.ndarray  #: [N] bool: success / collision / off-road (no bootstrap)
    truncated: np.ndarray  #: [N] bool: per-agent step limit (bootstrap from next_obs)
    next_obs: np.ndarray  #: [N, 91] float32 observations after the step
    next_states: np.ndarray  #: [N, 10] float32 states after the step
    step: int = 0  #: env step index within the episode (0-based) at which the actions were taken
    episode: int = 0  #: episode index within the run
    outcomes: list[str | None] = field(default_factory=list)  #: per row: outcome on the last step, else None

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def dones(self) -> np.ndarray:
        """[N] bool: the agent's episode ended this step (terminated or truncated)."""
        return np.logical_or(self.terminated, self.truncated)

    def check(self) -> None:
        """Raise ValueError if the arrays do not all have one row per id (cheap; the loop calls it)."""
        n = len(self.ids)
        if len(set(self.ids)) != n:
            raise ValueError("JointFrame.ids contains duplicates")
        for name, width in (("obs", None), ("states", None), ("actions", None), ("next_obs", None),
                            ("next_states", None), ("rewards", 0), ("terminated", 0), ("truncated", 0)):
            arr = getattr(self, name)
            if arr.shape[0] != n or (width == 0 and arr.ndim != 1):
                raise ValueError(f"JointFrame.{name} has shape {arr.shape}, expected {n} rows")


class Method(abc.ABC):
    """Base class of every method (see the module docstring for the contract).

    Subclasses set the class attributes below and implement the abstract methods. The constructor
    signature is fixed: ``(obs_dim, state_dim, act_dim, config=None, device="auto", seed=0)``.
    """

    name: ClassVar[str]  #: registry name, e.g. "itd3"
    summary: ClassVar[str]  #: one line for ``coin-bench list``
    Config: ClassVar[type]  #: a dataclass; every field has a default and a one-line doc
    on_policy: ClassVar[bool] = False  #: True for PPO-style methods (rollouts, not replay)
    needs_state: ClassVar[bool] = False  #: uses the centralised world-frame states during training
    needs_neighbours: ClassVar[bool] = False  #: uses other agents in the same frame during training
    acts_on_neighbours: ClassVar[bool] = False  #: its acting policy reads other agents' obs/states (TraCo)
    # how the report shows it (the run writes these into the store's methods.json; the report reads that).
    # Read from the class itself, never inherited: a subclass registered under another name (a COIN
    # variant, a plugin built on ITD3) is another method and gets the defaults unless it sets its own.
    display_name: ClassVar[str] = ""  #: label of its rows, curves and tests in the report ("": the registry name)
    table_group: ClassVar[str] = "extra"  #: the report table its rows go in: one of TABLE_GROUPS
    table_rank: ClassVar[int] = 1000  #: its row within that table, as in the paper (default: after the paper's rows)

    def __init__(self, obs_dim: int = OBS_DIM, state_dim: int = STATE_DIM, act_dim: int = ACT_DIM,
                 config: Any = None, device: str | torch.device = "auto", seed: int = 0) -> None:
        self.obs_dim = int(obs_dim)
        self.state_dim = int(state_dim)
        self.act_dim = int(act_dim)
        self.config = config if config is not None else self.Config()
        if not isinstance(self.config, self.Config):
            raise TypeError(f"{type(self).__name__} expects config of type {self.Config.__name__}, "
                            f"got {type(config).__name__}")
        self.device = resolve_device(device)
        self.seed = int(seed)

    # ---- execution -------------------------------------------------------------------------
    @abc.abstractmethod
    def act(self, obs: np.ndarray, agent_ids: list[str], states: np.ndarray | None = None,
            deterministic: bool = False) -> np.ndarray:
        """Actions [N, act_dim] float32 in [-1, 1] for observations [N, obs_dim] (local obs only)."""

    # ---- learning --------------------------------------------------------------------------
    @abc.abstractmethod
    def observe(self, frame: JointFrame) -> None:
        """Receive one env step (store it in a replay buffer, a rollout, ...)."""

    @abc.abstractmethod
    def update_due(self, env_steps: int) -> bool:
        """Whether the loop should call ``update()`` now; ``env_steps`` = env steps so far in the run."""

    @abc.abstractmethod
    def update(self) -> dict[str, float]:
        """Run the method's update (any number of gradient steps); return scalar stats for logging."""

    def end_episode(self) -> None:  # noqa: B027 - optional hook, deliberately empty
        """Called by the loop when an episode ends (on-policy methods may close rollouts here)."""

    # ---- persistence -----------------------------------------------------------------------
    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: tensors, python scalars, lists/dicts of them (weights_only-safe)."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Inverse of ``state_dict``."""

    # ---- analysis --------------------------------------------------------------------------
    def latents(self, frame: JointFrame) -> dict[str, np.ndarray] | None:
        """Optional per-pair latents for analysis (e.g. COIN's z_ij for the t-SNE figure); None if none."""
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={getattr(self, 'name', '?')!r}, device={self.device})"


_REQUIRED_ATTRS: tuple[tuple[str, type], ...] = (
    ("name", str), ("summary", str), ("on_policy", bool), ("needs_state", bool), ("needs_neighbours", bool),
)
_REQUIRED_METHODS = ("act", "observe", "update_due", "update", "state_dict", "load_state_dict")


def validate_method_class(cls: Any) -> type[Method]:
    """Check ``cls`` against the contract; raise :class:`ContractError` with ONE line naming what is missing.

    A conforming class need not inherit from :class:`Method` (duck typing is allowed), but it must
    have every attribute and method the loop uses, a dataclass ``Config`` whose fields all have
    defaults, and the constructor signature ``(obs_dim, state_dim, act_dim, config, device, seed)``.
    """
    label = getattr(cls, "__name__", repr(cls))
    if not inspect.isclass(cls):
        raise ContractError(f"{label} is not a class")
    missing: list[str] = []
    for attr, typ in _REQUIRED_ATTRS:
        if not isinstance(getattr(cls, attr, None), typ):
            missing.append(f"class attribute '{attr}' ({typ.__name__})")
    if vars(cls).get("table_group", "extra") not in TABLE_GROUPS:
        missing.append(f"class attribute 'table_group' as one of {', '.join(TABLE_GROUPS)} "
                       f"(got {vars(cls)['table_group']!r})")
    for meth in _REQUIRED_METHODS:
        fn = getattr(cls, meth, None)
        if not callable(fn) or getattr(fn, "__isabstractmethod__", False):
            missing.append(f"method '{meth}()'")
    cfg = getattr(cls, "Config", None)
    if not (inspect.isclass(cfg) and dataclasses.is_dataclass(cfg)):
        missing.append("'Config' dataclass")
    else:
        undefaulted = [f.name for f in dataclasses.fields(cfg)
                       if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        if undefaulted:
            missing.append(f"defaults for Config fields {undefaulted}")
    try:
        params = list(inspect.signature(cls.__init__).parameters)[1:]
    except (TypeError, ValueError):
        params = []
    expected = ["obs_dim", "state_dim", "act_dim", "config", "device", "seed"]
    if params[:6] != expected and "kwargs" not in params:
        missing.append(f"constructor ({', '.join(expected)})")
    if missing:
        raise ContractError(f"{label} does not satisfy the Method contract: missing {'; '.join(missing)}")
    return cls


def method_info(cls: Any) -> dict[str, Any]:
    """What the report needs to know of a method class: its display name, table group and rank.

    Only the class's own attributes count (not a parent's: see :class:`Method`); unset or malformed
    values fall back to the defaults (the registry name, "extra", 1000), so a plugin without them is
    still shown, under its own name, after the paper's rows.
    """
    own = vars(cls) if isinstance(cls, type) else {}
    name = str(getattr(cls, "name", ""))
    display = own.get("display_name", "")
    group = own.get("table_group", "extra")
    rank = own.get("table_rank", 1000)
    return {"display_name": display if isinstance(display, str) and display else name,
            "table_group": group if group in TABLE_GROUPS else "extra",
            "table_rank": rank if isinstance(rank, int) and not isinstance(rank, bool) else 1000}


def config_docs(config_cls: type) -> dict[str, str]:
    """Field name -> its one-line doc (the ``#:`` comment after the field), for ``--help``-style listings."""
    docs: dict[str, str] = {}
    names = {f.name for f in dataclasses.fields(config_cls)}
    for klass in reversed(config_cls.__mro__):  # inherited fields first, overridden docs win
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            src = inspect.getsource(klass)
        except (OSError, TypeError):
            continue
        for line in src.splitlines():
            stripped = line.strip()
            if "#:" in stripped and ":" in stripped.split("#:")[0]:
                fname = stripped.split(":")[0].strip()
                if fname in names:
                    docs[fname] = stripped.split("#:", 1)[1].strip()
    return docs


def config_from_dict(config_cls: type, values: dict[str, Any] | None) -> Any:
    """Build ``config_cls`` from a dict, refusing unknown keys with a message listing the known ones."""
    values = dict(values or {})
    known = {f.name: f for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown config field(s) {unknown} for {config_cls.__qualname__}; known: {sorted(known)}")
    out = {}
    for k, v in values.items():
        default = getattr(config_cls(), k)
        # coerce strings from the command line ("1e-3", "true") to the field's default's type
        if isinstance(v, str) and not isinstance(default, str):
            if isinstance(default, bool):
                v = v.lower() in ("1", "true", "yes", "on")
            elif isinstance(default, int):
                v = int(float(v))
            elif isinstance(default, float):
                v = float(v)
        out[k] = v
    return config_cls(**out)


__all__ = [
    "ABLATION_GROUPS", "ACT_DIM", "OBS_DIM", "STATE_DIM", "TABLE_GROUPS", "ContractError", "JointFrame", "Method",
    "config_docs", "config_from_dict", "method_info", "resolve_device", "validate_method_class",
]
