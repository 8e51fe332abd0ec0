"""coin_sumo.stats against independent computation: scipy's ttest_rel, statsmodels' multipletests, trim_mean."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps
from statsmodels.stats.multitest import multipletests

from coin_sumo import stats

SCENARIOS = ("intersection", "roundabout", "bottleneck")
SEEDS = [(k, j) for k in range(4) for j in range(5)]  # 20 paired episodes


def constructed(effect: dict[str, float], noise: float = 0.5, seed: int = 0) -> tuple[pd.DataFrame, dict]:
    """Episodes where every method shares each episode's difficulty (so pairing matters) plus its own effect.

    Returns the frame (rows shuffled) and the raw arrays by (method, scenario, metric) in SEEDS order.
    """
    rng = np.random.default_rng(seed)
    rows, raw = [], {}
    for s in SCENARIOS:
        difficulty = {m: rng.normal(50, 15, len(SEEDS)) for m in stats.TEST_METRICS}  # shared by all methods
        for method, eff in effect.items():
            vals = {m: difficulty[m] + eff + rng.normal(0, noise, len(SEEDS)) for m in stats.TEST_METRICS}
            for m in stats.TEST_METRICS:
                raw[(method, s, m)] = vals[m]
            for i, (k, j) in enumerate(SEEDS):
                rows.append({"method": method, "scenario": s, "train_seed": k, "test_seed": j,
                             **{m: vals[m][i] for m in stats.TEST_METRICS}})
    df = pd.DataFrame(rows).sample(frac=1.0, random_state=1).reset_index(drop=True)  # order must not matter
    return df, raw


def test_p_values_equal_scipy_ttest_rel_and_the_effect_is_found():
    df, raw = constructed({"coin": 1.0, "copo": 0.0, "traco": 0.9})
    res = stats.paired_tests(df, "coin", ["copo", "traco"], SCENARIOS)
    assert len(res) == 18 and (res["m"] == 18).all()
    for _, r in res.iterrows():
        a, b = raw[("coin", r.scenario, r.metric)], raw[(r.baseline, r.scenario, r.metric)]
        ref = sps.ttest_rel(a, b)
        assert r.p == pytest.approx(ref.pvalue, rel=1e-12)
        assert r.t == pytest.approx(ref.statistic, rel=1e-12)
        assert r.df == len(SEEDS) - 1
        assert r.mean_diff == pytest.approx(np.mean(a - b))
        ci = ref.confidence_interval(0.95)
        assert (r.ci_low, r.ci_high) == (pytest.approx(ci.low), pytest.approx(ci.high))
        assert r.n_pairs == 20 and r.missing_in_reference == "" and r.missing_in_baseline == ""
    # the known effect: coin - copo = 1.0 with noise 0.5 * sqrt(2) is found; coin - traco = 0.1 is not
    assert res[res.baseline == "copo"]["bonferroni_reject"].all()
    assert not res[res.baseline == "traco"]["bonferroni_reject"].any()


def test_bonferroni_and_holm_decisions_equal_statsmodels():
    df, _ = constructed({"coin": 1.0, "copo": 0.0, "traco": 0.6}, noise=0.6, seed=1)
    alpha = 0.01
    res = stats.paired_tests(df, "coin", ["copo", "traco"], SCENARIOS, alpha=alpha)
    p = res["p"].to_numpy()
    for method, col in (("bonferroni", "bonferroni"), ("holm", "holm")):
        reject, adjusted, _, alpha_bonf = multipletests(p, alpha=alpha, method=method)
        assert res[f"{col}_reject"].astype(bool).tolist() == reject.tolist()
        np.testing.assert_allclose(res[f"{col}_p_adj"].to_numpy(float), adjusted)
    assert res["bonferroni_alpha"].iloc[0] == pytest.approx(alpha / 18)
    assert res["bonferroni_reject"].astype(bool).tolist() == (p <= alpha / 18).tolist()
    # a mixed case: Holm rejects at least what Bonferroni rejects, and here strictly more
    assert (res["holm_reject"].astype(bool) >= res["bonferroni_reject"].astype(bool)).all()
    assert res["holm_reject"].astype(bool).sum() > res["bonferroni_reject"].astype(bool).sum()


def test_shuffling_the_pairing_changes_the_result():
    df, _ = constructed({"coin": 1.0, "copo": 0.0}, noise=0.5)
    base = stats.paired_tests(df, "coin", ["copo"], ["intersection"], ["success_rate"]).iloc[0]
    shuffled = df.copy()
    sel = (shuffled["method"] == "copo") & (shuffled["scenario"] == "intersection")
    perm = np.random.default_rng(0).permutation(sel.sum())
    shuffled.loc[sel, "test_seed"] = shuffled.loc[sel, "test_seed"].to_numpy()[perm]
    shuffled.loc[sel, "train_seed"] = shuffled.loc[sel, "train_seed"].to_numpy()[perm]
    other = stats.paired_tests(shuffled, "coin", ["copo"], ["intersection"], ["success_rate"]).iloc[0]
    assert other.mean_diff == pytest.approx(base.mean_diff)  # same values, other pairs
    assert other.p != pytest.approx(base.p)
    assert base.p < 1e-4 and other.p > 0.05  # the shared difficulty cancels only in the true pairs


def test_m_counts_exactly_the_tests_made_and_missing_pairs_are_reported():
    df, _ = constructed({"coin": 1.0, "copo": 0.0, "traco": 0.5})
    # bottleneck: copo lost two episodes, traco identical to coin on efficiency (no test possible)
    drop = (df.method == "copo") & (df.scenario == "bottleneck") & (df.train_seed == 1) & (df.test_seed.isin([2, 4]))
    df = df[~drop].copy()
    c = df[(df.method == "coin") & (df.scenario == "bottleneck")].set_index(["train_seed", "test_seed"])
    t_rows = (df.method == "traco") & (df.scenario == "bottleneck")
    keys = list(zip(df.loc[t_rows, "train_seed"], df.loc[t_rows, "test_seed"]))
    df.loc[t_rows, "efficiency"] = [c.loc[k, "efficiency"] for k in keys]
    res = stats.paired_tests(df, "coin", ["copo", "traco", "ippo"], SCENARIOS)
    assert len(res) == 27
    made = res["p"].notna()
    # ippo absent: 9 tests not made; traco/bottleneck/efficiency all differences 0: 1 not made
    assert made.sum() == 17 and (res["m"] == 17).all()
    assert res.loc[~made, "bonferroni_reject"].eq("").all()
    assert set(res.loc[~made, "note"]) == {"no finished episodes of ippo in intersection",
                                            "no finished episodes of ippo in roundabout",
                                            "no finished episodes of ippo in bottleneck",
                                            "all paired differences are 0"}
    lost = res[(res.baseline == "copo") & (res.scenario == "bottleneck")]
    assert (lost["n_pairs"] == 18).all() and (lost["missing_in_baseline"] == "1/2 1/4").all()
    assert (lost["df"] == 17).all()
    p = res.loc[made, "p"].to_numpy()
    np.testing.assert_array_equal(res.loc[made, "bonferroni_reject"].astype(bool),
                                  multipletests(p, alpha=0.01, method="bonferroni")[0])


def test_duplicate_pairs_are_refused():
    df, _ = constructed({"coin": 1.0, "copo": 0.0})
    df = pd.concat([df, df.iloc[[0]]])
    with pytest.raises(ValueError, match="several episodes"):
        stats.paired_tests(df, "coin", ["copo"], SCENARIOS)


def test_iqm_and_its_stratified_bootstrap_ci():
    rng = np.random.default_rng(0)
    x = rng.normal(size=40)
    assert stats.iqm(x) == pytest.approx(sps.trim_mean(x, 0.25))
    strata = [x[:20], x[20:] + 3]
    point, lo, hi = stats.iqm_ci(strata, n_resamples=2000, seed=5)
    assert point == pytest.approx(sps.trim_mean(np.concatenate(strata), 0.25))
    assert lo < point < hi
    assert stats.iqm_ci(strata, n_resamples=2000, seed=5) == (point, lo, hi)  # seeded: reproducible
    assert stats.iqm_ci(strata, n_resamples=2000, seed=6) != (point, lo, hi)
    # stratified: each stratum keeps its size, so two constant strata give one IQM in every resample
    point, lo, hi = stats.iqm_ci([np.zeros(4), np.full(4, 10.0)], n_resamples=500, seed=0)
    assert point == lo == hi == 5.0
    assert math.isnan(stats.iqm_ci([np.array([np.nan])])[0])


def test_summarise_columns_and_nan_handling():
    df = pd.DataFrame({"method": "coin", "scenario": "bottleneck", "train_seed": [0, 0, 1, 1],
                       "test_seed": [0, 1, 0, 1], "success_rate": [10.0, 20.0, 30.0, 40.0],
                       "avg_travel_steps": [100.0, np.nan, 120.0, 110.0]})
    s = stats.summarise(df, ["success_rate", "avg_travel_steps"], n_resamples=500).set_index("metric")
    assert s.loc["success_rate", "mean"] == 25.0
    assert s.loc["success_rate", "std"] == pytest.approx(np.std([10, 20, 30, 40], ddof=1))
    assert s.loc["avg_travel_steps", "n"] == 3 and s.loc["avg_travel_steps", "n_nan"] == 1
    assert s.loc["avg_travel_steps", "mean"] == pytest.approx(110.0)
    assert s.loc["success_rate", "n_strata"] == 2


def test_bonferroni_alpha_is_alpha_over_the_tests_made_not_over_every_row():
    """27 rows, of which 17 tests were made (ippo absent, one comparison with all differences 0): the
    threshold is 0.01 / 17, and a p-value between 0.01 / 27 and 0.01 / 17 is rejected."""
    df, _ = constructed({"coin": 1.0, "copo": 0.0, "traco": 0.5})
    t_rows = (df.method == "traco") & (df.scenario == "bottleneck")
    c = df[(df.method == "coin") & (df.scenario == "bottleneck")].set_index(["train_seed", "test_seed"])
    df.loc[t_rows, "efficiency"] = [c.loc[k, "efficiency"] for k in zip(df.loc[t_rows, "train_seed"],
                                                                         df.loc[t_rows, "test_seed"])]
    res = stats.paired_tests(df, "coin", ["copo", "traco", "ippo"], SCENARIOS, alpha=0.01)
    assert len(res) == 27 and res["p"].notna().sum() == 17
    assert (res["bonferroni_alpha"] == 0.01 / 17).all()
    # the decision uses the same m: a constructed family with one p-value in (alpha/27, alpha/17]
    tests = [stats.PairedTest("s", "m", "a", "b", 2, p=p) for p in [0.01 / 20] + [0.9] * 16]
    tests += [stats.PairedTest("s", "m", "a", "b", 0, note="no pairs") for _ in range(10)]
    table = stats.corrections_table(tests, alpha=0.01)
    assert table["m"].iloc[0] == 17 and table["bonferroni_alpha"].iloc[0] == 0.01 / 17
    assert table["bonferroni_reject"].iloc[0] is True and table["bonferroni_p_adj"].iloc[0] == pytest.approx(17 * 0.01 / 20)


def test_cohen_dz_is_the_mean_difference_over_the_sample_std_of_the_differences():
    """d_z = mean(d) / std(d, ddof=1), by hand on 5 pairs: d = (1, 2, 3, 4, 10), mean 4, sample std
    sqrt(50 / 4) = 3.5355: d_z = 1.1314 (with ddof=0 it would be 1.2649)."""
    a = np.array([11.0, 12.0, 13.0, 14.0, 20.0])
    b = np.full(5, 10.0)
    df = pd.DataFrame({"method": ["r"] * 5 + ["b"] * 5, "scenario": "x", "train_seed": [0] * 10,
                       "test_seed": list(range(5)) * 2, "success_rate": np.concatenate([a, b])})
    r = stats.paired_ttest(df[df.method == "r"], df[df.method == "b"], "success_rate")
    assert r.cohen_dz == pytest.approx(4.0 / math.sqrt(12.5), rel=1e-12)
    assert r.cohen_dz == pytest.approx(1.1313708498984762, rel=1e-12)
    # and the column of the tests' table, on the constructed episodes, against numpy
    df2, raw = constructed({"coin": 1.0, "copo": 0.0})
    res = stats.paired_tests(df2, "coin", ["copo"], SCENARIOS)
    for _, row in res.iterrows():
        d = raw[("coin", row.scenario, row.metric)] - raw[("copo", row.scenario, row.metric)]
        assert row.cohen_dz == pytest.approx(d.mean() / d.std(ddof=1), rel=1e-12)


# ---- the table's form and the edge cases (found by the mutation pass, docs/mutation.md) ----------
#: the tests table's columns, in order, written out here as the report reads them
TABLE_COLUMNS = ["scenario", "metric", "reference", "baseline", "n_pairs", "mean_reference", "mean_baseline",
                 "mean_diff", "ci_low", "ci_high", "ci_level", "t", "df", "p", "cohen_dz", "alpha", "m",
                 "bonferroni_alpha", "bonferroni_method", "bonferroni_p_adj", "bonferroni_reject", "holm_method",
                 "holm_p_adj", "holm_reject", "missing_in_reference", "missing_in_baseline", "note"]


def pairs_frame(d: list[float], keys: tuple[str, ...] = ("train_seed", "test_seed")) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Reference and baseline episodes whose paired differences are ``d`` (baseline 10, reference 10 + d)."""
    n = len(d)
    index = {keys[0]: [0] * n, **({keys[1]: list(range(n))} if len(keys) > 1 else {})} if len(keys) > 1 else \
        {keys[0]: list(range(n))}
    ref = pd.DataFrame({**index, "success_rate": 10.0 + np.asarray(d, float)})
    base = pd.DataFrame({**index, "success_rate": np.full(n, 10.0)})
    return ref, base


