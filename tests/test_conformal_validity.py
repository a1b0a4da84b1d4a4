"""Validity by simulation: over independent re-draws of synthetic heteroskedastic data the mean
test coverage of every method is >= 1 - alpha within Monte Carlo error (3 standard errors).

The default run is a quick version; the full one (500 re-draws, every search x loss, M = 1..7) is
marked slow: `pytest -m slow tests/test_conformal_validity.py` (about 10 minutes on 2 cores).
"""

from __future__ import annotations

import pytest

from sdcp.conformal.validity import simulate_validity

ALPHA = 0.05


def check(result) -> None:
    bad = {}
    for label, s in result.summary().items():
        assert s["se"] > 0, label  # coverage varies between draws, so the check has power
        if s["mean"] < 1 - ALPHA - 3 * s["se"]:
            bad[label] = s
    assert not bad, bad


def test_validity_quick_dp_uniform_time_union():
    check(simulate_validity(16, alpha=ALPHA, searches=("dp",), losses=("el", "etdl"), progress=False))


def test_validity_quick_other_searches():
    check(simulate_validity(8, alpha=ALPHA, searches=("ga", "sa", "de"), losses=("etdl",), regions=(2, 7),
                            first_seed=5000, progress=False))


def test_validity_quick_unvisited_omitted():
    check(simulate_validity(8, alpha=ALPHA, searches=("dp",), losses=("etdl",), regions=(3, 6), unvisited="omit",
                            first_seed=7000, progress=False))


def test_validity_quick_optimized_alpha_split():
    check(simulate_validity(8, alpha=ALPHA, searches=("dp",), losses=("etdl",), regions=(2, 5),
                            alpha_splits=("optimized",), first_seed=9000, progress=False))


@pytest.mark.slow
@pytest.mark.validity
def test_validity_500_redraws_every_method():
    result = simulate_validity(500, alpha=ALPHA, progress=False)
    check(result)
