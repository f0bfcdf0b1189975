"""The fault blocks on their own: what the consumer reads inside and outside a fault."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.health.faults import POSE_VALID_INDEX, signal_effect
from hapticnav.health.params import Fault
from hapticnav.systems.camera_fault import CameraFault
from hapticnav.systems.signal_fault import SignalFault


def _image(value):
    image = ImageRgba8U(8, 6)
    image.mutable_data[:] = value
    return image


def test_camera_fault_blackout_and_freeze():
    faults = [
        Fault(kind="camera_blackout", t_start_s=1.0, t_end_s=2.0),
        Fault(kind="camera_freeze", t_start_s=3.0, t_end_s=4.0),
    ]
    block = CameraFault(faults=faults, width_px=8, height_px=6, rate_hz=10.0)
    simulator = Simulator(block)
    context = simulator.get_mutable_context()
    port = block.get_input_port()
    out = block.get_output_port()

    def at(t, value):
        # The camera shows ``value`` from just before t on; the block's update at t sees it.
        port.FixValue(context, _image(value))
        simulator.AdvanceTo(t + 1e-3)
        return out.Eval(context).data

    assert (at(0.5, 100)[:, :, :3] == 100).all()  # outside: the camera's image
    black = at(1.5, 100)
    assert (black[:, :, :3] == 0).all() and black.shape == (6, 8, 4)
    assert (at(2.95, 150)[:, :, :3] == 150).all()  # the last image before the freeze
    frozen = at(3.5, 200)
    assert (frozen[:, :, :3] == 150).all()  # the freeze shows it, not the new one
    assert (at(4.0, 210)[:, :, :3] == 210).all()  # back at the fault's end


def test_signal_faults_on_the_pose_the_imu_and_the_hand():
    pose = signal_effect(
        [Fault(kind="pose_dropout", t_start_s=1.0, t_end_s=2.0)], "pose_dropout", 12
    )
    block = SignalFault(effect=pose, name="pose_fault")
    context = block.CreateDefaultContext()
    z = np.arange(12.0)
    z[POSE_VALID_INDEX] = 1.0
    block.get_input_port().FixValue(context, z)
    context.SetTime(1.5)
    y = block.get_output_port().Eval(context)
    assert y[POSE_VALID_INDEX] == 0.0
    np.testing.assert_array_equal(np.delete(y, POSE_VALID_INDEX), np.delete(z, POSE_VALID_INDEX))
    context.SetTime(2.0)
    np.testing.assert_array_equal(block.get_output_port().Eval(context), z)

    bias = Fault(kind="imu_bias_step", t_start_s=0.0, t_end_s=1.0,
                 accel_bias_m_per_s2=[0.5, 0, 0], gyro_bias_rad_per_s=[0, 0, 0.02])  # fmt: skip
    effect = signal_effect([bias], "imu_bias_step", 6)
    np.testing.assert_allclose(effect.apply(0.5, np.ones(6)), [1.5, 1, 1, 1, 1, 1.02])
    hand = signal_effect([Fault(kind="operator_release")], "operator_release", 3)
    np.testing.assert_array_equal(hand.apply(0.5, np.array([1.0, 2.0, 3.0])), np.zeros(3))
