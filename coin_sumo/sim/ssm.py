"""Read SUMO's SSM output (the conflict log its ``ssm`` device writes) into per-episode safety measures.

SUMO writes one ``<conflict ego= foe= begin= end=>`` element per encounter of an equipped vehicle (here:
every agent) in which a measure crossed its threshold, with the encounter's extreme values as children
(``minTTC``, ``maxDRAC``, ``PET``; "NA" where that measure was not defined, e.g. PET outside a crossing).
The file is complete only once the simulation is closed: SUMO buffers it and writes an encounter when it
ends (docs: sumo.dlr.de/docs/Simulation/Output/SSM_Device.html). This module reads files only.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from coin_sumo.metrics import SSM_KEYS, TTC_THRESHOLD


class SsmFileError(ValueError):
    """An SSM output file that is missing, cut short or not SUMO's SSMLog."""


def _value(conflict: ET.Element, tag: str) -> float:
    el = conflict.find(tag)
    raw = None if el is None else el.get("value")
    if raw is None or raw == "NA":
        return math.nan
    return float(raw)


def read_conflicts(path: str | Path) -> list[dict[str, object]]:
    """One dict per ``<conflict>``: ego, foe, begin, end (s) and min_ttc, max_drac, min_pet (NaN if NA)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise SsmFileError(f"SSM output {path} does not exist (SUMO writes it when the simulation closes)") from None
    except ET.ParseError as exc:
        raise SsmFileError(f"SSM output {path} does not parse ({exc}); is the simulation still open?") from None
    if root.tag != "SSMLog":
        raise SsmFileError(f"{path} is not SUMO's SSM output (root element <{root.tag}>, expected <SSMLog>)")
    return [{"ego": c.get("ego"), "foe": c.get("foe"), "begin": float(c.get("begin", "nan")),
             "end": float(c.get("end", "nan")), "min_ttc": _value(c, "minTTC"), "max_drac": _value(c, "maxDRAC"),
             "min_pet": _value(c, "PET")} for c in root.iter("conflict")]


def summarise_conflicts(conflicts: list[dict[str, object]], ttc_threshold: float = TTC_THRESHOLD) -> dict[str, float]:
    """The four SSM_KEYS of one episode from its conflicts (each agent's conflicts count for that agent).

    min_ttc / min_pet: the least over all conflicts, max_drac the greatest (NaN where none has a value);
    ttc_conflicts: the conflicts whose least TTC is under ``ttc_threshold`` (an agent-agent conflict is
    logged by both agents' devices and so counts twice, as a collision between two agents does).
    """
    def pick(key: str, fn) -> float:
        vals = [float(c[key]) for c in conflicts if not math.isnan(float(c[key]))]
        return float(fn(vals)) if vals else math.nan

    return {"min_ttc": pick("min_ttc", min),
            "ttc_conflicts": float(sum(1 for c in conflicts if float(c["min_ttc"]) < ttc_threshold)),
            "max_drac": pick("max_drac", max), "min_pet": pick("min_pet", min)}


def ssm_metrics(path: str | Path, ttc_threshold: float = TTC_THRESHOLD) -> dict[str, float]:
    """The episode's SSM_KEYS from a closed simulation's SSM output file.

    SUMO creates the file with the first SSM device, so a closed simulation that never held an equipped
    vehicle (e.g. closed before its first step) leaves none: no device, no conflict.
    """
    if not Path(path).exists():
        return summarise_conflicts([], ttc_threshold)
    return summarise_conflicts(read_conflicts(path), ttc_threshold)


def unknown_ssm_metrics() -> dict[str, float]:
    """NaN for every SSM key: the episode is still running, so SUMO has not written its conflicts yet."""
    return dict.fromkeys(SSM_KEYS, math.nan)


__all__ = ["SsmFileError", "read_conflicts", "ssm_metrics", "summarise_conflicts", "unknown_ssm_metrics"]
