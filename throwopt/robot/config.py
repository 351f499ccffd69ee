"""The arm's assumed figures that are not in the URDF, in one table.

Figures marked *paper* come from the original system's description; *assumed* ones are ours
(``robot/urdf/README.md`` lists every figure of the arm with its source). Replace them here when
the robot is measured.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_URDF = REPO_ROOT / "robot" / "urdf" / "agile_arm.urdf"

GRAVITY_MPS2 = 9.81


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
    """

    shoulder_height_m: float = 1.2
    ball_mass_kg: float = 0.06
    ball_radius_m: float = 0.034
    ball_frame: str = "ball"
    fingertip_frame: str = "fingertip"
    pocket_normal_local: tuple[float, float, float] = (1.0, 0.0, 0.0)
    can_ids: tuple[int, ...] = (1, 2, 3, 4)


DEFAULT_ARM = ArmConfig()
