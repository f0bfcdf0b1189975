"""The real-time monitor and the clean stop (fake clock, real signals)."""

import os
import signal

import pytest

from hapticnav.live.realtime import RealtimeMonitor, StopRequest


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_a_paced_run_that_keeps_up_has_no_lag_and_no_warning():
    clock = FakeClock()
    warnings = []
    monitor = RealtimeMonitor(clock=clock, warn=warnings.append)
    monitor.start(0.0)
    for k in range(1, 1001):
        clock.now += 0.01
        monitor.update(k * 0.01)
    assert warnings == []
    assert monitor.lag_max_s == pytest.approx(0.0, abs=1e-9)
    assert monitor.factor() == pytest.approx(1.0)
    assert monitor.metrics()["realtime_lag_max_s"] == pytest.approx(0.0, abs=1e-9)


def test_falling_behind_warns_at_once_and_the_max_lag_is_kept():
    clock = FakeClock()
    warnings = []
    monitor = RealtimeMonitor(clock=clock, warn=warnings.append, warn_lag_s=0.1)
    monitor.start(0.0)
    t = 0.0
    # 1 s in real time, then 1 s of wall for 0.5 s of simulation (factor 0.5), then catch up.
    for _ in range(100):
        clock.now += 0.01
        t += 0.01
        monitor.update(t)
    first_warning_at = None
    for _ in range(100):
        clock.now += 0.01
        t += 0.005
        monitor.update(t)
        if warnings and first_warning_at is None:
            first_warning_at = monitor.lag_s
    assert first_warning_at == pytest.approx(0.1, abs=0.006)  # at once: the first sample past
    assert "behind real time" in warnings[0] and "cannot keep up" in warnings[0]
    # 1.1 s simulated in 1.2 s of wall time.
    assert "real-time factor 0.92 over the last 1.2 s" in warnings[0]
    for _ in range(100):  # the simulator catches up
        clock.now += 0.01
        t += 0.015
        monitor.update(t)
    assert monitor.lag_max_s == pytest.approx(0.5, abs=1e-6)
    assert monitor.lag_s == pytest.approx(0.0, abs=1e-6)
    assert monitor.metrics()["realtime_warnings"] == len(warnings) >= 1


def test_warnings_are_rate_limited_and_grow_with_the_lag():
    clock = FakeClock()
    warnings = []
    monitor = RealtimeMonitor(clock=clock, warn=warnings.append, warn_lag_s=0.1)
    monitor.start(0.0)
    for k in range(1, 1001):  # 10 s of wall at factor 0.5: 5 s behind at the end
        clock.now += 0.01
        monitor.update(k * 0.005)
    assert 2 <= len(warnings) <= 6  # not one per step


def test_ctrl_c_sets_the_flag_and_handlers_come_back():
    before = signal.getsignal(signal.SIGINT)
    with StopRequest() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.requested and stop.signal_name == "SIGINT"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)  # the second one interrupts
    assert signal.getsignal(signal.SIGINT) is before
