"""The ``imu``: the body's specific force and angular rate over each period, and their noise.

:func:`AddImu` adds two subsystems:

- ``imu_sensors`` (:class:`ImuSensors`): the ideal specific force ``R_BW (a_WB - g)`` and angular
  rate ``w_WB`` in B (at the body origin, the centre of mass; a hovering vehicle reads
  ``+9.81`` along its z), each the **mean over the sample period** that ends at the sample, as
  an integrating MEMS IMU reports them (delta velocity and delta angle over the period; the
  ADIS16448 of the default noise model averages its internal samples the same way). An
  instantaneous sample of the plant's acceleration is aliased by whatever the plant does
  faster than the IMU rate: a vehicle standing on the floor with its controller's 500 Hz
  thrust updates rocks on its contact points from one 1 kHz plant step to the next, and every
  other step's acceleration, sampled at 500 Hz, read 1-2 cm/s^2 off its mean (an
  accelerometer bias the EKF would learn on the floor and carry into the take-off);
- ``imu``: :class:`ImuNoise`, which adds white noise and a random-walk bias to both.

The EKF (``odometry``) samples ``imu.imu_measurement`` at the IMU rate at the IMU's own
instants ``t_k = k / rate_hz``: the measurement it reads at ``t_k`` is the mean over
``[t_(k-1), t_k]`` plus the noise held over ``[t_k, t_(k+1))``. Its trapezoidal propagation
averages two such means, so it is half a period (1 ms at 500 Hz) behind the motion: a change of
velocity ``dv`` costs it ``dv`` times half a period of position (1 mm per m/s).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from hapticnav.common.rotation import quat_multiply, quat_to_rotvec
from hapticnav.odometry.params import ImuParams, imu_white_noise_std
from hapticnav.systems.random_stream import NormalRows


class ImuNoise(LeafSystem):
    """White noise and bias random walk on an ideal IMU (MEMS-class defaults, see ImuParams).

    .. pydrake_system::

        name: imu
        input_ports:
        - specific_force_ideal
        - angular_rate_ideal
        output_ports:
        - imu_measurement
        - bias

    - ``specific_force_ideal`` (3): ``imu_sensors``' specific force, m/s^2, in B.
    - ``angular_rate_ideal`` (3): ``imu_sensors``' angular rate, rad/s, in B.
    - ``imu_measurement`` (6): ``[f_B + b_a + n_a, w_B + b_g + n_g]`` (direct feedthrough of
      the ideal values plus the held noise).
    - ``bias`` (6): the true biases ``[b_a, b_g]`` (for logs and tests).

    Per sample (period ``1 / rate_hz``) the biases take a random-walk step
    ``b += random_walk / sqrt(rate_hz) * N(0, 1)`` and new white noise
    ``n = density * sqrt(rate_hz) * N(0, 1)`` is drawn. The generator is a
    :class:`~hapticnav.systems.random_stream.RandomStream` of the context, seeded with ``seed``
    in a fresh context and again at each ``Simulator.Initialize`` (reproducible runs; clones of
    a context draw independently); the samples' twelve numbers are its
    :class:`~hapticnav.systems.random_stream.NormalRows` (the same sequence, drawn a block of
    samples at a time).

    Args:
        params: scenario ``imu``.
        seed: the random seed (scenario ``random_seed``).
    """

    def __init__(self, *, params: ImuParams, seed: int = 0):
        super().__init__()
        self._params = params
        self._seed = int(seed)
        rate = params.rate_hz
        self._white = np.r_[
            np.full(3, imu_white_noise_std(params.accel_noise_density, rate)),
            np.full(3, imu_white_noise_std(params.gyro_noise_density, rate)),
        ]
        self._walk = np.r_[
            np.full(3, params.accel_bias_random_walk / np.sqrt(rate)),
            np.full(3, params.gyro_bias_random_walk / np.sqrt(rate)),
        ]
        self._f = self.DeclareVectorInputPort("specific_force_ideal", 3)
        self._w = self.DeclareVectorInputPort("angular_rate_ideal", 3)
        initial = np.r_[params.accel_initial_bias_m_per_s2, params.gyro_initial_bias_rad_per_s]
        # Discrete state: [bias (6), white noise (6)].
        self._noise = self.DeclareDiscreteState(BasicVector(np.r_[initial, np.zeros(6)]))
        # Twelve numbers a sample (bias walk, white noise), drawn a block of samples at a time.
        self._rng = NormalRows(self, [self._seed, 0x1A0], size=12)
        self.DeclareVectorOutputPort(
            "imu_measurement",
            6,
            self._calc_measurement,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket()},
        )
        self.DeclareVectorOutputPort(
            "bias", 6, self._calc_bias, prerequisites_of_calc={self.xd_ticket()}
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=1.0 / rate, offset_sec=0.0, update=self._update
        )
        self._y = np.empty(6)

    @property
    def rate_hz(self) -> float:
        return self._params.rate_hz

    def _initialize(self, context, state):
        z, words = self._rng.stream.draw(self._rng.seeded(), lambda rng: rng.standard_normal(6))
        noise = np.r_[
            self._params.accel_initial_bias_m_per_s2,
            self._params.gyro_initial_bias_rad_per_s,
            self._white * z,
        ]
        state.get_mutable_discrete_state(self._noise).set_value(noise)
        state.get_mutable_discrete_state(self._rng.index).set_value(self._rng.starting_at(words))

    def _update(self, context, discrete_state):
        z, words = self._rng.draw(self._rng.values(context))
        x = context.get_discrete_state(self._noise).get_value()
        new = np.empty(12)
        new[:6] = x[:6] + self._walk * z[:6]
        new[6:] = self._white * z[6:]
        discrete_state.set_value(self._noise, new)
        discrete_state.set_value(self._rng.index, words)

    def _calc_measurement(self, context, output):
        b0, b1, b2, b3, b4, b5, n0, n1, n2, n3, n4, n5 = (
            context.get_discrete_state(self._noise).get_value().tolist()
        )
        f0, f1, f2 = self._f.Eval(context).tolist()
        w0, w1, w2 = self._w.Eval(context).tolist()
        y = self._y  # ideal + bias + white noise, on floats
        y[:] = (f0 + b0 + n0, f1 + b1 + n1, f2 + b2 + n2, w0 + b3 + n3, w1 + b4 + n4, w2 + b5 + n5)
        output.set_value(y)

    def _calc_bias(self, context, output):
        output.set_value(context.get_discrete_state(self._noise).get_value()[:6])


class ImuSensors(LeafSystem):
    """The body's ideal specific force and angular rate, each the mean over the sample period.

    .. pydrake_system::

        name: imu_sensors
        input_ports:
        - vehicle_state
        output_ports:
        - specific_force
        - angular_rate

    - ``vehicle_state`` (13): the plant's free-body state ``[q_WB (w, x, y, z), p_WB, w_WB,
      v_WB]`` (angular and translational velocity in W).
    - ``specific_force`` (3): ``(v_WB(t) - v_WB(t_k)) / (t - t_k) - g`` in B, m/s^2, with
      ``t_k`` the last sample instant before ``t`` (at a sample instant, the period ending
      there): the mean acceleration of a discrete plant's steps over the period, rotated into
      B with the mean of the two ends' rotations (second order in the period's rotation).
    - ``angular_rate`` (3): the rotation from ``B(t_k)`` to ``B(t)`` as a rotation vector over
      ``t - t_k``, rad/s, in B (the mean rate of a constant-axis rotation).

    Read at the instant a period ends (the IMU's own update events), both are that period's
    means; read before the first period ends, the state's instantaneous values (the vehicle
    at its initial velocity, no acceleration).

    Args:
        rate_hz: the sample rate, Hz (scenario ``imu.rate_hz``).
        gravity_W: the gravity vector in W, m/s^2 (the plant's).
    """

    def __init__(self, *, rate_hz: float, gravity_W):
        super().__init__()
        self._g = tuple(float(x) for x in np.asarray(gravity_W, dtype=float).reshape(3))
        self._state = self.DeclareVectorInputPort("vehicle_state", 13)
        # [t_k, q_WB(t_k) (4), v_WB(t_k) (3), the period's mean f_B (3) and w_B (3)].
        self._x = self.DeclareDiscreteState(14)
        self.DeclareVectorOutputPort(
            "specific_force",
            3,
            lambda context, out: out.set_value(self._means(context)[0]),
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket()},
        )
        self.DeclareVectorOutputPort(
            "angular_rate",
            3,
            lambda context, out: out.set_value(self._means(context)[1]),
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket()},
        )
        # The period's end is taken in an unrestricted update: the simulator applies those
        # before the discrete updates of the same instant, so that it sees the plant's state at
        # the instant (the plant's own step is applied first for the discrete ones) and the
        # EKF's discrete update at the instant reads the period just closed.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=1.0 / rate_hz, offset_sec=0.0, update=self._update
        )

    def _instantaneous(self, x):
        """``(f_B, w_B)`` of a state at no acceleration."""
        q = x[0:4].tolist()
        gx, gy, gz = self._g
        f = _rotate_inverse(q, (-gx, -gy, -gz))
        w = _rotate_inverse(q, x[7:10].tolist())
        return f, w

    def _initialize(self, context, state):
        x = self._state.Eval(context)
        f, w = self._instantaneous(x)
        state.get_mutable_discrete_state(self._x).set_value(
            np.r_[context.get_time(), x[0:4], x[10:13], f, w]
        )

    def _means(self, context):
        """The period's mean ``(f_B, w_B)`` up to the context's time (3-tuples)."""
        held = context.get_discrete_state(self._x).get_value()
        dt = context.get_time() - held[0]
        if not dt > 0.0:
            return tuple(held[8:11].tolist()), tuple(held[11:14].tolist())
        x = self._state.Eval(context)
        q0, q1 = held[1:5].tolist(), x[0:4].tolist()
        (u0, u1, u2), (v0, v1, v2) = held[5:8].tolist(), x[10:13].tolist()
        gx, gy, gz = self._g
        f_W = ((v0 - u0) / dt - gx, (v1 - u1) / dt - gy, (v2 - u2) / dt - gz)
        a, b = _rotate_inverse(q0, f_W), _rotate_inverse(q1, f_W)
        f = (0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2]))
        # conj(q0) q1: the rotation from B(t_k) to B(t), as a rotation vector over the period.
        aw, ax, ay, az = q0
        rx, ry, rz = (quat_to_rotvec(quat_multiply((aw, -ax, -ay, -az), q1)) / dt).tolist()
        return f, (rx, ry, rz)

    def _update(self, context, state):
        f, w = self._means(context)
        x = self._state.Eval(context)
        state.get_mutable_discrete_state(self._x).set_value(
            np.r_[context.get_time(), x[0:4], x[10:13], f, w]
        )


def _rotate_inverse(q, v):
    """``R(q)^T v`` for a unit quaternion ``q`` (w, x, y, z) and a 3-vector ``v`` (floats)."""
    w, x, y, z = q
    v0, v1, v2 = v
    # t = 2 (q_vec x v) for the conjugate: R^T v = v - w t + q_vec x t, with t = 2 (q_vec x v).
    t0 = 2.0 * (y * v2 - z * v1)
    t1 = 2.0 * (z * v0 - x * v2)
    t2 = 2.0 * (x * v1 - y * v0)
    return (
        v0 - w * t0 + (y * t2 - z * t1),
        v1 - w * t1 + (z * t0 - x * t2),
        v2 - w * t2 + (x * t1 - y * t0),
    )


def AddImu(builder: DiagramBuilder, *, plant, body, params: ImuParams, seed: int = 0) -> ImuNoise:
    """Adds ``imu_sensors`` (:class:`ImuSensors`) and ``imu`` (:class:`ImuNoise`), connected.

    Args:
        builder: the builder holding ``plant``.
        plant: the (finalised) MultibodyPlant.
        body: the vehicle body B, a free body; the sensor frame is B itself (origin at the
            centre of mass).
        params: scenario ``imu``.
        seed: scenario ``random_seed``.

    Returns:
        the ``imu`` system (output ``imu_measurement``).
    """
    sensors = builder.AddSystem(
        ImuSensors(rate_hz=params.rate_hz, gravity_W=plant.gravity_field().gravity_vector())
    )
    sensors.set_name("imu_sensors")
    builder.Connect(plant.get_state_output_port(body.model_instance()), sensors.get_input_port())
    imu = builder.AddSystem(ImuNoise(params=params, seed=seed))
    imu.set_name("imu")
    builder.Connect(
        sensors.GetOutputPort("specific_force"), imu.GetInputPort("specific_force_ideal")
    )
    builder.Connect(sensors.GetOutputPort("angular_rate"), imu.GetInputPort("angular_rate_ideal"))
    return imu
