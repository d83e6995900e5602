"""The interpass wait's rule (core.interpass): the window after a layer, and when a layer
may start on the readings taken in it."""
import math

import pytest

from waam_controller.core.interpass import (InterpassConfig, may_start, STALE_S, window)


def ceil(t):
    return math.ceil(t * 10.0 - 1e-9) / 10.0


def test_the_window_of_the_fixed_dwell_and_of_the_wait():
    assert window(12.34, 45.0, InterpassConfig(), ceil) == (57.4, 57.4)
    assert window(12.34, 45.0, InterpassConfig(250.0, 10.0, 300.0), ceil) == (22.4, 312.4)


def test_a_layer_starts_on_the_first_reading_at_or_below_t_ip():
    start, deadline = 100.0, 400.0
    assert may_start(99.9, start, deadline, 250.0, [(99.9, 20.0)]) == (False, pytest.approx(
        math.nan, nan_ok=True))
    readings = [(100.0, 300.0)]
    assert not may_start(100.0, start, deadline, 250.0, readings)[0]
    readings.append((101.0, 251.0))
    assert not may_start(101.0, start, deadline, 250.0, readings)[0]
    readings.append((102.0, 250.0))
    assert may_start(102.0, start, deadline, 250.0, readings) == (True, 250.0)


def test_old_nan_and_missing_readings_wait_for_the_deadline():
    start, deadline = 100.0, 400.0
    # taken before the window (the previous wait's), too old, not a number, none at all
    for readings, now in (([(99.0, 20.0)], 100.0), ([(100.0, 20.0)], 100.0 + STALE_S + 0.1),
                          ([(150.0, math.nan)], 150.0), ([], 300.0)):
        ok, t = may_start(now, start, deadline, 250.0, readings)
        assert not ok and math.isnan(t), (readings, now)
        ok, t = may_start(deadline, start, deadline, 250.0, readings)
        assert ok and math.isnan(t), readings     # the deadline starts it on no reading


@pytest.mark.parametrize('kw, word', [
    (dict(temperature=-1.0), 'interpass_temperature'),
    (dict(temperature=math.nan), 'interpass_temperature'),
    (dict(temperature=2000.0), 'interpass_temperature'),
    (dict(temperature=200.0, dwell_min=50.0, dwell_max=10.0), 'interpass_dwell'),
    (dict(temperature=200.0, dwell_min=-1.0), 'interpass_dwell'),
    (dict(temperature=200.0, dwell_max=math.inf), 'interpass_dwell'),
])
def test_bad_settings_are_named(kw, word):
    with pytest.raises(ValueError, match=word):
        InterpassConfig(**kw).validate()
    InterpassConfig(200.0, 0.0, 0.0).validate()
    assert not InterpassConfig().active and InterpassConfig(200.0).active
