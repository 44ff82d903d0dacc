"""The vectorised stratified bootstrap (analysis/scores.py) against rliable 1.2.0 itself.

Every interval the report prints (aggregate-IQM CIs, performance-profile bands, probability of
improvement, the reference-normalised aggregates) must equal rliable's for the same seed, draw
for draw: the same indices from the global np.random, in the same order, whatever the chunking.
Modest reps keep rliable's per-replicate loop (the reference) fast.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from rliable import library as rly

from analysis import scores
from analysis.report import REFERENCE_TAUS

TOL = 1e-12  # the brief's bar; the draws and sums are the same, so the differences are 0.0
TAUS = np.linspace(0.0, 1.0, 81)


# --- rliable's own results, called as analysis/scores.py called it before vectorising ---------

def _rliable_iqm(x: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """[2, 1] rliable CI of the aggregate IQM, global RNG seeded ``seed``."""
    np.random.seed(seed)  # rliable 1.2.0 resamples with the global np.random
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch: random_state is deprecated
        _, interval = rly.get_interval_estimates(
            {"k": x}, scores._iqm, reps=reps, random_state=np.random.RandomState(seed))
    return interval["k"]


def _rliable_poi(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """[2, 1] rliable CI of P(X > Y) (StratifiedIndependentBootstrap of [x, y])."""
    np.random.seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        _, interval = rly.get_interval_estimates(
            {"k": [x, y]}, scores.poi_vectorised, reps=reps,
            random_state=np.random.RandomState(seed))
    return interval["k"]


def _rliable_profile(x: np.ndarray, taus: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """[2, taus] rliable band of the score distribution."""
    np.random.seed(seed)
    _, interval = rly.create_performance_profile(
        {"k": x}, taus, custom_profile_func=scores._score_distribution, reps=reps)
    return interval["k"]


def _max_diff(ours: np.ndarray, theirs: np.ndarray) -> float:
    """Max |ours - theirs|, NaN positions required to match (0.0 where both are NaN)."""
    ours, theirs = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
    assert ours.shape == theirs.shape
    assert (np.isnan(ours) == np.isnan(theirs)).all()
    both = ~np.isnan(ours)
    return float(np.abs(ours[both] - theirs[both]).max(initial=0.0))


# --- inputs -----------------------------------------------------------------------------------

def _demo_matrices() -> dict[str, np.ndarray]:
    """{method: [2 runs, 4 tasks]} for 7 methods: `zsrl report grid=demo`'s shape."""
    rng = np.random.default_rng(39)
    names = ("sf_lap", "fb", "vcfb", "mcfb", "hilp", "breeze", "cql")
    return {m: rng.random((2, 4)) * (0.5 + 0.1 * i) for i, m in enumerate(names)}


def _awkward() -> dict[str, np.ndarray]:
    """Small and awkward [runs, tasks] inputs rliable accepts."""
    rng = np.random.default_rng(7)
    nan = rng.random((4, 5))
    nan[2, 3] = np.nan  # a hole (rliable has no unequal runs per task; a NaN is the nearest)
    return {"one_run": rng.random((1, 6)),
            "ties": rng.integers(0, 3, (4, 6)).astype(float),
            "constant": np.full((3, 4), 0.5),
            "one_task": rng.random((5, 1)),
            "one_cell": np.array([[0.3]]),
            "paper_shape": rng.random((5, 48)),
            "integers": rng.integers(0, 5, (3, 4)),
            "nan_hole": nan}


# --- the draws --------------------------------------------------------------------------------

@pytest.mark.parametrize("shapes", [[(5, 7)], [(1, 6)], [(2, 4)], [(5, 7), (5, 7)],
                                    [(5, 7), (3, 7)], [(1, 4), (6, 4)], [(9, 3), (1, 3)]])
def test_indices_are_rliables_own_draws(shapes: list[tuple[int, int]]) -> None:
    """rliable's update_indices, replicate by replicate, vs one draw per chunk (odd sizes)."""
    reps, seed = 53, 11
    arrays = [np.zeros(shape) for shape in shapes]
    np.random.seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        if len(arrays) == 1:
            bs = rly.StratifiedBootstrap(arrays[0])
            theirs = [[bs.update_indices()[0]] for _ in range(reps)]
        else:
            bs = rly.StratifiedIndependentBootstrap(*arrays)
            theirs = [[ix[0] for ix in bs.update_indices()[0]] for _ in range(reps)]
    after_theirs = np.random.get_state()[1].copy()
    np.random.seed(seed)
    blocks = list(scores._run_indices(shapes, reps, chunk=10))
    assert [len(b[0]) for b in blocks] == [10, 10, 10, 10, 10, 3]  # memory: chunk at a time
    for i in range(len(shapes)):
        ours = np.concatenate([b[i] for b in blocks])
        np.testing.assert_array_equal(ours, np.stack([t[i] for t in theirs]))
    assert (np.random.get_state()[1] == after_theirs).all()  # consumed exactly as much


