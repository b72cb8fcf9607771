"""The validation helpers the benchmarks and notebooks share, and the figures the README prints.

``benchmarks/bench_calibration.py`` measures RMSE / Cramer-Rao bound and reported / empirical
spread over 50 seeds of 120 s; here 16 seeds of 20 s check the same figures, with thresholds a
covariance half or twice what it should be fails.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.robot import Robot
from sim.validation import SeedOutcome, error_study, shared_truth, summarise

SEEDS, DURATION_S = 16, 20.0


def test_shared_truth_is_in_the_shared_model(rng):
    nominal = Robot.nominal_omr4()
    truth = shared_truth(nominal, rng)
    assert np.ptp(truth.radius) == 0 and np.ptp(truth.arm) == 0
    assert np.all(np.abs([w.skew_deg for w in truth.wheels]) <= 3.0)
    assert abs(truth.radius[0] / 0.04 - 1) <= 0.02


@pytest.fixture(scope="module")
def study() -> list[SeedOutcome]:
    return error_study(range(SEEDS), duration_s=DURATION_S)


def honesty_failures(summary: dict[str, np.ndarray]) -> list[str]:
    """Why the reported standard deviations do not match the spread of the errors.

    Pooled over seeds and parameters, the mean squared error / reported std is about 1 when the
    std is honest (sampling spread about 0.2 here), 4 when it is half the truth and 0.25 when
    twice; per parameter, the reported std over the empirical spread is about 1 (sampling
    spread about 0.2 with 16 seeds).
    """
    out = []
    msne = float(summary["mean_squared_normalised_error"])
    if not 0.4 < msne < 2.0:
        out.append(f"mean squared normalised error {msne:.2f} outside (0.4, 2.0)")
    ratio = summary["reported_over_empirical"]
    if np.any((ratio < 0.6) | (ratio > 1.7)):
        out.append(f"reported / empirical spread {np.round(ratio, 2)} outside (0.6, 1.7)")
    return out


def test_errors_reach_the_cramer_rao_bound_and_the_reported_std_is_honest(study):
    s = summarise(study)
    # Efficient: the RMSE is the Cramer-Rao bound, per parameter and pooled.
    ratio = s["rmse_over_crb"]
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio
    pooled = float(np.sqrt(np.mean(ratio**2)))
    assert 0.75 < pooled < 1.3, pooled
    # Honest: the reported std is the real spread.
    assert honesty_failures(s) == []
    assert np.all(np.abs(s["normalised_errors"]) < 5)


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_a_covariance_twice_too_optimistic_or_pessimistic_fails(study, factor):
    # The same errors with the reported std scaled: both honesty checks must catch it.
    scaled = [replace(o, reported_std=factor * o.reported_std) for o in study]
    failures = honesty_failures(summarise(scaled))
    assert len(failures) == 2, failures