def test_tests_table_has_its_columns_and_the_rows_of_tests_not_made_carry_no_decision():
    made = stats.PairedTest("roundabout", "safety", "coin", "copo", 5, mean_reference=80.0, mean_baseline=70.0,
                            mean_diff=10.0, ci_low=5.0, ci_high=15.0, t=4.0, df=4.0, p=0.004, cohen_dz=1.8)
    not_made = stats.PairedTest("roundabout", "efficiency", "coin", "ippo", 0, note="no pairs")
    table = stats.corrections_table([made, not_made], alpha=0.05)
    assert list(table.columns) == TABLE_COLUMNS
    r, u = table.iloc[0], table.iloc[1]
    assert (r.scenario, r.metric, r.reference, r.baseline, r.n_pairs) == ("roundabout", "safety", "coin", "copo", 5)
    assert (r.mean_reference, r.mean_baseline, r.mean_diff, r.ci_low, r.ci_high) == (80.0, 70.0, 10.0, 5.0, 15.0)
    assert (r.ci_level, r.t, r.df, r.p, r.cohen_dz, r.alpha, r.m) == (0.95, 4.0, 4.0, 0.004, 1.8, 0.05, 1)
    assert (r.bonferroni_alpha, r.bonferroni_method, r.holm_method) == (0.05, "bonferroni", "holm")
    # one test made: both adjusted p-values are the p-value itself, and 0.004 <= 0.05 is rejected
    assert (r.bonferroni_p_adj, r.bonferroni_reject, r.holm_p_adj, r.holm_reject) == (0.004, True, 0.004, True)
    assert math.isnan(u.bonferroni_p_adj) and math.isnan(u.holm_p_adj) and math.isnan(u.p)
    assert (u.bonferroni_reject, u.holm_reject, u.note, u.m) == ("", "", "no pairs", 1)
    # no test made at all: m = 0, no threshold, no decision; no test at all: the columns, no rows
    none = stats.corrections_table([not_made])
    assert none["m"].iloc[0] == 0 and math.isnan(none["bonferroni_alpha"].iloc[0])
    assert none["bonferroni_reject"].iloc[0] == "" and none["holm_reject"].iloc[0] == ""
    empty = stats.corrections_table([])
    assert list(empty.columns) == TABLE_COLUMNS and len(empty) == 0
    reject, adjusted = stats.correct([], 0.01, "holm")
    assert reject.shape == adjusted.shape == (0,) and reject.dtype == bool and adjusted.dtype == float


