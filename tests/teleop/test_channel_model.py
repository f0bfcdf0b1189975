import numpy as np
import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.teleop.channel import ChannelModel, ChannelParams


def _run(params, n_ticks, signal, energy=None):
    model = ChannelModel(params)
    x = model.initial_state()
    outs, backs, delivered, transit, lost, sent = [], [], [], [], [], []
    for n in range(n_ticks):
        e = 0.0 if energy is None else energy(n)
        model.step(x, signal(n), -signal(n), e)
        outs.append(model.v_star_out(x).copy())
        backs.append(model.v_v_out(x).copy())
        delivered.append(model.energy_delivered(x))
        transit.append(model.energy_in_transit(x))
        lost.append(model.energy_lost(x))
        sent.append(model.energy_sent(x))
    return model, np.array(outs), np.array(backs), *map(np.array, (delivered, transit, lost, sent))


def ramp(n):
    return np.array([1.0 + n, 2.0 * n, -float(n)])


def test_delay_of_k_samples_and_handshake():
    # 0.0104 s at 1 kHz rounds to k = 10 ticks.
    model, out, back, *_ = _run(ChannelParams(delay_s=0.0104), 40, ramp)
    assert model.delay_ticks == 10
    for n in range(40):
        expected = ramp(max(n - 10, 0))  # before the first arrival: the first sample
        np.testing.assert_array_equal(out[n], expected)
        np.testing.assert_array_equal(back[n], -expected)


def test_zero_delay_is_a_zero_order_hold():
    _, out, *_ = _run(ChannelParams(), 5, ramp)
    np.testing.assert_array_equal(out, np.array([ramp(n) for n in range(5)]))


def test_energy_is_delivered_once_and_ledger_closes():
    # The master's cumulative energy grows by 1 mJ per tick; delay, jitter and loss.
    params = ChannelParams(delay_s=0.05, jitter_s=0.01, loss_probability=0.2, seed=7)
    _, out, _, delivered, transit, lost, sent = _run(params, 2000, ramp, lambda n: 1e-3 * (n + 1))
    np.testing.assert_allclose(sent, delivered + transit + lost, rtol=0, atol=1e-12)
    assert np.all(np.diff(delivered) >= 0.0)  # a held output never re-delivers energy
    assert delivered[-1] < sent[-1]
    assert lost[-1] == pytest.approx(0.2 * sent[-1], rel=0.15)  # ~20 % of the packets
    assert np.all(np.isfinite(out))
    # The signal is held on loss and never goes back in time (out-of-order packets dropped).
    assert np.all(np.diff(out[:, 0]) >= 0.0)
    # Latency between 50 and 60 ticks (or more, after lost packets).
    index = out[:, 0] - 1.0
    age = np.arange(2000) - index
    assert age[100:].min() >= 50


def test_loss_holds_last_value_and_nan_is_a_lost_packet():
    def signal(n):
        return np.array([np.nan, 0, 0]) if 5 <= n < 8 else ramp(n)

    _, out, *_ = _run(ChannelParams(), 10, signal)
    np.testing.assert_array_equal(out[5:8], [ramp(4)] * 3)
    np.testing.assert_array_equal(out[8], ramp(8))


def test_reproducible_with_seed():
    params = ChannelParams(delay_s=0.01, jitter_s=0.02, loss_probability=0.3, seed=3)
    a = _run(params, 300, ramp)[1]
    b = _run(params, 300, ramp)[1]
    np.testing.assert_array_equal(a, b)
    c = _run(ChannelParams(delay_s=0.01, jitter_s=0.02, loss_probability=0.3, seed=4), 300, ramp)
    assert not np.array_equal(a, c[1])


def test_validation():
    with pytest.raises(ConfigError, match=r"channel\.loss_probability"):
        ChannelParams(loss_probability=1.0).validate("channel")
    with pytest.raises(ConfigError, match=r"channel\.delay_s: got -0.1"):
        ChannelParams(delay_s=-0.1).validate("channel")


@pytest.mark.parametrize("delay_s", [0.0, 0.003, 0.05])
def test_the_fixed_delay_step_equals_the_general_one(delay_s):
    """A link without jitter, loss or faults takes a scalar fast path; it must leave the same
    state as the general step, tick for tick: samples, NaN packets (lost, energy lost), the
    handshake, the energy ledger and the watchdog after a run of NaN packets."""
    params = ChannelParams(delay_s=delay_s, watchdog_s=0.01)
    fast, general = ChannelModel(params), ChannelModel(params)
    assert not fast.random
    x_fast, x_general = fast.initial_state(), general.initial_state()
    rng = np.random.default_rng(3)
    energy = 0.0
    for n in range(400):
        v_star = rng.normal(size=3) + 1.0
        v_v = rng.normal(size=3)
        if 100 <= n < 140:  # NaN packets, longer than the watchdog in the slave -> master way
            v_v[1] = np.nan
        if n % 37 == 5:
            v_star[0] = np.inf
        energy += abs(rng.normal()) * 1e-3
        fast.step(x_fast, v_star, v_v, energy)
        general._step_any(x_general, v_star, v_v, energy)
        np.testing.assert_array_equal(x_fast, x_general, err_msg=f"tick {n}")
    assert fast.energy_lost(x_fast) > 0.0
    sent = fast.energy_sent(x_fast)
    closed = fast.energy_delivered(x_fast) + fast.energy_in_transit(x_fast)
    assert sent == pytest.approx(closed + fast.energy_lost(x_fast), abs=1e-12)
