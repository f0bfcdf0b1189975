"""The noise blocks' random streams live in their contexts: clones draw independently, each
the sequence of a fresh context of the same seed."""

import numpy as np
import pytest
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.odometry.params import ImuParams
from hapticnav.systems.imu import ImuNoise
from hapticnav.systems.pose_source import TruthPoseSource
from hapticnav.systems.random_stream import RandomStream, stream_words


def _noise_diagram(seed=5):
    """The IMU and a truth pose source on constant inputs, their outputs logged each sample."""
    builder = DiagramBuilder()
    params = ImuParams()
    imu = builder.AddSystem(ImuNoise(params=params, seed=seed))
    for port, value in (("specific_force_ideal", [0, 0, 9.81]), ("angular_rate_ideal", [0, 0, 0])):
        src = builder.AddSystem(ConstantVectorSource(np.array(value, float)))
        builder.Connect(src.get_output_port(), imu.GetInputPort(port))
    pose = builder.AddSystem(
        TruthPoseSource(
            rate_hz=50.0,
            position_noise_m=0.01,
            attitude_noise_rad=0.01,
            position_drift_m_per_sqrt_s=0.01,
            latency_s=0.01,
            seed=seed,
        )
    )
    truth = builder.AddSystem(ConstantVectorSource(np.r_[1.0, np.zeros(12)]))
    builder.Connect(truth.get_output_port(), pose.GetInputPort("vehicle_state"))
    loggers = [
        LogVectorOutput(imu.GetOutputPort("imu_measurement"), builder, 1.0 / params.rate_hz),
        LogVectorOutput(pose.GetOutputPort("pose_measurement"), builder, 1.0 / 50.0),
    ]
    return builder.Build(), loggers, (imu, pose)


def _run(diagram, context, t, *, initialize=True):
    simulator = Simulator(diagram, context)
    params = InitializeParams(suppress_initialization_events=not initialize)
    simulator.Initialize(params)
    simulator.AdvanceTo(t)


def _logged(loggers, context):
    return [logger.FindLog(context).data().copy() for logger in loggers]


def _streams(blocks, context):
    return [
        b.GetMyContextFromRoot(context).get_discrete_state(b._rng.index).get_value().copy()
        for b in blocks
    ]


def _discrete_states(blocks, context):
    values = [b.GetMyContextFromRoot(context).get_discrete_state() for b in blocks]
    return [v.get_vector(i).CopyToVector() for v in values for i in range(v.num_groups())]


def test_clones_of_an_initialised_context_draw_independently_and_reproducibly():
    diagram, loggers, blocks = _noise_diagram()
    fresh = diagram.CreateDefaultContext()
    _run(diagram, fresh, 0.2)
    expected = _logged(loggers, fresh)

    started = diagram.CreateDefaultContext()
    Simulator(diagram, started).Initialize()
    one, two = started.Clone(), started.Clone()
    before = _discrete_states(blocks, two)
    _run(diagram, one, 0.2, initialize=False)
    # Stepping one clone leaves the other's state (the streams with it) where it was.
    for a, b in zip(before, _discrete_states(blocks, two), strict=True):
        assert np.array_equal(a, b)
    _run(diagram, two, 0.2, initialize=False)
    for logs in (_logged(loggers, one), _logged(loggers, two)):
        for got, want in zip(logs, expected, strict=True):
            # Each clone's Simulator logs t = 0 once more at its own Initialize.
            assert np.array_equal(got[:, 0], got[:, 1])
            assert np.array_equal(got[:, 1:], want)
    # The noise is noise: the IMU's samples are not all equal.
    assert np.ptp(expected[0][2]) > 0


def test_initialize_restarts_the_streams_at_the_seed():
    diagram, _, blocks = _noise_diagram(seed=9)
    started = diagram.CreateDefaultContext()
    Simulator(diagram, started).Initialize()
    context = diagram.CreateDefaultContext()
    _run(diagram, context, 0.1)
    moved = _streams(blocks, context)
    context.SetTime(0.0)
    Simulator(diagram, context).Initialize()
    for a, b, c in zip(moved, _streams(blocks, context), _streams(blocks, started), strict=True):
        assert not np.array_equal(a, c) and np.array_equal(b, c)
    _, _, (imu, pose) = _noise_diagram(seed=10)
    assert not np.array_equal(imu._rng.seeded(), blocks[0]._rng.seeded())
    assert not np.array_equal(pose._rng.seeded(), blocks[1]._rng.seeded())


