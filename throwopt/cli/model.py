"""``throwopt model``: print the robot model."""

from __future__ import annotations

import argparse

import numpy as np

from throwopt.jsonio import write_json
from throwopt.robot.model import load_model


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("model", help="print the robot model (joints, limits, masses)")
    parser.add_argument("--urdf", default=None, help="URDF file (default: the agile arm)")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write it as JSON")
    parser.set_defaults(func=run)


def describe(urdf: str | None = None) -> dict:
    model = load_model(urdf)
    pm = model.pin_model
    joints = []
    for i, name in enumerate(model.joint_names):
        joint_id = i + 1
        joints.append(
            {
                "name": name,
                "type": pm.joints[joint_id].shortname(),
                "axis": list(model.joint_axes()[i]),
                "min_q_rad": float(model.min_q_rad[i]),
                "max_q_rad": float(model.max_q_rad[i]),
                "max_dq_rad_s": float(model.max_dq_rad_s[i]),
                "max_tau_nm": float(model.max_tau_nm[i]),
                "actuator": model.actuators[i],
                "can_id": model.arm.can_ids[i] if i < len(model.arm.can_ids) else None,
                "child_mass_kg": float(pm.inertias[joint_id].mass),
            }
        )
    return {
        "urdf": str(model.urdf_path),
        "total_mass_kg": model.total_mass_kg,
        "base_mass_kg": float(pm.inertias[0].mass),
        "segment_lengths_m": list(model.segment_lengths_m()),
        "ball_frame": model.arm.ball_frame,
        "fingertip_frame": model.arm.fingertip_frame,
        "ball_mass_kg": model.arm.ball_mass_kg,
        "shoulder_height_m": model.arm.shoulder_height_m,
        "joints": joints,
    }


def run(args: argparse.Namespace) -> int:
    info = describe(args.urdf)
    print(f"URDF: {info['urdf']}")
    print(f"total mass {info['total_mass_kg']:.3f} kg (fixed base {info['base_mass_kg']:.3f} kg)")
    lengths = [f"{x * 1000:.1f}" for x in info["segment_lengths_m"]]
    print(f"segment lengths (joint to joint, last to fingertip) [mm]: {', '.join(lengths)}")
    header = f"{'joint':16} {'type':14} {'axis':>14} {'q range [rad]':>17} {'dq [rad/s]':>10} {'tau [Nm]':>8} {'actuator':>8} {'mass [kg]':>9}"
    print(header)
    for j in info["joints"]:
        axis = np.array2string(np.array(j["axis"]), precision=0, separator=",")
        print(
            f"{j['name']:16} {j['type']:14} {axis:>14} "
            f"{j['min_q_rad']:+7.3f}..{j['max_q_rad']:+7.3f} {j['max_dq_rad_s']:10.2f} "
            f"{j['max_tau_nm']:8.1f} {j['actuator'] or '-':>8} {j['child_mass_kg']:9.3f}"
        )
    write_json(args.json, info)
    return 0
