"""The scenario: one YAML file loaded into typed dataclasses.

As Drake's ``examples/hardware_sim``: every field has a comment and a default (the paper's number
where the paper gives one), the file is read into the dataclasses by Drake's typed YAML reader
(``pydrake.common.yaml``) and the resolved scenario is written back with ``yaml_dump_typed``.

The text is parsed once, by :func:`hapticnav.common.yaml12.yaml_load` (YAML 1.2 numbers, no key
twice, a ``!Tag`` as Drake's ``_tag`` key), into the plain data Drake's reader takes. Before
Drake reads it, :func:`load_scenario` walks that data against the schema (unknown keys, wrong
types, named by their dotted path) and after it :meth:`Scenario.validate` checks the values
(positive rates, masses and sizes, files that exist, obstacles inside the room). Every problem is
a :class:`ConfigError` whose one-line message names the dotted field, the bad value and what is
allowed.

Paths (``package://hapticnav/...`` or relative to the scenario file) are resolved by
:func:`resolve_path`.
"""

import copy
import dataclasses
import math
import types
import typing
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import pydrake.common.yaml as drake_yaml
import yaml
from pydrake.common.yaml import yaml_dump_typed
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from hapticnav.common.errors import (
    ConfigError,
    check,
    check_bool,
    check_choice,
    check_fields,
    check_finite,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
    check_positive_vector,
    check_range,
    check_vector,
    dotted,
    fail,
)
from hapticnav.common.yaml12 import TAG_KEY, yaml_load
from hapticnav.config.resources import DEFAULT_SCENARIO, resolve_path
from hapticnav.health.params import Fault, HealthParams, validate_faults
from hapticnav.odometry.params import ImuParams, OdometryParams
from hapticnav.perception.camera_model import CameraParams
from hapticnav.perception.params import PerceptionParams
from hapticnav.teleop.channel import MAX_LATENCY_PERIODS, ChannelParams
from hapticnav.teleop.forcefield import VisionForceParams
from hapticnav.teleop.haptic import HapticDeviceParams, MasterParams, check_substep_rates
from hapticnav.teleop.operator_model import (
    PILOTED_MAX_EXTENSION_S,
    PILOTED_UNTIL_PULL_N,
    OperatorParams,
    OperatorSegment,
)
from hapticnav.teleop.safety import SafetyParams
from hapticnav.teleop.tank import PassivityParams
from hapticnav.teleop.virtual_slave import VirtualSlaveParams
from hapticnav.viz.params import ViewerParams

# --------------------------------------------------------------------------------------------
# The world: room, obstacles, target.


@dataclass
class Room:
    """The indoor room (paper, Experiments: a 7 x 9 m capture area); floor at z = 0, centred."""

    # Inner size [x, y, z] in m. Paper: a 7 x 9 m^2 capture area; 3 m ceiling (our choice).
    size_m: list[float] = field(default_factory=lambda: [9.0, 7.0, 3.0])
    # Wall (and ceiling) thickness in m.
    wall_thickness_m: float = 0.1
    # Wall texture image (low contrast, few corners): package:// or relative to the scenario.
    wall_texture: str = "package://hapticnav/models/textures/wall.png"
    # Floor texture image.
    floor_texture: str = "package://hapticnav/models/textures/floor.png"
    # Whether to build the ceiling (the forward camera rarely sees it).
    ceiling: bool = True

    def validate(self, prefix: str = "room") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_positive_vector(dotted(prefix, "size_m"), self.size_m, 3)
        check_positive(dotted(prefix, "wall_thickness_m"), self.wall_thickness_m)
        check_bool(dotted(prefix, "ceiling"), self.ceiling)


@dataclass
class ObstacleBase:
    """What every obstacle has: a textured solid welded to the world (collision + visual +
    perception geometry). The shapes are :class:`Box` and :class:`Cylinder`; in YAML the shape
    is the obstacle's tag (``- !Box {...}``, ``- !Cylinder {...}``)."""

    # The shape's name ("box", "cylinder"); set by the class, not a YAML field.
    shape: ClassVar[str] = ""
    # Unique name (used for geometry names and metrics).
    name: str = "obstacle"
    # Position of the obstacle's centre in W, m.
    position_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    # Orientation as roll, pitch, yaw in degrees (Drake's RollPitchYaw).
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Texture image (must carry corner structure for Shi-Tomasi).
    texture: str = "package://hapticnav/models/textures/box_obstacle.png"
    # Diffuse colour for the illustration (Meshcat) role, RGBA in [0, 1].
    color_rgba: list[float] = field(default_factory=lambda: [0.8, 0.5, 0.2, 1.0])

    def validate(self, prefix: str) -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_vector(dotted(prefix, "position_m"), self.position_m, 3)
        check_vector(dotted(prefix, "rpy_deg"), self.rpy_deg, 3)
        check_vector(dotted(prefix, "color_rgba"), self.color_rgba, 4)
        for j, c in enumerate(self.color_rgba):
            check_range(f"{dotted(prefix, 'color_rgba')}[{j}]", c, 0.0, 1.0)


@dataclass
class Box(ObstacleBase):
    """A box obstacle (YAML ``- !Box {name, size_m, position_m, ...}``; the untagged default)."""

    shape: ClassVar[str] = "box"
    # Size [x, y, z] in m, in the obstacle's frame.
    size_m: list[float] = field(default_factory=lambda: [0.8, 0.8, 2.0])

    def validate(self, prefix: str) -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        super().validate(prefix)
        check_positive_vector(dotted(prefix, "size_m"), self.size_m, 3)


@dataclass
class Cylinder(ObstacleBase):
    """A cylinder obstacle, its axis along its local z (YAML ``- !Cylinder {name, radius_m,
    length_m, position_m, ...}``)."""

    shape: ClassVar[str] = "cylinder"
    # Radius in m.
    radius_m: float = 0.3
    # Length along the axis in m.
    length_m: float = 2.4

    def validate(self, prefix: str) -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        super().validate(prefix)
        check_fields(check_positive, prefix, self, ("radius_m", "length_m"))


#: An obstacle of the scenario: a :class:`Box` or a :class:`Cylinder`.
Obstacle = Box | Cylinder


@dataclass
class Target:
    """The target image on a wall (paper: the AIRobots logo; here our own emblem)."""

    # Whether the room has a target at all.
    enabled: bool = True
    # Target image file.
    image: str = "package://hapticnav/models/textures/target.png"
    # Centre of the image plate in W, m.
    position_m: list[float] = field(default_factory=lambda: [4.49, 0.4, 1.2])
    # Orientation (roll, pitch, yaw) in degrees of the plate; its local +x is the plate normal,
    # pointing into the room (yaw 180 for a plate on the +x wall).
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 180.0])
    # Plate width and height in m.
    size_m: list[float] = field(default_factory=lambda: [0.6, 0.6])

    def validate(self, prefix: str = "target") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_bool(dotted(prefix, "enabled"), self.enabled)
        check_vector(dotted(prefix, "position_m"), self.position_m, 3)
        check_vector(dotted(prefix, "rpy_deg"), self.rpy_deg, 3)
        check_positive_vector(dotted(prefix, "size_m"), self.size_m, 2)


