"""Wind: a real, seeded steady + turbulent field and gusts scaled by levels (spec §15.1, Q25)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.wind import Wind, WindParams, kaimal_series


def make(level: float, gust: float, seed: int = 3) -> Wind:
    return Wind(WindParams(), level, gust, duration=100.0, extent=4000.0,
                rng=np.random.default_rng(seed))  # fmt: skip


def test_wind_is_real_finite_and_has_the_layout():
    w = make(100, 100)
    pos = np.random.default_rng(0).uniform(-4000, 4000, (50, 3))
    out = w(pos, 12.3)
    assert out.shape == (50, 6) and out.dtype == np.float64 and np.isfinite(out).all()
    assert np.isrealobj(w.turbulence)


def test_zero_level_is_calm_and_levels_scale_linearly():
    pos = np.array([[100.0, 200.0, -50.0]])
    assert np.all(make(0, 0)(pos, 5.0) == 0.0)
    full, half = make(100, 0).steady(pos, 5.0), make(50, 0).steady(pos, 5.0)
    np.testing.assert_allclose(half, 0.5 * full, rtol=1e-14)
    g_full, g_half = make(0, 100).gust(1000), make(0, 50).gust(1000)
    np.testing.assert_allclose(g_half, 0.5 * g_full, rtol=1e-14)
    assert g_full.std() == pytest.approx(2.0 * 0.3, rel=0.05)


def test_mean_wind_blows_toward_its_direction_and_is_seeded():
    w = Wind(WindParams(direction=90.0), 100, 0, duration=600.0, extent=1000.0,
             rng=np.random.default_rng(1))  # fmt: skip
    times = np.arange(0.0, 600.0, 0.5)
    samples = np.vstack([w.steady(np.zeros((1, 3)), t) for t in times])
    assert samples[:, 1].mean() == pytest.approx(5.0, abs=0.5)  # east
    assert abs(samples[:, 0].mean()) < 0.5
    np.testing.assert_array_equal(make(100, 0, seed=7).turbulence, make(100, 0, seed=7).turbulence)
    assert not np.array_equal(make(100, 0, seed=7).turbulence, make(100, 0, seed=8).turbulence)


def test_kaimal_series_variance_and_correlation():
    rng = np.random.default_rng(0)
    series = np.stack([kaimal_series(8192, 1.0, 0.25, 27.72, rng) for _ in range(20)])
    assert series.std() == pytest.approx(0.25, rel=0.1)
    lag1 = np.mean(series[:, 1:] * series[:, :-1]) / np.mean(series**2)
    assert lag1 > 0.9  # correlated over metres, unlike white noise