def test_paired_ttest_with_0_1_and_2_pairs_and_with_equal_nonzero_differences():
    """0 pairs: no test; 1 pair: the means but no test; 2 pairs d = (1, 3): t = mean / (sd / sqrt 2) = 2 / 1,
    df 1, and the two-sided p of Student's t with 1 df (Cauchy) is 1 - (2 / pi) atan 2 = 0.29517; d = (2, 2, 2)
    is a test (t infinite, p 0, d_z infinite), unlike d = (0, 0, 0)."""
    ref, base = pairs_frame([])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert (r.n_pairs, r.note) == (0, "no pairs") and math.isnan(r.mean_diff) and not r.made
    ref, base = pairs_frame([4.0])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert (r.n_pairs, r.note, r.mean_reference, r.mean_baseline, r.mean_diff) == (1, "fewer than 2 pairs", 14.0, 10.0, 4.0)
    assert not r.made
    ref, base = pairs_frame([1.0, 3.0])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert r.made and r.note == "" and (r.t, r.df) == (pytest.approx(2.0), 1.0)
    assert r.p == pytest.approx(1 - 2 / math.pi * math.atan(2.0), rel=1e-12)
    assert r.cohen_dz == pytest.approx(2.0 / math.sqrt(2.0))
    ref, base = pairs_frame([2.0, 2.0, 2.0])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert r.made and r.note == "" and r.p == 0.0 and r.t == math.inf and r.cohen_dz == math.inf
    ref, base = pairs_frame([-2.0, -2.0, -2.0])
    assert stats.paired_ttest(ref, base, "success_rate").cohen_dz == -math.inf
    ref, base = pairs_frame([0.0, 0.0, 0.0])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert r.note == "all paired differences are 0" and not r.made