# --------------------------------------------------------------------------------------------
# The vehicle and its low-level controller.


@dataclass
class Vehicle:
    """The quadrotor (paper, Experiments: AscTec Pelican, 50 x 50 x 20 cm, 0.75 kg)."""

    # Model file (SDF): one body "base_link", frames rotor_0..rotor_3 and camera_optical.
    model: str = "package://hapticnav/models/quadrotor/pelican.sdf"
    # Mass in kg; overrides the model file's base_link mass (paper, Experiments: 750 g;
    # maximum payload 500 g).
    mass_kg: float = 0.75
    # Principal moments of inertia [Ixx, Iyy, Izz] about the centre of mass in kg m^2;
    # override the model file's (defaults: hub + four motor masses, see pelican.sdf).
    inertia_kg_m2: list[float] = field(default_factory=lambda: [0.00784, 0.00784, 0.01492])
    # Rotor drag moment per unit thrust in m (Drake QuadrotorPlant's kM / kF); typical of a
    # 10-inch propeller: 0.016 m.
    moment_ratio_m: float = 0.016
    # Maximum total thrust over weight; each rotor saturates at ratio * m g / 4 (Pelican-like
    # thrust-to-weight of about 2).
    thrust_to_weight: float = 2.0
    # Initial position of the centre of mass in W, m (on the floor: z = half the box height).
    initial_position_m: list[float] = field(default_factory=lambda: [-3.5, 0.0, 0.1])
    # Initial (and held) yaw in degrees.
    initial_yaw_deg: float = 0.0

    def validate(self, prefix: str = "vehicle") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_range(dotted(prefix, "mass_kg"), self.mass_kg, 1e-3, 100.0)
        check_positive_vector(dotted(prefix, "inertia_kg_m2"), self.inertia_kg_m2, 3)
        a, b, c = self.inertia_kg_m2
        check(
            a + b >= c and b + c >= a and a + c >= b,
            dotted(prefix, "inertia_kg_m2"),
            self.inertia_kg_m2,
            "principal moments that satisfy the triangle inequality (Ixx + Iyy >= Izz, ...)",
        )
        check_nonnegative(dotted(prefix, "moment_ratio_m"), self.moment_ratio_m)
        check_range(dotted(prefix, "thrust_to_weight"), self.thrust_to_weight, 1.05, 10.0)
        check_vector(dotted(prefix, "initial_position_m"), self.initial_position_m, 3)
        check_finite(dotted(prefix, "initial_yaw_deg"), self.initial_yaw_deg)


@dataclass
class PlantParams:
    """The discrete MultibodyPlant."""

    # Drake's MultibodyPlantConfig (AddMultibodyPlant): the time step (1 ms: the plant at
    # 1 kHz), the contact model and the discrete solver's approximation. The defaults are
    # point contact with SAP; the remaining fields are Drake's defaults.
    multibody: MultibodyPlantConfig = field(
        default_factory=lambda: MultibodyPlantConfig(
            time_step=0.001, contact_model="point", discrete_contact_approximation="sap"
        )
    )
    # Point-contact stiffness in N/m for vehicle/world contact (penalty of the discrete solver).
    contact_stiffness_N_per_m: float = 2.0e4
    # Hunt-Crossley dissipation in s/m.
    contact_dissipation_s_per_m: float = 1.0
    # true: a vehicle that waits on the floor starts where it rests on its contact at the
    # ground idle thrust (hapticnav.systems.quadrotor.contact_sag_m), as one standing on its
    # legs does. false (the default): at its resting height, from which the discrete contact
    # settles over the first 0.5 s (0.86 mm), an acceleration the IMU measures and the camera
    # does not see (docs/vehicle.md, "The flight controller": why it is not the default).
    start_settled: bool = False

    @property
    def rate_hz(self) -> float:
        """The plant's update rate, ``1 / multibody.time_step``, Hz."""
        return 1.0 / self.multibody.time_step

    def validate(self, prefix: str = "plant") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        config, where = self.multibody, dotted(prefix, "multibody")
        check_positive(dotted(where, "time_step"), config.time_step)
        check_choice(dotted(where, "contact_model"), config.contact_model, CONTACT_MODELS)
        check_choice(
            dotted(where, "discrete_contact_approximation"),
            config.discrete_contact_approximation,
            DISCRETE_CONTACT_APPROXIMATIONS,
        )
        check_fields(check_positive, where, config, ("penetration_allowance", "stiction_tolerance"))
        check_positive(dotted(prefix, "contact_stiffness_N_per_m"), self.contact_stiffness_N_per_m)
        dissipation = self.contact_dissipation_s_per_m
        check_nonnegative(dotted(prefix, "contact_dissipation_s_per_m"), dissipation)