def test_stream_draws_match_numpys_generator_of_the_seed():
    from pydrake.systems.framework import LeafSystem

    stream = RandomStream(LeafSystem(), [3, 0x1A0])
    rng = np.random.default_rng([3, 0x1A0])
    words = stream.seeded()
    for n in (6, 12, 1, 7):
        z, words = stream.draw(words, lambda g, n=n: g.standard_normal(n))
        assert np.array_equal(z, rng.standard_normal(n))
    assert np.array_equal(words, stream_words(rng))
    # A 32-bit draw leaves half a word buffered: the stream keeps it.
    u, words = stream.draw(words, lambda g: g.integers(0, 2**31, dtype=np.int32))
    assert u == rng.integers(0, 2**31, dtype=np.int32)
    v, _ = stream.draw(words, lambda g: g.integers(0, 2**31, dtype=np.int32))
    assert v == rng.integers(0, 2**31, dtype=np.int32)


def test_only_a_pcg64_generator_is_a_stream():
    with pytest.raises(TypeError, match="PCG64"):
        stream_words(np.random.Generator(np.random.MT19937(1)))


def test_the_imu_draws_numpys_sequence_of_its_seed():
    """The IMU's noise is numpy's ``default_rng([seed, 0x1A0])`` in the documented order: six
    white-noise draws at initialisation, then twelve per sample (bias walk, white noise)."""
    params = ImuParams()
    diagram, _, (imu, _) = _noise_diagram(seed=7)
    simulator = Simulator(diagram)
    simulator.Initialize()
    period = 1.0 / params.rate_hz
    simulator.AdvanceTo(2.5 * period)  # samples at 0, 1 and 2 periods
    got = imu.GetMyContextFromRoot(simulator.get_context()).get_discrete_state(0).get_value()
    rate = params.rate_hz
    white = np.r_[
        np.full(3, params.accel_noise_density), np.full(3, params.gyro_noise_density)
    ] * np.sqrt(rate)
    walk = np.r_[
        np.full(3, params.accel_bias_random_walk), np.full(3, params.gyro_bias_random_walk)
    ] / np.sqrt(rate)
    rng = np.random.default_rng([7, 0x1A0])
    bias = np.r_[params.accel_initial_bias_m_per_s2, params.gyro_initial_bias_rad_per_s]
    noise = white * rng.standard_normal(6)
    for _ in range(3):
        z = rng.standard_normal(12)
        bias, noise = bias + walk * z[:6], white * z[6:]
    assert np.array_equal(got, np.r_[bias, noise])


def test_a_draw_is_a_function_of_the_words_whatever_was_drawn_before():
    """The stream skips reloading the words it is at; any other words (a clone's, an earlier
    state's), and the same words after a draw that raised, are loaded again."""
    from pydrake.systems.framework import LeafSystem

    stream = RandomStream(LeafSystem(), 42)
    start = stream.seeded()
    first, after_first = stream.draw(start, lambda rng: rng.standard_normal(3))
    second, _ = stream.draw(after_first, lambda rng: rng.standard_normal(3))
    again, _ = stream.draw(start, lambda rng: rng.standard_normal(3))
    np.testing.assert_array_equal(again, first)
    reference = np.random.default_rng(42).standard_normal(6)
    np.testing.assert_array_equal(np.r_[first, second], reference)

    def fails(rng):
        rng.standard_normal(5)
        raise RuntimeError("a draw that fails half-way")

    with pytest.raises(RuntimeError):
        stream.draw(after_first, fails)
    retried, _ = stream.draw(after_first, lambda rng: rng.standard_normal(3))
    np.testing.assert_array_equal(retried, second)


def test_normal_rows_are_the_streams_draws_one_row_at_a_time_across_blocks():
    """Rows drawn a block at a time are numpy's sequence of one ``standard_normal(size)`` a
    step, across block boundaries, and a draw from earlier values (a clone's) repeats its row."""
    from pydrake.systems.framework import LeafSystem

    from hapticnav.systems.random_stream import NormalRows

    rows = NormalRows(LeafSystem(), [3, 0x1A0], size=5, rows=4)
    rng = np.random.default_rng([3, 0x1A0])
    first, words = rows.stream.draw(rows.seeded(), lambda g: g.standard_normal(6))
    assert np.array_equal(first, rng.standard_normal(6))
    values = rows.starting_at(words)
    history = []
    for _ in range(10):  # two block boundaries
        history.append(values)
        row, values = rows.draw(values)
        assert np.array_equal(row, rng.standard_normal(5))
    for k in (1, 4, 9):  # an earlier state, in another block than the kept one
        again, _ = rows.draw(history[k])
        want = np.random.default_rng([3, 0x1A0])
        want.standard_normal(6 + 5 * k)
        assert np.array_equal(again, want.standard_normal(5))
