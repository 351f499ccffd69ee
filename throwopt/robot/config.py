"""The arm's assumed figures that are not in the URDF, in one table.

Figures marked *paper* come from the original system's description; *assumed* ones are ours
(``robot/urdf/README.md`` lists every figure of the arm with its source). Replace them here when
the robot is measured.

**Armature.** A URDF carries the links' inertia but not the motors' rotors. A rotor of inertia
``I_r`` behind a gear of ratio ``N`` adds ``N^2 I_r`` to the joint's own diagonal entry of the
mass matrix (the reflected rotor inertia, Pinocchio's ``model.armature``). The AK80's figures are
in :data:`ACTUATOR_FIGURES`; ``docs/ak80.md`` gives their sources.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
#: The agile arm, shipped in the package (a checkout's ``robot/urdf/agile_arm.urdf`` links to it).
DEFAULT_URDF = Path(__file__).resolve().parents[1] / "data" / "robot" / "agile_arm.urdf"

GRAVITY_MPS2 = 9.81


@dataclass(frozen=True, slots=True)
class ActuatorFigures:
    """Figures of one actuator model that the joint's dynamics need.

    Attributes:
        gear_ratio: Reduction from the rotor to the output (``N``).
        rotor_inertia_kgm2: The rotor's inertia about its axis, motor side [kg m^2].
        peak_torque_nm: Peak torque at the output [N m] (the highest torque limit a joint driven
            by it may be given).
        max_speed_rad_s: No-load speed at the output [rad/s] (the highest velocity limit).
    """

    gear_ratio: float
    rotor_inertia_kgm2: float
    peak_torque_nm: float = float("inf")
    max_speed_rad_s: float = float("inf")

    @property
    def armature_kgm2(self) -> float:
        """The rotor's inertia reflected to the output, ``N^2 I_r`` [kg m^2]."""
        return self.gear_ratio**2 * self.rotor_inertia_kgm2


#: AK80 figures per actuator model. AK80-6: ``I_r`` = 6.0719e-5 kg m^2 from DFKI's motor
#: documentation, so 36 I_r = 2.186e-3 kg m^2 at the output. AK80-9: no public figure for its
#: rotor; *assumed* the same rotor (both are the same 21-pole-pair, 0.091 N m/A motor behind a
#: planetary stage), so 81 I_r = 4.918e-3 kg m^2. The gear stages' own inertia is not counted.
#: Peak torque and speed at the output: AK80-6 12 N m, 38.2 rad/s; AK80-9 18 N m, 25.64 rad/s
#: (``docs/ak80.md``; the agile arm's URDF limits).
ACTUATOR_FIGURES: dict[str, ActuatorFigures] = {
    "AK80-6": ActuatorFigures(6.0, 6.0719e-5, peak_torque_nm=12.0, max_speed_rad_s=38.2),
    "AK80-9": ActuatorFigures(9.0, 6.0719e-5, peak_torque_nm=18.0, max_speed_rad_s=25.64),
}


@dataclass(frozen=True, slots=True)
class ArmConfig:
    """Figures of the arm and its ball that the URDF does not carry.

    Attributes:
        shoulder_height_m: Height of the shoulder centre (the URDF origin) above the floor [m]
            (assumed).
        ball_mass_kg: Mass of the rubber ball [kg] (assumed).
        ball_radius_m: Radius of the ball [m] (paper: 68 mm diameter).
        ball_frame: Name of the URDF frame at the held ball's centre.
        fingertip_frame: Name of the URDF frame at the end of the forearm.
        pocket_normal_local: Unit normal of the lacrosse head's pocket, in the ball frame: the
            direction in which the ball leaves the head.
        can_ids: CAN id of each joint's motor, in URDF joint order (assumed).
        motor_directions: Each joint's motor direction, +1 or -1 (mounted reversed), URDF order.
        zero_offsets_rad: Each joint's motor position when the joint is at 0 [rad], URDF order
            (:mod:`throwopt.motors.mounting`; ``throwopt robot zero`` measures them).
        firmware: Each joint's motor firmware table (``throwopt.motors.ak80.FIRMWARE_VERSIONS``),
            URDF order; ``None``: the codec's default for all.
        armature_kgm2: Reflected rotor inertia of each joint, URDF order [kg m^2]. ``None``
            takes it from each joint's actuator (:data:`ACTUATOR_FIGURES`; 0 where the URDF names
            none); give a tuple to use a measured figure, or zeros for the bare URDF.
    """

    shoulder_height_m: float = 1.2
    ball_mass_kg: float = 0.06
    ball_radius_m: float = 0.034
    ball_frame: str = "ball"
    fingertip_frame: str = "fingertip"
    pocket_normal_local: tuple[float, float, float] = (1.0, 0.0, 0.0)
    can_ids: tuple[int, ...] = (1, 2, 3, 4)
    motor_directions: tuple[int, ...] = (1, 1, 1, 1)
    zero_offsets_rad: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    firmware: tuple[str, ...] | None = None
    armature_kgm2: tuple[float, ...] | None = None


DEFAULT_ARM = ArmConfig()