@dataclass
class LowLevelControllerParams:
    """Position loop -> attitude + collective thrust -> rotor thrusts (as the AscTec autopilot)."""

    # Update rate in Hz (default 500 Hz).
    rate_hz: float = 500.0
    # Position-loop natural frequency in rad/s (per axis).
    position_natural_frequency_rad_per_s: float = 2.5
    # Position-loop damping ratio.
    position_damping_ratio: float = 0.9
    # Attitude-loop natural frequency in rad/s.
    attitude_natural_frequency_rad_per_s: float = 20.0
    # Attitude-loop damping ratio.
    attitude_damping_ratio: float = 0.9
    # Maximum tilt of the thrust direction from vertical, degrees.
    max_tilt_deg: float = 30.0
    # Integral time T_i of the position loop, s: the integral k_p / T_i int (x_v - x_r) dt
    # learns a steady force the PD loop leaves an error to (a tilt error of the attitude
    # estimate misdirects the thrust), which the coupling would feel as a pull on the virtual
    # slave and, inside the target's safety distance where no field holds the slave, moves it
    # on (hapticnav.control.flight.PositionIntegral; docs/vehicle.md). .inf: a PD loop.
    position_integral_time_s: float = 2.0
    # A component of the position error is integrated only while within this band, m: a
    # steady force's error is centimetres (a 1 deg tilt error: 2.7 cm), a transient's larger.
    position_integral_band_m: float = 0.1
    # Each component of the integral term is clamped to this, m/s^2 (no wind-up; 1 m/s^2 is
    # a 6 deg tilt).
    position_integral_max_m_per_s2: float = 1.0
    # While the reference and the estimate rest on the floor (both at most
    # hapticnav.control.flight.GROUND_MARGIN_M above the vehicle's resting height), the
    # rotors all idle at this fraction of their hover thrust: the floor carries the rest of the
    # weight and holds the attitude, as a flight stack idles its rotors on the ground. A
    # vehicle hovering at its contact point instead follows its estimate's errors, which the
    # camera cannot see there (a few mm of climb look like a pitch), and the EKF learns that
    # creep as an accelerometer bias.
    # Below 1 the contact's compliance takes the load (0.8 mm at 0.9 with the default
    # plant); 1 hovers on the floor.
    ground_idle_thrust_fraction: float = 0.9
    # Coupling stiffness K_c in N/m of F_c = K_c (x_r - x_v) + B_c (v_r - v_v).
    coupling_stiffness_N_per_m: float = 5.0
    # Coupling damping B_c in N s/m.
    coupling_damping_N_s_per_m: float = 2.0

    def validate(self, prefix: str = "low_level_controller") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        check_positive(dotted(prefix, "rate_hz"), self.rate_hz)
        names = (
            "position_natural_frequency_rad_per_s",
            "position_damping_ratio",
            "attitude_natural_frequency_rad_per_s",
            "attitude_damping_ratio",
        )
        check_fields(check_positive, prefix, self, names)
        check_range(dotted(prefix, "max_tilt_deg"), self.max_tilt_deg, 1.0, 80.0)
        fraction = self.ground_idle_thrust_fraction
        check_range(dotted(prefix, "ground_idle_thrust_fraction"), fraction, 0.0, 1.0)
        # The error's cubic s^3 + k_d s^2 + k_p s + k_p / T_i is stable for T_i > 1 / k_d.
        wn, zeta = self.position_natural_frequency_rad_per_s, self.position_damping_ratio
        least = 1.0 / (2.0 * zeta * wn)
        if not (isinstance(self.position_integral_time_s, (int, float))
                and self.position_integral_time_s > least):  # fmt: skip
            raise ConfigError(
                f"{dotted(prefix, 'position_integral_time_s')}: got "
                f"{self.position_integral_time_s!r}; allowed: a number > {least:.3g} s "
                "(1 / (2 position_damping_ratio position_natural_frequency_rad_per_s): a stable "
                "loop), or .inf for none"
            )
        names = (
            "position_integral_band_m",
            "position_integral_max_m_per_s2",
            "coupling_stiffness_N_per_m",
            "coupling_damping_N_s_per_m",
        )
        check_fields(check_nonnegative, prefix, self, names)


# --------------------------------------------------------------------------------------------
# The scripted reference (reference_source: scripted): flights with no operator, the controller
# benchmark loop and the Fig. 2 spiral of the visual odometry.


@dataclass
class ScriptedReferenceParams:
    """Take-off, an elliptic loop through the room at constant speed, landing."""

    # Time on the ground before take-off, s.
    wait_s: float = 1.0
    # Take-off (and landing) duration, s.
    takeoff_s: float = 4.0
    # Flight altitude, m.
    altitude_m: float = 1.0
    # Centre of the loop [x, y] in W, m.
    loop_center_m: list[float] = field(default_factory=lambda: [0.0, 0.0])
    # Semi-axes of the elliptic loop [a_x, b_y], m.
    loop_semi_axes_m: list[float] = field(default_factory=lambda: [3.0, 2.6])
    # Cruise speed along the loop, m/s.
    loop_speed_m_per_s: float = 0.5
    # Fraction of the loop time spent accelerating (and as much decelerating).
    loop_ramp_fraction: float = 0.1
    # Duration of the transits between the take-off point and the loop, s.
    transit_s: float = 3.0
    # The path: "loop" (take-off, the elliptic loop, landing) or "spiral" (take-off straight
    # up, the closed spiral of the paper's Fig. 2 from the hover point back to it, hover;
    # hapticnav.control.trajectory.ScriptedSpiral). The spiral uses wait_s, takeoff_s,
    # altitude_m and
    # the spiral_* fields.
    path: str = "loop"
    # Length of the closed path from the start pose back to it, m (paper, Fig. 2: 11.3 m):
    # take-off + spiral + landing with spiral_land, else the spiral from the hover point.
    spiral_length_m: float = 11.3
    # Land back on the start position after the spiral (start pose = end pose), else hover
    # at the hover point (the spiral's start and end).
    spiral_land: bool = True
    # Number of turns of the spiral.
    spiral_turns: float = 2.0
    # Climb of the spiral at its middle, m.
    spiral_height_m: float = 0.4
    # Duration of the spiral (minimum-jerk timing), s.
    spiral_duration_s: float = 45.0

    def validate(self, prefix: str = "scripted_reference") -> None:
        """Checks every value that needs no other section; raises ConfigError naming
        ``prefix.field``."""
        check_nonnegative(dotted(prefix, "wait_s"), self.wait_s)
        check_fields(check_positive, prefix, self, ("takeoff_s", "transit_s"))
        check_finite(dotted(prefix, "altitude_m"), self.altitude_m)
        check_vector(dotted(prefix, "loop_center_m"), self.loop_center_m, 2)
        check_positive_vector(dotted(prefix, "loop_semi_axes_m"), self.loop_semi_axes_m, 2)
        check_positive(dotted(prefix, "loop_speed_m_per_s"), self.loop_speed_m_per_s)
        check_range(dotted(prefix, "loop_ramp_fraction"), self.loop_ramp_fraction, 0.0, 0.5)
        check_choice(dotted(prefix, "path"), self.path, ("loop", "spiral"))
        check_bool(dotted(prefix, "spiral_land"), self.spiral_land)
        check_positive(dotted(prefix, "spiral_turns"), self.spiral_turns)
        check_nonnegative(dotted(prefix, "spiral_height_m"), self.spiral_height_m)
        check_positive(dotted(prefix, "spiral_duration_s"), self.spiral_duration_s)


# --------------------------------------------------------------------------------------------
# Outputs.


@dataclass
class LoggingParams:
    """What a run writes."""

    # Sample rate of the logged signals in Hz.
    rate_hz: float = 100.0
    # Rate of the clearance monitor (signed distances from SceneGraph) in Hz.
    clearance_rate_hz: float = 100.0
    # Distances beyond this are not computed (reported as this value), m.
    clearance_max_distance_m: float = 3.0
    # Write PNG plots.
    plots: bool = True
    # Keep every camera image (JPEG, in the run folder's camera/, 40-60 kB each; held in
    # memory until the run ends): `hapticnav export --images` puts them in the MCAP file. Only
    # with a camera (map_source: perception or odometry.pose_source: visual_odometry).
    camera_images: bool = False

    def validate(self, prefix: str = "logging") -> None:
        """Checks every value; raises ConfigError naming ``prefix.field``."""
        names = ("rate_hz", "clearance_rate_hz", "clearance_max_distance_m")
        check_fields(check_positive, prefix, self, names)
        check_bool(dotted(prefix, "plots"), self.plots)
        check_bool(dotted(prefix, "camera_images"), self.camera_images)


#: The plant's contact models: point contact for every pair (the default), or hydroelastic
#: where both geometries have hydroelastic properties (ours have none, so point).
CONTACT_MODELS = ("point", "hydroelastic_with_fallback")
#: Drake's discrete contact solvers (MultibodyPlantConfig.discrete_contact_approximation).
DISCRETE_CONTACT_APPROXIMATIONS = ("sap", "tamsi", "similar", "lagged")