def test_paired_ttest_labels_its_result_and_pairs_on_the_keys_given():
    ref, base = pairs_frame([1.0, 3.0])
    r = stats.paired_ttest(ref, base, "success_rate")
    assert (r.scenario, r.reference, r.baseline) == ("", "", "")
    r = stats.paired_ttest(ref, base, "success_rate", scenario="s", reference="coin", baseline="copo")
    assert (r.scenario, r.metric, r.reference, r.baseline) == ("s", "success_rate", "coin", "copo")
    # keyed on an 'episode' column alone (no train/test seed columns at all)
    ref, base = pairs_frame([1.0, 3.0], keys=("episode",))
    r = stats.paired_ttest(ref, base, "success_rate", keys=("episode",))
    assert r.n_pairs == 2 and r.t == pytest.approx(2.0)


def test_a_duplicate_pair_is_named_with_its_side_and_its_seeds():
    ref, base = pairs_frame([1.0, 2.0, 3.0, 4.0])
    twice = pd.concat([ref, ref.iloc[[3]]])
    with pytest.raises(ValueError, match=r"^reference has several episodes for pair \{'train_seed': 0, 'test_seed': 3\}$"):
        stats.paired_values(twice, base, "success_rate")
    twice = pd.concat([base, base.iloc[[1]]])
    with pytest.raises(ValueError, match=r"^baseline has several episodes for pair \{'train_seed': 0, 'test_seed': 1\}$"):
        stats.paired_values(ref, twice, "success_rate")


