"""The vehicle's energy from Drake, evaluated offline on a run's logged states.

The hot loop is untouched: :func:`vehicle_energies` rebuilds the run's ``MultibodyPlant`` from
its ``scenario.yaml`` (same SDF, mass, inertia; ``hapticnav.systems.quadrotor.AddQuadrotorPlant``),
sets each logged free-body state in a plant context and asks Drake for
``MultibodyPlant.CalcKineticEnergy`` and ``CalcPotentialEnergy`` (gravity; the room is welded).
It also returns the rotor geometry (positions in the body frame and signed drag-moment ratios,
read from the plant's ``rotor_i`` frames as the builder's ``Propeller`` does) that the rotor
power of :func:`hapticnav.energy.powers.rotor_power` needs.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from hapticnav.systems.quadrotor import ROTOR_SPIN_SIGNS, AddQuadrotorPlant


def vehicle_energies(scenario, vehicle_states: np.ndarray):
    """Returns ``(kinetic (N,), potential (N,), rotor_positions_B (4, 3), moment_ratios (4,))``.

    Args:
        scenario: the run's scenario (``load_scenario(run_dir / "scenario.yaml")``).
        vehicle_states: (N, 13) logged ``plant.vehicle_state`` rows ``[q_wxyz, p, w, v]``.
    """
    builder = DiagramBuilder()
    handles = AddQuadrotorPlant(builder, scenario)
    plant, instance = handles.plant, handles.model_instance
    context = plant.CreateDefaultContext()
    x = np.asarray(vehicle_states, float)
    ke = np.empty(len(x))
    pe = np.empty(len(x))
    for i, row in enumerate(x):
        q = row[:7].copy()
        q[:4] /= np.linalg.norm(q[:4])
        plant.SetPositionsAndVelocities(context, instance, np.concatenate([q, row[7:13]]))
        ke[i] = plant.CalcKineticEnergy(context)
        pe[i] = plant.CalcPotentialEnergy(context)
    rotors = np.array(
        [
            plant.GetFrameByName(f"rotor_{i}", instance).GetFixedPoseInBodyFrame().translation()
            for i in range(4)
        ]
    )
    ratios = np.array([s * scenario.vehicle.moment_ratio_m for s in ROTOR_SPIN_SIGNS])
    return ke, pe, rotors, ratios