def validate_simulator_config(config: SimulatorConfig, prefix: str = "simulator") -> None:
    """Checks Drake's ``SimulatorConfig`` (a Drake class, so it cannot own ``validate``);
    raises ConfigError naming ``prefix.field``."""
    schemes = GetIntegrationSchemes()
    check_choice(dotted(prefix, "integration_scheme"), config.integration_scheme, schemes)
    check_fields(check_positive, prefix, config, ("max_step_size", "accuracy"))
    start = config.start_time
    check(start == 0.0, dotted(prefix, "start_time"), start, "0 (a run starts at t = 0)")
    check_nonnegative(dotted(prefix, "target_realtime_rate"), config.target_realtime_rate)
    names = ("use_error_control", "publish_every_time_step")
    check_fields(check_bool, prefix, config, names)


def paper_obstacles() -> list[Obstacle]:
    """The default room's obstacles (the paper's experiment): a textured box and a cylinder."""
    return [
        Box(
            name="box_obstacle",
            size_m=[0.8, 0.8, 2.0],
            position_m=[0.0, -1.5, 1.0],
            texture="package://hapticnav/models/textures/box_obstacle.png",
            color_rgba=[0.85, 0.45, 0.15, 1.0],
        ),
        Cylinder(
            name="cylinder",
            radius_m=0.3,
            length_m=2.4,
            position_m=[2.0, 0.25, 1.2],
            texture="package://hapticnav/models/textures/cylinder_obstacle.png",
            color_rgba=[0.2, 0.55, 0.85, 1.0],
        ),
    ]


def paper_operator_segments() -> list[OperatorSegment]:
    """The paper's four periods in the default room (``scenarios/default.yaml`` explains each):
    take-off, the shared inspection, hands off, piloted towards the target (from 40.5 s on for
    as long as the target's pull is under :data:`PILOTED_UNTIL_PULL_N`, at most
    :data:`PILOTED_MAX_EXTENSION_S`); the field alone after that."""

    def seg(t0, t1, p_des, hand_on=True, **goal):
        return OperatorSegment(
            t_start_s=t0,
            t_end_s=t1,
            hand_on=hand_on,
            haptic_on=hand_on,
            p_des_start_m=list(p_des),
            p_des_end_m=list(p_des),
            **goal,
        )

    return [
        seg(0.5, 4.0, [0.0, 0.0, 0.026]),
        seg(4.0, 9.0, [0.0, -0.024, 0.0]),
        seg(9.0, 15.0, [0.024, 0.0, 0.0]),
        seg(15.0, 25.0, [0.0, 0.028, 0.0]),
        seg(25.0, 29.5, [0.012, 0.0, 0.0]),
        seg(29.5, 33.0, [0.0, 0.0, 0.0], hand_on=False),
        seg(
            33.0,
            40.5,
            [0.0168, -0.0157, 0.0],
            until_pull_N=PILOTED_UNTIL_PULL_N,
            max_extension_s=PILOTED_MAX_EXTENSION_S,
        ),
    ]


#: A scenario's camera differs from ``CameraParams()`` (whose delays are 0, for systems wired
#: by hand) in its two delays: the image of each capture instant t_k is output 18 ms later,
#: rendered meanwhile in the camera's worker process, and the perception of it is published
#: 1 + 12 ms after that, processed meanwhile in the perception's worker process. The results
#: are the one-process loop's, later; the loop overlaps the render and the perception. The
#: 31 ms fit in the paper's 30 Hz period; a faster camera needs shorter delays (its validation
#: says how much). Only the sum matters to the results (the publish instant); the split gives
#: the render the larger share because its wall time is the longer of the two when the loop
#: loads the cores, so the simulation waits less for its workers.
#: The diagram builder wires the perception to read each image when it is out.
SCENARIO_CAMERA = {"render_delay_s": 0.018, "perception_delay_s": 0.012}


