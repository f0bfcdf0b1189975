"""The ``imu``: Drake's ``Accelerometer`` and ``Gyroscope`` on the vehicle body plus a noise model.

:func:`AddImu` adds three subsystems:

- ``accelerometer``: Drake ``Accelerometer`` on the body B at its origin (the centre of mass),
  gravity ``[0, 0, -9.81]`` m/s^2: the ideal specific force ``R_BW (a_WB - g)`` in B (a
  hovering vehicle reads ``+9.81`` along its z);
- ``gyroscope``: Drake ``Gyroscope`` on B: the ideal angular rate ``w_WB`` expressed in B;
- ``imu``: :class:`ImuNoise`, which adds white noise and a random-walk bias to both.

The EKF (``odometry``) samples ``imu.imu_measurement`` at the IMU rate at the IMU's own
instants ``t_k = k / rate_hz``, so the measurement it reads is the ideal value at ``t_k`` plus the
noise held over ``[t_k, t_(k+1))``.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import Accelerometer, Gyroscope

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

    - ``specific_force_ideal`` (3): the ``accelerometer``'s measurement, m/s^2, in B.
    - ``angular_rate_ideal`` (3): the ``gyroscope``'s measurement, rad/s, in B.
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


def AddImu(builder: DiagramBuilder, *, plant, body, params: ImuParams, seed: int = 0) -> ImuNoise:
    """Adds ``accelerometer``, ``gyroscope`` (Drake) and ``imu`` (:class:`ImuNoise`), connected.

    Args:
        builder: the builder holding ``plant``.
        plant: the (finalised) MultibodyPlant.
        body: the vehicle body B; the sensor frame is B itself (origin at the centre of mass).
        params: scenario ``imu``.
        seed: scenario ``random_seed``.

    Returns:
        the ``imu`` system (output ``imu_measurement``).
    """
    accelerometer = builder.AddSystem(
        Accelerometer(body, RigidTransform(), plant.gravity_field().gravity_vector())
    )
    accelerometer.set_name("accelerometer")
    gyroscope = builder.AddSystem(Gyroscope(body, RigidTransform()))
    gyroscope.set_name("gyroscope")
    c = builder.Connect
    c(plant.get_body_poses_output_port(), accelerometer.get_body_poses_input_port())
    c(
        plant.get_body_spatial_velocities_output_port(),
        accelerometer.get_body_velocities_input_port(),
    )
    c(
        plant.get_body_spatial_accelerations_output_port(),
        accelerometer.get_body_accelerations_input_port(),
    )
    c(plant.get_body_poses_output_port(), gyroscope.get_body_poses_input_port())
    c(plant.get_body_spatial_velocities_output_port(), gyroscope.get_body_velocities_input_port())
    imu = builder.AddSystem(ImuNoise(params=params, seed=seed))
    imu.set_name("imu")
    c(accelerometer.get_measurement_output_port(), imu.GetInputPort("specific_force_ideal"))
    c(gyroscope.get_measurement_output_port(), imu.GetInputPort("angular_rate_ideal"))
    return imu
