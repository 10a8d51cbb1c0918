"""Percentile normalisation: exact inverses, fitting, serialisation."""
import json

import numpy as np
import pytest

from slim_policy.normalize import Normalizer, NormStats


def _data():
    rng = np.random.default_rng(0)
    data = rng.normal(size=(5000, 7)) * [1, 2, 3, 0.1, 0.2, 5, 1]
    data[:, 6] = 0.5                           # a constant dimension (span -> MIN_SPAN)
    return data


def test_round_trip_is_exact():
    norm = Normalizer.fit(_data())
    x = _data()[:100] * 1.5                    # includes values outside the percentile range
    np.testing.assert_allclose(norm.unnormalize(norm.normalize(x)), x, rtol=1e-12, atol=1e-12)
    y = np.random.default_rng(1).uniform(-1.2, 1.2, size=(8, 7))
    np.testing.assert_allclose(norm.normalize(norm.unnormalize(y)), y, rtol=1e-12, atol=1e-9)
    x32 = x.astype(np.float32)
    out = norm.unnormalize(norm.normalize(x32))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, x32, rtol=1e-5, atol=1e-5)


def test_percentiles_map_to_unit_range():
    data = _data()
    norm = Normalizer.fit(data)
    np.testing.assert_allclose(norm.low[:6], np.percentile(data[:, :6], 1, axis=0))
    n = norm.normalize(data)[:, :6]
    inside = np.mean((n >= -1) & (n <= 1), axis=0)
    assert np.all(inside > 0.97) and np.all(inside < 0.99)
    np.testing.assert_allclose(norm.normalize(norm.high)[:6], 1.0)
    assert np.all(np.isfinite(norm.normalize(data)[:, 6]))


def test_stats_serialise_and_check_shapes():
    stats = NormStats(action=Normalizer.fit(_data()), proprio=Normalizer.fit(_data()[:, :3]))
    back = NormStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    np.testing.assert_array_equal(back.action.low, stats.action.low)
    np.testing.assert_array_equal(back.proprio.high, stats.proprio.high)
    with pytest.raises(ValueError, match="last dimension 7"):
        stats.action.normalize(np.zeros((2, 6)))
    with pytest.raises(ValueError, match="no 'action'"):
        NormStats.from_dict({})