@dataclass
class Scenario:
    """Everything a run needs. Defaults reproduce the paper where the paper gives a number."""

    # Simulated duration in s (paper, Experiments: 50 s).
    duration_s: float = 50.0
    # Seed of every random process (noise, packet loss).
    random_seed: int = 0
    # Where the vehicle's reference comes from: "teleoperation" (operator -> haptic master ->
    # channel -> virtual slave, the paper's Fig. 9) or "scripted" (take-off, loop, landing).
    reference_source: str = "teleoperation"
    # The map the vision force reads: "ground_truth" (the scenario's obstacles voxelised into
    # OBSTACLE cubes and the target cube; the oracle for tests and ablations) or "perception"
    # (the onboard camera's images through the perception block: the paper's system).
    map_source: str = "perception"
    # The room.
    room: Room = field(default_factory=Room)
    # Obstacles welded to the world, each a !Box or a !Cylinder (default: the paper room's box
    # and cylinder).
    obstacles: list[Box | Cylinder] = field(default_factory=lambda: paper_obstacles())
    # The target image on a wall (default: on the +x wall, 1 m square).
    target: Target = field(
        default_factory=lambda: Target(position_m=[4.49, 0.7, 1.2], size_m=[1.0, 1.0])
    )
    # The vehicle.
    vehicle: Vehicle = field(default_factory=Vehicle)
    # The discrete MultibodyPlant.
    plant: PlantParams = field(default_factory=PlantParams)
    # The low-level controller.
    low_level_controller: LowLevelControllerParams = field(default_factory=LowLevelControllerParams)
    # The scripted reference (reference_source: scripted).
    scripted_reference: ScriptedReferenceParams = field(default_factory=ScriptedReferenceParams)
    # The scripted human operator (reference_source: teleoperation); default: the paper's four
    # periods in the default room (paper_operator_segments).
    operator: OperatorParams = field(
        default_factory=lambda: OperatorParams(segments=paper_operator_segments())
    )
    # The haptic master device (Omega.6-like).
    haptic_device: HapticDeviceParams = field(default_factory=HapticDeviceParams)
    # The master controller: v* = alpha p_m, f_f = k_f (v_v / alpha - p_m).
    master: MasterParams = field(default_factory=MasterParams)
    # The master <-> slave link (delay, jitter, loss).
    channel: ChannelParams = field(default_factory=ChannelParams)
    # The virtual slave, eq. (2). Its initial position is the vehicle's (the field is ignored).
    virtual_slave: VirtualSlaveParams = field(default_factory=VirtualSlaveParams)
    # The passivity supervisor (energy tank).
    passivity: PassivityParams = field(default_factory=PassivityParams)
    # The virtual force field, eq. (1).
    vision_force: VisionForceParams = field(default_factory=VisionForceParams)
    # The safety layer: a passive velocity limit of the virtual slave towards the nearest
    # mapped obstacles and the room's walls (geofence); enabled: false is the paper's pure
    # eq. (1).
    safety: SafetyParams = field(default_factory=SafetyParams)
    # The vehicle's forward camera (map_source: perception; paper: 752 x 480 px, 71 x 49 deg),
    # rendered and perceived in worker processes (SCENARIO_CAMERA).
    camera: CameraParams = field(default_factory=lambda: CameraParams(**SCENARIO_CAMERA))
    # The perception pipeline: keyframes, matching, triangulation, the occupancy map (its
    # cube size is also the ground-truth map's) and the target. Its rate is camera.rate_hz.
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    # The IMU on the vehicle body (period means of the specific force and rate + noise; MEMS).
    imu: ImuParams = field(default_factory=ImuParams)
    # The odometry: the EKF fusing the IMU with a pose source (mocap, noisy truth, visual
    # odometry) and what the controller, vision force and perception read (feedback).
    odometry: OdometryParams = field(default_factory=OdometryParams)
    # The simulator: Drake's SimulatorConfig (integrator, step, accuracy, target real-time
    # rate; ApplySimulatorConfig). Its defaults are Drake's Simulator's own; --realtime and a
    # live session set the real-time rate on top of it.
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)
    # Logging and outputs.
    logging: LoggingParams = field(default_factory=LoggingParams)
    # The Meshcat scene and its recording (meshcat.html in the run folder).
    viewer: ViewerParams = field(default_factory=ViewerParams)
    # The health monitors' thresholds: a run that goes wrong stops with a named cause
    # (hapticnav.health.params; docs/faults.md).
    health: HealthParams = field(default_factory=HealthParams)
    # Injected faults, each {kind, t_start_s, t_end_s, ...} (hapticnav.health.params.Fault;
    # docs/faults.md; kind required, a field of another kind refused): camera_blackout,
    # camera_freeze, pose_dropout, imu_bias_step, channel_blackout, delay_spike
    # (extra_delay_s), operator_release. Default: none.
    faults: list[Fault] = field(default_factory=list)

    # Directory the relative paths are resolved against (set by load_scenario; not a YAML field
    # in practice, but harmless if given).
    base_dir: str = ""

    # ----------------------------------------------------------------------------------------
    def path(self, value: str) -> Path:
        """Resolves a model/texture path of this scenario."""
        return resolve_path(value, Path(self.base_dir) if self.base_dir else None)

    def validate(self) -> None:
        """Checks every value; raises ConfigError naming the first bad field.

        Each section checks its own fields (its ``validate(prefix)``); what follows them here
        are the constraints between sections and the files the scenario names.
        """
        check_sizes(len(self.obstacles), len(self.operator.segments), len(self.faults))
        check_positive("duration_s", self.duration_s)
        check_int("random_seed", self.random_seed, 0)
        check_choice("reference_source", self.reference_source, REFERENCE_SOURCES)
        check_choice("map_source", self.map_source, MAP_SOURCES)
        self.health.validate("health")
        validate_simulator_config(self.simulator, "simulator")
        validate_faults(self.faults, "faults")
        for name in _SECTIONS:
            getattr(self, name).validate(name)
        self._check_faults_apply()
        check_substep_rates(self.operator, self.haptic_device, self.master)
        if self.passivity.rate_hz != self.virtual_slave.rate_hz:
            fail(
                "passivity.rate_hz",
                self.passivity.rate_hz,
                f"equal to virtual_slave.rate_hz = {self.virtual_slave.rate_hz!r}",
            )
        vo_latency = self.odometry.visual_odometry.latency_s
        render_delay = self.camera.render_delay_s
        check(
            self.odometry.pose_source != "visual_odometry" or vo_latency > render_delay,
            "odometry.visual_odometry.latency_s",
            vo_latency,
            f"a value > camera.render_delay_s ({render_delay!r} s: the image of a capture is "
            "not there before)",
        )
        has_camera = self.map_source == "perception" or (
            self.odometry.pose_source == "visual_odometry"
        )
        check(
            has_camera or not self.logging.camera_images,
            "logging.camera_images",
            self.logging.camera_images,
            "false without a camera (the camera is built with map_source: perception or "
            "odometry.pose_source: visual_odometry)",
        )
        room = self.room
        self._check_png("room.wall_texture", room.wall_texture)
        self._check_png("room.floor_texture", room.floor_texture)
        names = set()
        for i, ob in enumerate(self.obstacles):
            p = f"obstacles[{i}]"
            check(ob.name not in names, f"{p}.name", ob.name, "a name not used before")
            names.add(ob.name)
            ob.validate(p)
            self._check_png(f"{p}.texture", ob.texture)
            self._check_inside_room(p, ob)
        t = self.target
        if t.enabled:
            self._check_png("target.image", t.image)
            half = [0.5 * s for s in room.size_m]
            for j in range(2):
                check(
                    abs(t.position_m[j]) <= half[j] + 1e-9,
                    f"target.position_m[{j}]",
                    t.position_m[j],
                    f"inside the room, |value| <= {half[j]}",
                )
        self._check_sdf("vehicle.model", self.vehicle.model)
        self._check_vehicle_in_room()
        self._check_plant_rate()
        self._check_scripted_reference()

    def _check_vehicle_in_room(self) -> None:
        p, size = self.vehicle.initial_position_m, self.room.size_m
        for j in range(2):
            limit = 0.5 * size[j] - 0.25
            check(
                abs(p[j]) <= limit,
                f"vehicle.initial_position_m[{j}]",
                p[j],
                f"inside the room, |value| <= {limit}",
            )
        # On the floor or above it (the centre of mass is half the box height above the
        # floor on the ground) and under the ceiling.
        top = size[2] - 0.1
        check(
            0.0 <= p[2] <= top,
            "vehicle.initial_position_m[2]",
            p[2],
            f"inside the room, 0 <= value <= {top:g} (floor to ceiling minus half the "
            "vehicle's height)",
        )

    def _check_plant_rate(self) -> None:
        """The plant is stepped at least as often as the fastest discrete block that drives or
        samples it (the low-level controller's rotor commands, the IMU's samples): a slower
        plant would hold its state across several controller updates."""
        drivers = {"low_level_controller.rate_hz": self.low_level_controller.rate_hz}
        if self.odometry.pose_source != "ground_truth":
            drivers["imu.rate_hz"] = self.imu.rate_hz
        fastest = max(drivers, key=drivers.get)
        step = self.plant.multibody.time_step
        check(
            step <= 1.0 / drivers[fastest] + 1e-12,
            "plant.multibody.time_step",
            step,
            f"<= 1 / {fastest} = {1.0 / drivers[fastest]:g} s (the plant must be at least as "
            "fast as the fastest discrete block that drives or samples it)",
        )

    def _check_scripted_reference(self) -> None:
        r = self.scripted_reference
        high = self.room.size_m[2] - 0.2
        check_range("scripted_reference.altitude_m", r.altitude_m, 0.2, high)
        climb = abs(r.altitude_m - self.vehicle.initial_position_m[2]) if r.spiral_land else 0.0
        check(
            r.spiral_length_m > 2.0 * climb,
            "scripted_reference.spiral_length_m",
            r.spiral_length_m,
            f"a length > take-off + landing ({2.0 * climb:.3f} m)",
        )

    def _check_file(self, field_name: str, value: str) -> None:
        p = self.path(value)
        if not p.is_file():
            raise ConfigError(f"{field_name}: got {value!r} ({p}); allowed: an existing file")

    def _check_faults_apply(self) -> None:
        """Each fault acts on a block this scenario has (no fault is silently ignored)."""
        has_camera = self.map_source == "perception" or (
            self.odometry.pose_source == "visual_odometry"
        )
        needs = {
            "camera_blackout": (has_camera, "a camera (map_source: perception or "
                                "odometry.pose_source: visual_odometry)"),
            "camera_freeze": (has_camera, "a camera (map_source: perception or "
                              "odometry.pose_source: visual_odometry)"),
            "pose_dropout": (self.odometry.pose_source != "ground_truth",
                             "the EKF (odometry.pose_source other than ground_truth)"),
            "imu_bias_step": (self.odometry.pose_source != "ground_truth",
                              "the EKF (odometry.pose_source other than ground_truth)"),
            "channel_blackout": (self.reference_source == "teleoperation",
                                 "the channel (reference_source: teleoperation)"),
            "delay_spike": (self.reference_source == "teleoperation",
                            "the channel (reference_source: teleoperation)"),
            "operator_release": (self.reference_source == "teleoperation",
                                 "the operator (reference_source: teleoperation)"),
        }  # fmt: skip
        for i, f in enumerate(self.faults):
            ok, what = needs[f.kind]
            check(ok, f"faults[{i}].kind", f.kind, f"only in a scenario with {what}")
            if f.kind == "delay_spike":
                # The channel buffers every packet in flight: a spike beyond its buffer would
                # allocate it (MAX_LATENCY_PERIODS slots in all).
                limit = self.channel.max_extra_delay_s()
                check(
                    f.extra_delay_s <= limit,
                    f"faults[{i}].extra_delay_s",
                    f.extra_delay_s,
                    f"0 < value <= {limit:g} s (the channel buffers at most MAX_LATENCY_PERIODS "
                    f"= {MAX_LATENCY_PERIODS} periods of latency at channel.rate_hz = "
                    f"{self.channel.rate_hz:g} Hz, delay_s and jitter_s included)",
                )

    def _check_png(self, field_name: str, value: str) -> None:
        """An existing, readable PNG file (the renderer reads PNG textures only)."""
        self._check_file(field_name, value)
        p = self.path(value)
        try:
            with open(p, "rb") as f:
                head = f.read(24)
        except OSError as e:
            raise ConfigError(f"{field_name}: got {value!r}; not readable ({e})") from None
        ok = head[:8] == _PNG_MAGIC and len(head) == 24 and head[12:16] == b"IHDR"
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        if not ok or width == 0 or height == 0:
            raise ConfigError(
                f"{field_name}: got {value!r} ({p}); allowed: a PNG image (this file is not one)"
            )

    def _check_sdf(self, field_name: str, value: str) -> None:
        """An existing SDFormat file: XML whose root element is <sdf> holding a <model>."""
        self._check_file(field_name, value)
        p = self.path(value)
        try:
            root = ElementTree.parse(p).getroot()
        except (ElementTree.ParseError, OSError, UnicodeDecodeError) as e:
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ConfigError(
                f"{field_name}: got {value!r}; allowed: an SDFormat (.sdf) XML file ({first})"
            ) from None
        if root.tag != "sdf" or root.find("model") is None:
            raise ConfigError(
                f"{field_name}: got {value!r}; allowed: an SDFormat file (root <sdf> with a "
                f"<model>; this one's root is <{root.tag}>)"
            )

    def _check_inside_room(self, prefix: str, ob: Obstacle) -> None:
        # Conservative: the bounding sphere of the obstacle's extent must fit in x, y; the
        # obstacle's footprint may touch the floor.
        if ob.shape == "box":
            half_extent = 0.5 * math.sqrt(sum(s * s for s in ob.size_m))
            half_xy = 0.5 * math.hypot(ob.size_m[0], ob.size_m[1])
        else:
            half_extent = math.hypot(ob.radius_m, 0.5 * ob.length_m)
            half_xy = ob.radius_m
        if all(abs(a) < 1e-9 for a in ob.rpy_deg):
            reach = [half_xy, half_xy]
        else:
            reach = [half_extent, half_extent]
        half_room = [0.5 * s for s in self.room.size_m]
        for j in range(2):
            check(
                abs(ob.position_m[j]) + reach[j] <= half_room[j] + 1e-9,
                f"{prefix}.position_m[{j}]",
                ob.position_m[j],
                f"the obstacle inside the room, |value| <= {half_room[j] - reach[j]:.3f}",
            )
        check_interval(
            f"{prefix}.position_m[2]",
            ob.position_m[2],
            at_least=0.0,
            at_most=self.room.size_m[2],
            note="inside the room",
        )