def test_bootstrap_ci_of_two_values_and_of_a_stratum_held_fixed_by_hand():
    """One stratum {0, 1}: resamples {0,0}, {0,1}, {1,1} with probabilities 1/4, 1/2, 1/4 and IQMs 0, 0.5, 1, so
    the 95% percentile interval is [0, 1] around the point 0.5. Add a one-episode stratum {100}, held fixed:
    the IQM of three values cuts none (int(0.25 * 3) = 0), so the resamples' IQMs are 100/3, 101/3, 102/3."""
    point, lo, hi = stats.iqm_ci([np.array([0.0, 1.0])], n_resamples=2000, seed=0)
    assert (point, lo, hi) == (0.5, 0.0, 1.0)
    point, lo, hi = stats.iqm_ci([np.array([100.0]), np.array([0.0, 1.0])], n_resamples=2000, seed=0)
    assert point == pytest.approx(101 / 3) and lo == pytest.approx(100 / 3) and hi == pytest.approx(34.0)


def test_bootstrap_ci_passes_its_settings_to_scipy_and_defaults_to_10000_resamples_seed_0():
    """Against scipy.stats.bootstrap called directly (one stratum, nothing held fixed)."""
    x = np.random.default_rng(4).normal(size=30)

    def ref(n: int, confidence: float, seed: int) -> tuple[float, float]:
        ci = sps.bootstrap((x,), lambda s, axis: sps.trim_mean(s, 0.25, axis=axis), n_resamples=n,
                           confidence_level=confidence, method="percentile", rng=np.random.default_rng(seed))
        return ci.confidence_interval.low, ci.confidence_interval.high

    _, lo, hi = stats.iqm_ci([x], confidence=0.8, n_resamples=777, seed=3)
    assert (lo, hi) == pytest.approx(ref(777, 0.8, 3), rel=1e-12)
    _, lo, hi = stats.iqm_ci([x])
    assert (lo, hi) == pytest.approx(ref(10_000, 0.95, 0), rel=1e-12)


