"""The one "did you mean" helper: every refusal of an unknown name (a scenario override, a profile key, a method)
names the closest valid one, so a typo names its fix. It sits below every layer (env, bench, report import it)."""
from __future__ import annotations

import difflib
from collections.abc import Iterable


def nearest(name: str, valid: Iterable[str]) -> str:
    """' (did you mean X?)' for the closest valid name, or '' when none is close."""
    close = difflib.get_close_matches(str(name), sorted(valid), n=1, cutoff=0.6)
    return f" (did you mean {close[0]}?)" if close else ""
