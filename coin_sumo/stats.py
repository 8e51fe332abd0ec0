"""Statistics of coin-bench results (docs/design.md section 8): paired t-tests, Bonferroni/Holm, IQM + bootstrap CIs.

Everything here works on plain pandas frames of test episodes (one row per episode with ``method``,
``scenario``, ``train_seed``, ``test_seed`` and the metric columns), so it can be tested on constructed
data independently of any store.

Pairing (docs/design.md section 6): episode (train seed k, test seed j) runs the same scenario instance for every
method, so a method's episode (k, j) is paired with the baseline's episode (k, j). Pairs present on only
one side are reported, never silently dropped. Multiple-comparison corrections use statsmodels'
``multipletests`` with ``method=`` always given (its default is Holm-Sidak, not Bonferroni).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

PAIR_KEYS = ("train_seed", "test_seed")
#: the paper's tested metrics (Section 5): success rate, safety and efficiency
TEST_METRICS = ("success_rate", "safety", "efficiency")
DEFAULT_ALPHA = 0.01
BONFERRONI = "bonferroni"
HOLM = "holm"


@dataclass
class PairedTest:
    """One paired t-test (reference vs baseline on one metric in one scenario), with its pairing report."""

    scenario: str
    metric: str
    reference: str
    baseline: str
    n_pairs: int
    missing_in_reference: list[tuple[int, int]] = field(default_factory=list)  #: (k, j) only the baseline has
    missing_in_baseline: list[tuple[int, int]] = field(default_factory=list)  #: (k, j) only the reference has
    mean_reference: float = math.nan
    mean_baseline: float = math.nan
    mean_diff: float = math.nan  #: mean of (reference - baseline) over the pairs
    ci_low: float = math.nan  #: confidence interval of the mean difference (ttest_rel's)
    ci_high: float = math.nan
    t: float = math.nan
    df: float = math.nan
    p: float = math.nan
    cohen_dz: float = math.nan  #: effect size: mean difference / std of the differences
    note: str = ""  #: why no test was made, when none was

    @property
    def made(self) -> bool:
        """A test counts towards m when it produced a p-value."""
        return not math.isnan(self.p)


def paired_values(ref: pd.DataFrame, base: pd.DataFrame, metric: str,
                  keys: Sequence[str] = PAIR_KEYS) -> tuple[np.ndarray, np.ndarray, list, list]:
    """Align two methods' episodes on ``keys``: (ref values, base values, keys missing in ref, missing in base).

    Episodes whose metric is NaN (e.g. travel steps with no success) count as missing on that side.
    Duplicate keys are an error: the pairing would be ambiguous.
    """
    def index(df: pd.DataFrame, side: str) -> pd.Series:
        s = df.set_index(list(keys))[metric].astype(float)
        if s.index.has_duplicates:
            dup = s.index[s.index.duplicated()][0]
            pair = {k: int(v) for k, v in zip(keys, np.atleast_1d(dup))}
            raise ValueError(f"{side} has several episodes for pair {pair}")
        return s.dropna()

    a, b = index(ref, "reference"), index(base, "baseline")
    common = a.index.intersection(b.index).sort_values()
    as_tuples = lambda idx: sorted(tuple(int(v) for v in np.atleast_1d(i)) for i in idx)  # noqa: E731
    return (a.loc[common].to_numpy(), b.loc[common].to_numpy(),
            as_tuples(b.index.difference(a.index)), as_tuples(a.index.difference(b.index)))


def paired_ttest(ref: pd.DataFrame, base: pd.DataFrame, metric: str, *, scenario: str = "", reference: str = "",
                 baseline: str = "", confidence: float = 0.95, keys: Sequence[str] = PAIR_KEYS) -> PairedTest:
    """scipy.stats.ttest_rel on the episodes paired by (train seed, test seed); two-sided."""
    a, b, miss_ref, miss_base = paired_values(ref, base, metric, keys)
    res = PairedTest(scenario, metric, reference, baseline, len(a), miss_ref, miss_base)
    if len(a) == 0:
        res.note = "no pairs"
        return res
    d = a - b
    res.mean_reference, res.mean_baseline, res.mean_diff = float(a.mean()), float(b.mean()), float(d.mean())
    if len(a) < 2:
        res.note = "fewer than 2 pairs"
        return res
    if np.all(d == d[0]) and d[0] == 0:
        res.note = "all paired differences are 0"
        return res
    with np.errstate(divide="ignore", invalid="ignore"):
        tt = sps.ttest_rel(a, b)
        ci = tt.confidence_interval(confidence_level=confidence)
    res.t, res.p, res.df = float(tt.statistic), float(tt.pvalue), float(tt.df)
    res.ci_low, res.ci_high = float(ci.low), float(ci.high)
    sd = float(d.std(ddof=1))
    res.cohen_dz = res.mean_diff / sd if sd > 0 else math.copysign(math.inf, res.mean_diff)
    return res


def correct(pvalues: Sequence[float], alpha: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """(reject, adjusted p) of statsmodels' multipletests with the method named explicitly."""
    if len(pvalues) == 0:
        return np.zeros(0, bool), np.zeros(0)
    reject, adjusted, _, _ = multipletests(np.asarray(pvalues, float), alpha=alpha, method=method)
    return np.asarray(reject, bool), np.asarray(adjusted, float)