def test_summarise_keeps_the_order_of_first_appearance_its_columns_and_its_settings():
    df = pd.DataFrame({"method": ["zeta", "zeta", "alpha", "alpha"], "scenario": "bottleneck",
                       "train_seed": [0, 1, 0, 1], "test_seed": 0, "success_rate": [10.0, 30.0, 50.0, np.nan]})
    s = stats.summarise(df, ["success_rate"], n_resamples=300, seed=7)
    assert list(s.columns) == ["method", "scenario", "metric", "n", "n_nan", "n_strata", "mean", "std", "iqm",
                               "iqm_ci_low", "iqm_ci_high", "ci", "n_resamples", "seed"]
    assert s["method"].tolist() == ["zeta", "alpha"] and s["scenario"].tolist() == ["bottleneck"] * 2
    z = s.iloc[0]
    assert (z.n, z["mean"], z["std"], z.iqm) == (2, 20.0, pytest.approx(math.sqrt(200.0)), 20.0)
    assert (z.ci, z.n_resamples, z.seed) == ("95% stratified bootstrap (percentile)", 300, 7)
    # two one-episode strata, both held fixed: nothing to resample, the interval is the point
    assert (z.iqm_ci_low, z.iqm_ci_high) == (20.0, 20.0)
    assert math.isnan(s.iloc[1]["std"]) and s.iloc[1]["mean"] == 50.0
    # the CI uses the seed and the resample count given: against iqm_ci on the same strata
    df2 = pd.DataFrame({"method": "m", "scenario": "x", "train_seed": [0] * 5 + [1] * 5, "test_seed": list(range(10)),
                        "success_rate": np.random.default_rng(1).normal(size=10)})
    row = stats.summarise(df2, ["success_rate"], n_resamples=300, seed=7).iloc[0]
    strata = [df2.success_rate.to_numpy()[:5], df2.success_rate.to_numpy()[5:]]
    assert (row.iqm, row.iqm_ci_low, row.iqm_ci_high) == stats.iqm_ci(strata, n_resamples=300, seed=7)
    default = stats.summarise(df2, ["success_rate"]).iloc[0]
    assert (default.n_resamples, default.seed) == (10_000, 0)
    assert (default.iqm_ci_low, default.iqm_ci_high) == stats.iqm_ci(strata, n_resamples=10_000, seed=0)[1:]


def test_a_missing_reference_or_baseline_row_is_labelled_and_names_who_is_missing():
    """coin has no episodes in the roundabout, ippo none anywhere: each of those rows keeps its scenario,
    metric, reference and baseline, has 0 pairs, and its note names the method that is missing."""
    df, _ = constructed({"coin": 1.0, "copo": 0.0})
    df = df[~((df.method == "coin") & (df.scenario == "roundabout"))]
    res = stats.paired_tests(df, "coin", ["copo", "ippo"], ["intersection", "roundabout"], ["safety"], alpha=0.05)
    assert (res["alpha"] == 0.05).all() and res["bonferroni_alpha"].iloc[0] == 0.05  # one test made
    rows = {(r.scenario, r.baseline): r for _, r in res.iterrows()}
    assert len(rows) == 4 and (res["reference"] == "coin").all() and (res["metric"] == "safety").all()
    assert rows[("intersection", "copo")].n_pairs == 20 and rows[("intersection", "copo")].note == ""
    for scenario, baseline, who in (("intersection", "ippo", "ippo"), ("roundabout", "copo", "coin"),
                                    ("roundabout", "ippo", "ippo")):
        r = rows[(scenario, baseline)]
        assert r.n_pairs == 0 and r.note == f"no finished episodes of {who} in {scenario}"
