import datetime as dt

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from morpinet_data.core.timebase import (
    NS_PER_S,
    gps_minus_utc_s,
    gpst_ns_to_utc_ns,
    gpst_week_tow_to_utc_ns,
    unwrap_u32,
    utc_ns,
    utc_ns_to_gpst_ns,
)


def test_unwrap_u32_crosses_the_wrap_in_microseconds():
    raw = np.array([2**32 - 16666, 2**32 - 8333, 0, 8333], dtype=np.int64)
    out = unwrap_u32(raw)
    assert np.array_equal(np.diff(out), [8333, 8333, 8333])
    assert out[0] == raw[0]


def test_unwrap_u32_keeps_out_of_order_steps_negative():
    out = unwrap_u32(np.array([100, 200, 150, 300]))
    assert list(np.diff(out)) == [100, -50, 150]


@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 2**20), min_size=1, max_size=50))
def test_unwrap_u32_recovers_any_forward_series(start, steps):
    true = start + np.concatenate([[0], np.cumsum(steps)])
    assert np.array_equal(unwrap_u32(true % 2**32), true)


def test_leap_seconds_are_18_since_2017():
    assert gps_minus_utc_s(dt.date(2024, 6, 1)) == 18
    assert gps_minus_utc_s(dt.date(2016, 12, 31)) == 17
    assert gps_minus_utc_s(dt.date(1980, 1, 6)) == 0


def test_gpst_utc_round_trip_ns():
    t = utc_ns(dt.date(2024, 6, 1), np.array([0.0, 0.01, 32400.12]))
    g = utc_ns_to_gpst_ns(t)
    assert np.all(g - t == 18 * NS_PER_S)
    assert np.array_equal(gpst_ns_to_utc_ns(g), t)


def test_week_tow_of_a_known_epoch():
    # 2024-06-01T09:00:00Z is GPS week 2316, day 6 (Saturday): TOW = 6*86400 + 9*3600 + 18.
    utc = gpst_week_tow_to_utc_ns(np.array([2316]), np.array([6 * 86400 + 9 * 3600 + 18.0]))
    assert utc[0] == int(dt.datetime(2024, 6, 1, 9, tzinfo=dt.UTC).timestamp()) * NS_PER_S