def paired_tests(episodes: pd.DataFrame, reference: str, baselines: Iterable[str], scenarios: Iterable[str],
                 metrics: Iterable[str] = TEST_METRICS, alpha: float = DEFAULT_ALPHA) -> pd.DataFrame:
    """All tests of ``reference`` vs each baseline on each metric in each scenario, with the corrections.

    The family is the tests actually made (those with a p-value): m = their number, the Bonferroni
    threshold is alpha/m, and Holm is applied to the same family. Rows of tests not made (a baseline
    absent, fewer than 2 pairs, identical episodes) stay in the table with a note and no decision.
    """
    rows: list[PairedTest] = []
    for scenario in scenarios:
        here = episodes[episodes["scenario"] == scenario]
        ref = here[here["method"] == reference]
        for baseline in baselines:
            base = here[here["method"] == baseline]
            for metric in metrics:
                if base.empty or ref.empty:
                    who = baseline if base.empty else reference
                    rows.append(PairedTest(scenario, metric, reference, baseline, 0,
                                           note=f"no finished episodes of {who} in {scenario}"))
                    continue
                rows.append(paired_ttest(ref, base, metric, scenario=scenario, reference=reference,
                                         baseline=baseline))
    return corrections_table(rows, alpha)


def corrections_table(tests: Sequence[PairedTest], alpha: float = DEFAULT_ALPHA) -> pd.DataFrame:
    """The tests as a frame, with m, alpha/m and the Bonferroni and Holm decisions over the tests made."""
    made = [i for i, t in enumerate(tests) if t.made]
    m = len(made)
    rej_b, adj_b = correct([tests[i].p for i in made], alpha, BONFERRONI)
    rej_h, adj_h = correct([tests[i].p for i in made], alpha, HOLM)
    out = []
    for i, t in enumerate(tests):
        row = {
            "scenario": t.scenario, "metric": t.metric, "reference": t.reference, "baseline": t.baseline,
            "n_pairs": t.n_pairs, "mean_reference": t.mean_reference, "mean_baseline": t.mean_baseline,
            "mean_diff": t.mean_diff, "ci_low": t.ci_low, "ci_high": t.ci_high, "ci_level": 0.95,
            "t": t.t, "df": t.df, "p": t.p, "cohen_dz": t.cohen_dz, "alpha": alpha, "m": m,
            "bonferroni_alpha": alpha / m if m else math.nan, "bonferroni_method": BONFERRONI,
            "bonferroni_p_adj": math.nan, "bonferroni_reject": "", "holm_method": HOLM, "holm_p_adj": math.nan,
            "holm_reject": "", "missing_in_reference": _pairs(t.missing_in_reference),
            "missing_in_baseline": _pairs(t.missing_in_baseline), "note": t.note,
        }
        if i in made:
            k = made.index(i)
            row.update(bonferroni_p_adj=float(adj_b[k]), bonferroni_reject=bool(rej_b[k]),
                       holm_p_adj=float(adj_h[k]), holm_reject=bool(rej_h[k]))
        out.append(row)
    return pd.DataFrame(out, columns=list(out[0]) if out else _EMPTY_COLUMNS)