def test_chunking_does_not_change_the_intervals_and_the_global_rng_is_restored() -> None:
    x = np.random.default_rng(1).random((4, 6))
    np.random.seed(5)
    before = np.random.get_state()[1].copy()
    whole = scores.bootstrap_interval([x], scores._iqm_replicates(x), 500, 3, chunk=500)
    for chunk in (1, 7, 64, 4096):
        np.testing.assert_array_equal(
            scores.bootstrap_interval([x], scores._iqm_replicates(x), 500, 3, chunk=chunk), whole)
    assert (np.random.get_state()[1] == before).all()


# --- every interval type vs rliable -----------------------------------------------------------

def test_demo_sized_every_interval_equals_rliable() -> None:
    """7 methods x 4 tasks x 2 runs through the report's functions: IQM CIs, profile bands,
    every pair's probability of improvement; each equal to rliable with the key's seed."""
    matrices, seed, reps, curve_reps = _demo_matrices(), 3, 1000, 300
    iqm = scores.aggregate_iqm(matrices, reps, seed).set_index("method")
    profiles = scores.performance_profiles(matrices, reps=curve_reps, seed=seed)
    poi = scores.probability_of_improvement(matrices, curve_reps, seed)
    worst = {"iqm": 0.0, "profiles": 0.0, "poi": 0.0}
    for method, x in matrices.items():
        key = scores._key_seed(seed, method)
        ours = iqm.loc[method, ["ci_low", "ci_high"]].to_numpy(dtype=float)[:, None]
        worst["iqm"] = max(worst["iqm"], _max_diff(ours, _rliable_iqm(x, reps, key)))
        band = profiles[profiles["method"] == method][["ci_low", "ci_high"]].to_numpy().T
        worst["profiles"] = max(worst["profiles"],
                                _max_diff(band, _rliable_profile(x, TAUS, curve_reps, key)))
    assert len(poi) == 21
    for row in poi.itertuples():
        key = scores._key_seed(seed, f"{row.x} > {row.y}")
        theirs = _rliable_poi(matrices[row.x], matrices[row.y], curve_reps, key)
        worst["poi"] = max(worst["poi"], _max_diff([[row.ci_low], [row.ci_high]], theirs))
    assert max(worst.values()) <= TOL, worst


def test_reference_normalised_intervals_equal_rliable() -> None:
    """The `*_vs_<reference>` aggregates and profiles (taus in [0, 2]) take the same path."""
    matrices = _demo_matrices()
    ratio = scores.reference_normalised(
        scores.Matrices(matrices, [("d", "ds", f"t{i}") for i in range(4)]), "cql")
    assert "cql" not in ratio.scores and ratio.scores["fb"].shape == (2, 4)
    seed, reps = 0, 600
    iqm = scores.aggregate_iqm(ratio.scores, reps, seed).set_index("method")
    profiles = scores.performance_profiles(ratio.scores, REFERENCE_TAUS, reps=reps, seed=seed)
    for method, x in ratio.scores.items():
        key = scores._key_seed(seed, method)
        ours = iqm.loc[method, ["ci_low", "ci_high"]].to_numpy(dtype=float)[:, None]
        assert _max_diff(ours, _rliable_iqm(x, reps, key)) <= TOL
        band = profiles[profiles["method"] == method][["ci_low", "ci_high"]].to_numpy().T
        assert _max_diff(band, _rliable_profile(x, REFERENCE_TAUS, reps, key)) <= TOL


@pytest.mark.parametrize("name", list(_awkward()))
def test_awkward_inputs_iqm_and_profile_equal_rliable(name: str) -> None:
    x = _awkward()[name]
    values = np.asarray(x, dtype=np.float64)
    for reps, seed in ((300, 0), (1000, 2**32 - 1)):
        ours = scores.bootstrap_interval([values], scores._iqm_replicates(values), reps, seed,
                                         chunk=97)
        assert _max_diff(ours, _rliable_iqm(x, reps, seed)) <= TOL
        band = scores.bootstrap_interval([values], scores._profile_replicates(values, TAUS),
                                         reps, seed, chunk=97)
        assert _max_diff(band, _rliable_profile(x, TAUS, reps, seed)) <= TOL


@pytest.mark.parametrize("runs", [(5, 5), (5, 3), (1, 4), (3, 1), (1, 1), (2, 2)])
def test_poi_with_equal_and_unequal_runs_equals_rliable(runs: tuple[int, int]) -> None:
    """The independent bootstrap; unequal run counts draw with one bound per element."""
    rng = np.random.default_rng(sum(runs))
    x = rng.integers(0, 4, (runs[0], 6)).astype(float)  # small integers: many ties
    y = rng.integers(0, 4, (runs[1], 6)).astype(float)
    for reps, seed in ((400, 9), (1000, 123456)):
        ours = scores.bootstrap_interval([x, y], scores._poi_replicates(x, y), reps, seed,
                                         chunk=61)
        assert _max_diff(ours, _rliable_poi(x, y, reps, seed)) <= TOL


def test_poi_single_task_and_constant_scores_equal_rliable() -> None:
    x, y = np.full((3, 1), 0.2), np.array([[0.1], [0.2], [0.3], [0.2]])
    frame = scores.probability_of_improvement({"y": y, "x": x}, reps=500, seed=1)
    row = frame.iloc[0]
    theirs = _rliable_poi(x, y, 500, scores._key_seed(1, "x > y"))
    assert _max_diff([[row.ci_low], [row.ci_high]], theirs) <= TOL