_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: The largest scenario file (or ``data`` text) read, bytes: 1 MiB. The resolved scenario of
#: MAX_OBSTACLES boxes (a run folder's ``scenario.yaml``) is about 0.2 MiB; larger files take
#: minutes to read (Drake's YAML reader is pure Python: 71 s for 10,000 operator segments,
#: 1.4 MiB, on a loaded 2-core machine).
MAX_SCENARIO_BYTES = 1 << 20
#: The most obstacles a scenario may have. The diagram's build grows with the square of their
#: number: every obstacle is welded to the world, and SceneGraph filters the collisions of each
#: pair of anchored geometries, so each registration costs more than the one before
#: (``RegisterCollisionGeometry``: 10 ms each at 1,000) and the filter holds every pair.
#: Measured, camera map: 1,000 small boxes build in 16 s to 0.5 GB; 3,000 in 139 s to 0.85 GB;
#: 10,000 ran out of memory at 11.4 GB.
MAX_OBSTACLES = 1000
#: The most operator segments a scenario may have (the paper's experiment has four periods; a
#: generated room, six segments).
MAX_OPERATOR_SEGMENTS = 1000
#: The most injected faults a scenario may have (their overlap check compares every pair; the
#: fault matrix injects one or two per run).
MAX_FAULTS = 100


def check_sizes(obstacles: int, segments: int, faults: int = 0) -> None:
    """Raises ConfigError when a scenario has more obstacles, operator segments or faults than
    :data:`MAX_OBSTACLES` / :data:`MAX_OPERATOR_SEGMENTS` / :data:`MAX_FAULTS` (checked on the
    raw YAML, before Drake's reader builds them, and again by :meth:`Scenario.validate`)."""
    if obstacles > MAX_OBSTACLES:
        raise ConfigError(
            f"obstacles: got {obstacles} obstacles; allowed: at most {MAX_OBSTACLES} "
            "(MAX_OBSTACLES: the diagram's build grows with the square of their number)"
        )
    if segments > MAX_OPERATOR_SEGMENTS:
        raise ConfigError(
            f"operator.segments: got {segments} segments; allowed: at most "
            f"{MAX_OPERATOR_SEGMENTS} (MAX_OPERATOR_SEGMENTS)"
        )
    if faults > MAX_FAULTS:
        raise ConfigError(
            f"faults: got {faults} faults; allowed: at most {MAX_FAULTS} (MAX_FAULTS)"
        )


