"""Numeric precision of the TD3-family updates: ``"fp32"``, ``"bf16"`` or ``"auto"``.

Why a setting: the centralised critic's matrix products dominate COIN's update, and CPUs with a bf16
matrix engine (Intel AMX-BF16) or GPUs with bf16 tensor cores run them several times faster in
bfloat16. The bf16 path keeps fp32 master weights, fp32 optimiser state and fp32 losses, targets and
reductions; only the large products run in bf16 (autocast). ``"auto"`` picks bf16 only where there is
a bf16 *matrix engine* (CPU flag ``amx_bf16``; a CUDA device of compute capability 8.0 or later);
``avx512_bf16`` alone (e.g. AMD Zen 4) is reported but not chosen, as its gain is smaller.
"""
from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

#: the values of the ``precision`` config field
PRECISIONS = ("fp32", "bf16", "auto")

_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def f32(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32 if it is in a lower precision (bf16 from autocast), else unchanged (float64 stays)."""
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x


def _cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags (the first ``flags`` line of /proc/cpuinfo; empty where there is none)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags") and ":" in line:
            return set(line.split(":", 1)[1].split())
    return set()


def bf16_capability(device: str | torch.device = "cpu", cpuinfo: str | Path = "/proc/cpuinfo") -> dict:
    """What this machine offers for bf16 on ``device``: for ``coin-bench perf`` to print and for "auto".

    :return: ``device`` (its type), ``matrix_engine`` (True where bf16 products have hardware matrix
        support: AMX-BF16 on CPU, tensor cores of compute capability >= 8.0 on CUDA), ``bf16_supported``
        (bf16 arithmetic at all), and what was found (``cpu_flags`` present among amx_bf16/avx512_bf16;
        on CUDA ``name`` and ``capability``).
    """
    dev = torch.device(device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            return {"device": "cuda", "matrix_engine": False, "bf16_supported": False, "found": "no CUDA device"}
        idx = dev.index if dev.index is not None else torch.cuda.current_device()
        cap = torch.cuda.get_device_capability(idx)
        supported = bool(torch.cuda.is_bf16_supported())
        return {"device": "cuda", "matrix_engine": supported and cap >= (8, 0), "bf16_supported": supported,
                "name": torch.cuda.get_device_name(idx), "capability": f"{cap[0]}.{cap[1]}",
                "found": f"{torch.cuda.get_device_name(idx)} (compute capability {cap[0]}.{cap[1]})"}
    flags = sorted(f for f in _CPU_FLAGS if f in _cpu_flags(cpuinfo))
    return {"device": dev.type, "matrix_engine": "amx_bf16" in flags, "bf16_supported": bool(flags),
            "cpu_flags": flags, "found": ", ".join(flags) if flags else "no bf16 CPU flags"}


def resolve_precision(setting: str, device: str | torch.device = "cpu", cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """``"fp32"`` or ``"bf16"``: the setting itself, or for ``"auto"`` bf16 where ``device`` has a bf16 matrix engine.

    :param cpuinfo: where the CPU flags are read (tests pass a constructed file).
    :raises ValueError: (one line) for a value outside :data:`PRECISIONS`.
    """
    if setting not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {setting!r}")
    if setting == "auto":
        return "bf16" if bf16_capability(device, cpuinfo)["matrix_engine"] else "fp32"
    return setting


def autocast(precision: str, device: str | torch.device) -> contextlib.AbstractContextManager:
    """The context the bf16 path runs its forward passes in (a no-op for fp32).

    Autocast, not a bf16 copy of the model: the weights stay fp32 (master weights, fp32 Adam state),
    autocast casts them to bf16 per product, and reductions, losses and softmax stay fp32 under
    autocast's own op lists. On CUDA it is the same bf16 autocast.
    """
    if precision == "bf16":
        return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


@contextlib.contextmanager
def no_autocast(device: str | torch.device) -> Iterator[None]:
    """Leave autocast for a region that must stay fp32 (the numba kernels' boundary casts their inputs)."""
    with torch.autocast(torch.device(device).type, enabled=False):
        yield


class FP32Linear(nn.Linear):
    """A Linear that runs in float32 (or wider) even under autocast: the input and output layers.

    Why the output layers: a Q value rounded to bf16 keeps 8 significant bits, so with Q ~ 50 its steps
    are ~0.2, as large as one step's reward: the TD target drowns in the rounding (1-2 output columns:
    free). Why the input layers: a first layer adds the action's small contribution to the
    observation's and rounds the sum to bf16, which erases most of what the action changes; with
    only the output layers in fp32, ITD3's learning test failed on 2 of 3 seeds that fp32 passes
    (docs/precision.md). Parameters and state-dict keys are nn.Linear's.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            x = x.float() if x.dtype in (torch.bfloat16, torch.float16) else x
            return F.linear(x, self.weight, self.bias)


class FP32InputLinear(FP32Linear):
    """An input layer: its inputs and product in float32, its output in autocast's dtype where autocast is on.

    The output is rounded once, as the next layer's autocast would round it anyway (ReLU commutes
    with rounding), so the activation after it and its backward run at bf16's cost instead of
    fp32's; what the fp32 product keeps is the inputs' own precision (an action's small effect).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        dev = x.device.type
        on = torch.is_autocast_enabled(dev)
        y = super().forward(x)
        return y.to(torch.get_autocast_dtype(dev)) if on else y


def input_and_output_layers(module: nn.Module, max_out: int) -> list[nn.Linear]:
    """The first Linear of every nn.Sequential in ``module`` (the MLPs' input layers) and every Linear
    with at most ``max_out`` outputs (value and action heads)."""
    out: dict[int, nn.Linear] = {}
    for m in module.modules():
        if isinstance(m, nn.Sequential):
            first = next((c for c in m if isinstance(c, nn.Linear)), None)
            if first is not None:
                out[id(first)] = first
        if isinstance(m, nn.Linear) and m.out_features <= max_out:
            out[id(m)] = m
    return list(out.values())


def keep_fp32(layers: list[nn.Linear], max_out: int) -> None:
    """Make each of ``layers`` an :class:`FP32Linear` (at most ``max_out`` outputs: a value or action
    head) or an :class:`FP32InputLinear` (an input layer), in place (parameters untouched)."""
    for m in layers:
        if type(m) is nn.Linear:
            m.__class__ = FP32Linear if m.out_features <= max_out else FP32InputLinear


__all__ = ["PRECISIONS", "FP32InputLinear", "FP32Linear", "autocast", "bf16_capability", "input_and_output_layers", "keep_fp32", "no_autocast",
           "resolve_precision"]
