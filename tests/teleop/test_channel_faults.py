"""Injected channel faults in the link's maths: an outage loses every packet both ways (the
energy ledger still closes), a delay spike delays them, and the watchdog stops a held signal."""

import numpy as np

from hapticnav.teleop.channel import ChannelModel, ChannelParams


def ramp(n):
    return np.array([1.0 + n, 2.0 * n, -float(n)])


def _run(model, n_ticks):
    x = model.initial_state()
    out, back, ledger = [], [], []
    for n in range(n_ticks):
        model.step(x, ramp(n), -ramp(n), 0.01 * n)  # cumulative energy: 0.01 J per tick
        out.append(model.v_star_out(x).copy())
        back.append(model.v_v_out(x).copy())
        sent = model.energy_sent(x)
        ledger.append(
            sent - model.energy_delivered(x) - model.energy_in_transit(x) - model.energy_lost(x)
        )
    return np.array(out), np.array(back), np.array(ledger), model, x


def test_an_outage_loses_every_packet_both_ways_and_the_ledger_closes():
    # 1 kHz, no watchdog: packets sent in [0.010, 0.020) s are lost, the output holds.
    model = ChannelModel(ChannelParams(watchdog_s=0.0), outages_s=[(0.010, 0.020)])
    out, back, ledger, model, x = _run(model, 40)
    for n in range(10, 20):
        np.testing.assert_array_equal(out[n], ramp(9))
        np.testing.assert_array_equal(back[n], -ramp(9))
    np.testing.assert_array_equal(out[25], ramp(25))  # control comes back at once
    np.testing.assert_allclose(ledger, 0.0, atol=1e-12)
    assert model.energy_lost(x) == np.float64(0.1)  # ten packets of 0.01 J each


def test_the_watchdog_zeroes_a_signal_held_too_long():
    # Watchdog 5 ms: in a 10 ms outage the held value drops to zero after 5 ticks.
    model = ChannelModel(ChannelParams(watchdog_s=0.005), outages_s=[(0.010, 0.020)])
    out, back, *_ = _run(model, 30)
    np.testing.assert_array_equal(out[14], ramp(9))
    np.testing.assert_array_equal(out[15], np.zeros(3))
    np.testing.assert_array_equal(back[15], np.zeros(3))
    np.testing.assert_array_equal(out[20], ramp(20))


def test_a_delay_spike_delays_the_packets_sent_inside_it():
    model = ChannelModel(ChannelParams(watchdog_s=0.0), delay_spikes_s=[(0.010, 0.015, 0.008)])
    out, _, ledger, *_ = _run(model, 40)
    # Packets 10-14 arrive at 18-22; packet 15 (no spike) arrives at 15 and is newer, so the
    # delayed ones are dropped on arrival as stale (the output never goes back in time).
    for n in range(10, 15):
        np.testing.assert_array_equal(out[n], ramp(9))
    np.testing.assert_array_equal(out[15], ramp(15))
    np.testing.assert_array_equal(out[20], ramp(20))
    np.testing.assert_allclose(ledger, 0.0, atol=1e-12)


def test_without_faults_the_watchdog_never_acts():
    out, *_ = _run(ChannelModel(ChannelParams(delay_s=0.02)), 60)
    for n in range(20, 60):
        np.testing.assert_array_equal(out[n], ramp(n - 20))