#: Allowed values of Scenario.reference_source.
REFERENCE_SOURCES = ("teleoperation", "scripted")
#: Allowed values of Scenario.map_source.
MAP_SOURCES = ("ground_truth", "perception")
#: The sections of Scenario that check their own fields (``validate(prefix)``), in order.
_SECTIONS = (
    "operator",
    "haptic_device",
    "master",
    "channel",
    "virtual_slave",
    "passivity",
    "vision_force",
    "safety",
    "viewer",
    "camera",
    "perception",
    "imu",
    "odometry",
    "room",
    "target",
    "vehicle",
    "plant",
    "low_level_controller",
    "scripted_reference",
    "logging",
)


# --------------------------------------------------------------------------------------------
# Loading.


def _resolve_field_types(tp, done: set) -> None:
    """Gives every dataclass of the schema ``tp`` (its fields' types, recursively) the resolved
    types of its fields. Drake's YAML reads and writes a dataclass by
    ``dataclasses.fields(cls)[i].type``, which a module under ``from __future__ import
    annotations`` leaves a string that Drake refuses; the resolved type is what the annotation
    names (``typing.get_type_hints``)."""
    for arg in typing.get_args(tp):
        _resolve_field_types(arg, done)
    if not dataclasses.is_dataclass(tp) or tp in done:
        return
    done.add(tp)
    hints = typing.get_type_hints(tp)
    for f in dataclasses.fields(tp):
        f.type = hints[f.name]
        _resolve_field_types(f.type, done)


_resolve_field_types(Scenario, set())


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _shown(data) -> str:
    """``data`` as a message shows it: a tagged mapping with its tag (``!Box {'name': 'a'}``)."""
    if isinstance(data, dict) and TAG_KEY in data:
        fields = {k: v for k, v in data.items() if k != TAG_KEY}
        return f"{data[TAG_KEY]} {fields!r}"
    return repr(data)


def _variant(data, tp, label: str):
    """The member of the union ``tp`` that ``data`` (a mapping, maybe tagged) is."""
    members = typing.get_args(tp)
    tags = [f"!{_type_name(m)}" for m in members]
    if isinstance(data, dict) and TAG_KEY in data:
        for member, tag in zip(members, tags, strict=True):
            if tag == data[TAG_KEY]:
                return member
        raise ConfigError(f"{label}: got tag {data[TAG_KEY]}; allowed: one of {tags}")
    if isinstance(data, dict) and "shape" in data and members and hasattr(members[0], "shape"):
        # An obstacle written with a shape field (`- {shape: box, ...}`): name the tag instead.
        raise ConfigError(
            f"{label}.shape: got {data['shape']!r}; allowed: no shape field, the shape is the "
            f"obstacle's tag: - !Box {{name: ..., size_m: [x, y, z], position_m: [...]}} or "
            f"- !Cylinder {{name: ..., radius_m: ..., length_m: ..., position_m: [...]}}"
        )
    return members[0]  # an untagged mapping is the first variant (Drake's rule)


def _check_schema(data, tp, where: str) -> None:
    """Names the field of plain YAML data (:func:`yaml_load`) that does not fit the schema
    ``tp``: raises the ConfigError ``dotted.field: got ...; allowed: ...`` (Drake's reader says
    what is wrong but not where, and takes some shapes it should not: a mapping for a list)."""
    origin = typing.get_origin(tp)
    label = where or "<scenario>"
    if origin in (typing.Union, types.UnionType):
        tp = _variant(data, tp, label)
        if isinstance(data, dict):
            data = {k: v for k, v in data.items() if k != TAG_KEY}
    if dataclasses.is_dataclass(tp) or hasattr(tp, "__fields__"):  # ours, or a Drake config
        if not isinstance(data, dict):
            raise ConfigError(
                f"{label}: got {_shown(data)}; allowed: a mapping of {_type_name(tp)}"
            )
        if TAG_KEY in data:
            raise ConfigError(
                f"{label}: got tag {data[TAG_KEY]}; allowed: no tag (a tag names the variant of "
                "a union field: an obstacle's !Box or !Cylinder)"
            )
        fields = dataclasses.fields(tp) if dataclasses.is_dataclass(tp) else tp.__fields__
        types_of = {f.name: f.type for f in fields}  # resolved: _resolve_field_types
        for key, value in data.items():
            sub = f"{where}.{key}" if where else str(key)
            if key not in types_of:
                raise ConfigError(f"{sub}: unknown field; allowed: {', '.join(types_of)}")
            _check_schema(value, types_of[key], sub)
        return
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(data, list):
            raise ConfigError(f"{label}: got {_shown(data)}; allowed: a list")
        for i, item in enumerate(data):
            _check_schema(item, item_tp, f"{where}[{i}]")
        return
    if tp is float:
        ok = isinstance(data, (int, float)) and not isinstance(data, bool)
        allowed = "a number"
    elif tp is int:
        ok = isinstance(data, int) and not isinstance(data, bool)
        allowed = "an integer"
    elif tp is bool:
        ok = isinstance(data, bool)
        allowed = "true or false"
    elif tp is str:
        ok = isinstance(data, str)
        allowed = "a string"
    else:
        ok, allowed = True, ""
    if not ok:
        raise ConfigError(f"{label}: got {_shown(data)}; allowed: {allowed}")


#: Drake's typed reader's options, as ``yaml_load_typed`` sets them by default: a field unknown
#: to the schema is refused, a field the YAML leaves out keeps its value.
_DRAKE_OPTIONS = drake_yaml._LoadYamlOptions(
    allow_yaml_with_no_schema=False, allow_schema_with_no_yaml=True, retain_map_defaults=True
)


def _typed(data: dict, defaults: Scenario) -> Scenario:
    """Plain YAML data read into a copy of ``defaults`` by Drake's typed reader: what
    ``yaml_load_typed(schema=Scenario, data=<data as text>, defaults=defaults)`` returns,
    without the text. ``yaml_load_typed`` takes only text (or a file) and parses it with
    PyYAML's pure-Python loader, then hands the parsed document to the function called here;
    the data, read once by :func:`yaml_load`, goes to it directly (``tests/test_scenario_yaml.py``
    checks that both give the same scenarios)."""
    result = copy.deepcopy(defaults)
    drake_yaml._merge_yaml_dict_into_target(
        options=_DRAKE_OPTIONS, yaml_dict=data, target=result, target_schema=Scenario
    )
    return result