_EMPTY_COLUMNS = ["scenario", "metric", "reference", "baseline", "n_pairs", "mean_reference", "mean_baseline",
                  "mean_diff", "ci_low", "ci_high", "ci_level", "t", "df", "p", "cohen_dz", "alpha", "m",
                  "bonferroni_alpha", "bonferroni_method", "bonferroni_p_adj", "bonferroni_reject", "holm_method",
                  "holm_p_adj", "holm_reject", "missing_in_reference", "missing_in_baseline", "note"]


def _pairs(pairs: list[tuple[int, int]]) -> str:
    """Missing pairs as 'k/j' separated by spaces (train seed / test seed)."""
    return " ".join(f"{k}/{j}" for k, j in pairs)


# ---- robust summaries ---------------------------------------------------------------------------
def iqm(x: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (rliable's ``trim_mean(x, 0.25)``)."""
    return sps.trim_mean(x, proportiontocut=0.25, axis=axis)


def iqm_ci(strata: Sequence[np.ndarray], confidence: float = 0.95, n_resamples: int = 10_000,
           seed: int = 0) -> tuple[float, float, float]:
    """(IQM, CI low, CI high) with a stratified bootstrap: each stratum is resampled within itself.

    Strata are the train seeds (each one's test episodes), so every bootstrap sample keeps the
    protocol's shape (as rliable's StratifiedBootstrap keeps runs per task). scipy.stats.bootstrap
    resamples each of several samples independently, which is exactly this; percentile intervals,
    seeded, so the CI is reproducible.
    """
    strata = [np.asarray(s, float)[~np.isnan(np.asarray(s, float))] for s in strata]
    strata = [s for s in strata if len(s)]
    if not strata:
        return math.nan, math.nan, math.nan
    pooled = np.concatenate(strata)
    point = float(iqm(pooled))
    if len(pooled) < 2 or np.all(pooled == pooled[0]):
        return point, point, point  # nothing to resample: a degenerate (zero-width) interval

    # a one-episode stratum resamples to itself: scipy refuses such samples, so it is held fixed
    fixed = np.concatenate([s for s in strata if len(s) == 1] or [np.zeros(0)])
    varying = tuple(s for s in strata if len(s) > 1)
    if not varying:
        return point, point, point

    def stat(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        const = np.broadcast_to(fixed, samples[0].shape[:-1] + fixed.shape)
        return iqm(np.concatenate([*samples, const], axis=-1), axis=-1)

    res = sps.bootstrap(varying, stat, n_resamples=n_resamples, confidence_level=confidence,
                        method="percentile", vectorized=True, axis=-1, rng=np.random.default_rng(seed))
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarise(episodes: pd.DataFrame, metrics: Sequence[str], n_resamples: int = 10_000, seed: int = 0,
              stratum: str = "train_seed") -> pd.DataFrame:
    """Per method, scenario and metric: n, mean, std (ddof 1), IQM and its stratified bootstrap CI.

    NaN values (e.g. travel steps of an episode where no agent arrived) are left out of that metric.
    """
    rows = []
    for (method, scenario), g in episodes.groupby(["method", "scenario"], sort=False):
        for metric in metrics:
            v = g[metric].astype(float)
            ok = v.dropna()
            strata = [s[metric].astype(float).to_numpy() for _, s in g.groupby(stratum)]
            point, lo, hi = iqm_ci(strata, n_resamples=n_resamples, seed=seed)
            rows.append({"method": method, "scenario": scenario, "metric": metric, "n": int(len(ok)),
                         "n_nan": int(v.isna().sum()), "n_strata": int(g[stratum].nunique()),
                         "mean": float(ok.mean()) if len(ok) else math.nan,
                         "std": float(ok.std(ddof=1)) if len(ok) > 1 else math.nan,
                         "iqm": point, "iqm_ci_low": lo, "iqm_ci_high": hi,
                         "ci": "95% stratified bootstrap (percentile)", "n_resamples": n_resamples, "seed": seed})
    return pd.DataFrame(rows)


__all__ = ["BONFERRONI", "DEFAULT_ALPHA", "HOLM", "PAIR_KEYS", "TEST_METRICS", "PairedTest", "correct",
           "corrections_table", "iqm", "iqm_ci", "paired_tests", "paired_ttest", "paired_values", "summarise"]
