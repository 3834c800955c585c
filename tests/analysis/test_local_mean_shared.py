"""`local_means` (windows sharing one sort) equals `local_mean` window by window."""

from __future__ import annotations

import numpy as np
import pytest

from daq.analysis.local_mean import local_mean, local_means


@pytest.mark.parametrize("presorted", [True, False])
def test_shared_windows_equal_single_windows(presorted: bool) -> None:
    rng = np.random.default_rng(3)
    n = 5000
    groups = np.repeat(np.arange(5), n // 5)
    s = np.concatenate([np.sort(rng.uniform(0, 20, n // 5)) for _ in range(5)])
    p = rng.normal(-60, 5, n)
    p[rng.choice(n, 200, replace=False)] = np.nan
    censored = rng.random(n) < 0.02
    if not presorted:
        perm = rng.permutation(n)
        s, p, groups, censored = s[perm], p[perm], groups[perm], censored[perm]
    shared = local_means(s, p, windows_lambda=[0.4, 1.0, 10.0], wavelength_m=0.123, groups=groups,
                         censored=censored)
    for w, lm in shared.items():
        one = local_mean(s, p, window_lambda=w, wavelength_m=0.123, groups=groups, censored=censored)
        np.testing.assert_allclose(lm.mean_db, one.mean_db, equal_nan=True)
        np.testing.assert_array_equal(lm.n_window, one.n_window)
        np.testing.assert_array_equal(lm.n_censored, one.n_censored)