def _set_dotted(data: dict, path: str, value) -> None:
    """Sets ``a.b[2].c`` (or ``a.b.2.c``) in nested dicts/lists, creating mappings as needed."""
    parts: list[str | int] = []
    for token in path.replace("]", "").replace("[", ".").split("."):
        if token == "":
            raise ConfigError(f"--set {path}: empty field name")
        parts.append(int(token) if token.isdigit() else token)
    node = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        here = ".".join(str(p) for p in parts[: i + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ConfigError(
                    f"--set {path}: index {part} at {here!r} is out of range; allowed: "
                    f"0 <= index < {size}"
                )
        elif not isinstance(node, dict):
            raise ConfigError(f"--set {path}: {here!r} is not a mapping")
        if last:
            node[part] = value
        else:
            if isinstance(part, str) and part not in node:
                node[part] = {}
            node = node[part]


def parse_overrides(overrides: list[str]) -> list[tuple[str, object]]:
    """Parses ``dotted.field=VALUE`` strings (VALUE is YAML: 1.5, true, [1, 2, 3], text)."""
    result = []
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: allowed form: dotted.field=VALUE")
        key, raw = item.split("=", 1)
        try:
            value = yaml_load(raw) if raw.strip() else ""
        except yaml.YAMLError as e:
            raise ConfigError(f"--set {key}: value {raw!r} is not valid YAML ({e})") from None
        result.append((key.strip(), value))
    return result


def _override_layer(scenario: Scenario, path: str, value) -> dict:
    """The YAML layer that sets ``path`` (``a.b.c``, ``obstacles[0].size_m``) to ``value`` on
    top of ``scenario``: nested mappings (Drake merges them into the scenario), or, below a
    list index, the scenario's whole list with the one entry changed (a YAML list replaces)."""
    top = path.replace("[", ".").split(".")[0]
    layer: dict = {}
    if "[" in path or any(t.isdigit() for t in path.split(".")):
        resolved = yaml_load(yaml_dump_typed(scenario))
        if top in resolved:
            layer[top] = resolved[top]
    _set_dotted(layer, path, value)
    return layer


def _load_layer(layer, defaults: Scenario) -> Scenario:
    """``layer`` (plain YAML data) read by Drake's typed reader on top of ``defaults`` (as
    Drake's ``hardware_sim`` layers a scenario over its defaults), after the walk of
    :func:`_check_schema` has named any field that does not fit."""
    if layer is None:
        layer = {}
    if not isinstance(layer, dict):
        raise ConfigError(f"scenario: got {type(layer).__name__}; allowed: a YAML mapping")
    _check_schema(layer, Scenario, "")
    try:
        return _typed(layer, defaults)
    except (RuntimeError, ValueError, TypeError) as e:
        raise ConfigError(f"scenario: {str(e).splitlines()[0]}") from None


def _read_scenario_text(filename) -> tuple[str, Path]:
    path = Path(filename) if filename is not None else DEFAULT_SCENARIO
    if not path.is_file():
        raise ConfigError(f"scenario: got {str(path)!r}; allowed: an existing YAML file")
    try:
        size = path.stat().st_size
    except OSError as e:
        raise ConfigError(f"scenario: got {str(path)!r}; not readable ({e.strerror})") from None
    _check_text_size(repr(str(path)), size)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ConfigError(
            f"scenario: got {str(path)!r}; allowed: a YAML text file (this one is binary)"
        ) from None
    except OSError as e:
        raise ConfigError(f"scenario: got {str(path)!r}; not readable ({e.strerror})") from None
    if "\x00" in text:
        raise ConfigError(
            f"scenario: got {str(path)!r}; allowed: a YAML text file (this one is binary)"
        )
    return text, path.resolve().parent


def _check_text_size(what: str, size: int) -> None:
    if size > MAX_SCENARIO_BYTES:
        raise ConfigError(
            f"scenario: got {what} of {size} bytes; allowed: at most {MAX_SCENARIO_BYTES} "
            "bytes (MAX_SCENARIO_BYTES, 1 MiB)"
        )


def _raw_sizes(raw) -> tuple[int, int, int]:
    """(obstacles, operator segments, faults) of raw YAML data (0 where absent or not a
    list)."""
    if not isinstance(raw, dict):
        return 0, 0, 0
    operator = raw.get("operator")
    lists = (
        raw.get("obstacles"),
        operator.get("segments") if isinstance(operator, dict) else None,
        raw.get("faults"),
    )
    return tuple(len(x) if isinstance(x, list) else 0 for x in lists)


def load_scenario(
    filename: str | Path | None = None,
    *,
    data: str | None = None,
    overrides: list[str] | None = None,
) -> Scenario:
    """Loads, overrides and validates a scenario.

    The layers, each read by Drake's typed reader on top of the one before (as
    ``yaml_load_typed(..., defaults=...)``: :func:`_typed`): the defaults (:class:`Scenario`),
    the file (or ``data``), each override. The text is parsed once (:func:`yaml_load`); each
    layer's data is walked against the schema first (:func:`_check_schema`), so that a wrong
    field or type is an error naming its dotted path; then every value is validated
    (:meth:`Scenario.validate`).

    Args:
        filename: a YAML file (default: ``scenarios/default.yaml``) unless ``data`` is given.
        data: YAML text instead of a file (relative paths then resolve against the cwd).
        overrides: ``dotted.field=VALUE`` strings applied on top (``--set`` of the CLI).

    A file (or ``data``) larger than :data:`MAX_SCENARIO_BYTES` is refused before it is read,
    and more than :data:`MAX_OBSTACLES` obstacles, :data:`MAX_OPERATOR_SEGMENTS` operator
    segments or :data:`MAX_FAULTS` faults right after the YAML is parsed.

    Raises:
        ConfigError: on an unknown field, a wrong type or a bad value (message names it).
    """
    if data is None:
        text, base_dir = _read_scenario_text(filename)
    else:
        _check_text_size("data", len(data.encode()))
        text, base_dir = data, Path.cwd()
    try:
        raw = yaml_load(text)
    except yaml.YAMLError as e:
        first = str(e).splitlines()[0] if str(e) else "syntax error"
        raise ConfigError(f"scenario: not valid YAML ({first})") from None
    if raw is None:
        # An empty file (or one of comments only) is more likely a mistake than a wish for the
        # defaults; `{}` says that wish.
        where = repr(str(filename if filename is not None else DEFAULT_SCENARIO))
        what = "YAML text" if data is not None else f"scenario file {where}"
        raise ConfigError(
            f"scenario: got an empty {what}; allowed: a YAML mapping of scenario fields "
            "(write {} for every default)"
        )
    check_sizes(*_raw_sizes(raw))  # before Drake's reader builds them
    scenario = _load_layer(raw, Scenario())
    for key, value in parse_overrides(overrides or []):
        scenario = _load_layer(_override_layer(scenario, key, value), scenario)
    if not (raw or {}).get("base_dir"):
        scenario.base_dir = str(base_dir)
    scenario.validate()
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The resolved scenario as YAML (Drake's ``yaml_dump_typed``)."""
    return yaml_dump_typed(scenario)
