"""Limits as a parameter: ``RobotModel.with_limits`` and the tables keyed by the limits.

The expected figures are the AK80 data sheet's (AK80-9: 18 N m, 25.64 rad/s; AK80-6: 12 N m,
38.2 rad/s, rotor 6.0719e-5 kg m^2 behind 9:1 / 6:1), written here, not read from the code.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from throwopt.errors import ModelError
from throwopt.planner.envelope import (
    DEFAULT_ENVELOPE_PATH,
    load_default_envelope,
    load_envelope,
    model_digest,
    urdf_digest,
)
from throwopt.robot.model import RobotModel, load_model

ROTOR_KGM2 = 6.0719e-5


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return load_model()


def test_the_urdf_model_has_its_own_limits(model) -> None:
    assert model.has_urdf_limits
    assert model_digest(model) == urdf_digest(model.urdf_path)
    same = model.with_limits()
    assert same.has_urdf_limits
    np.testing.assert_array_equal(same.max_tau_nm, [18.0, 18.0, 18.0, 12.0])


def test_a_derated_joint(model) -> None:
    derated = model.with_limits(max_tau_nm=(18.0, 18.0, 9.0, 12.0))
    np.testing.assert_array_equal(derated.max_tau_nm, [18.0, 18.0, 9.0, 12.0])
    np.testing.assert_array_equal(derated.max_dq_rad_s, model.max_dq_rad_s)
    np.testing.assert_array_equal(derated.armature_kgm2, model.armature_kgm2)
    assert not derated.has_urdf_limits
    assert model_digest(derated) != model_digest(model)
    # the model it came from is unchanged, and so is Pinocchio's record of the URDF
    np.testing.assert_array_equal(model.max_tau_nm, [18.0, 18.0, 18.0, 12.0])
    np.testing.assert_array_equal(derated.pin_model.effortLimit, [18.0, 18.0, 18.0, 12.0])


def test_another_actuator_brings_its_torque_speed_and_rotor(model) -> None:
    swapped = model.with_limits(actuators=("AK80-9", "AK80-9", "AK80-6", "AK80-6"))
    np.testing.assert_array_equal(swapped.max_tau_nm, [18.0, 18.0, 12.0, 12.0])
    np.testing.assert_array_equal(swapped.max_dq_rad_s, [25.64, 25.64, 38.2, 38.2])
    expected = np.array([81.0, 81.0, 36.0, 36.0]) * ROTOR_KGM2
    np.testing.assert_allclose(swapped.armature_kgm2, expected, rtol=0, atol=1e-12)
    # Pinocchio's own RNEA sees the new rotor: tau(ddq = e3) - tau(0) = M[2, 2] + armature
    q = np.array([2.0, 0.1, 0.3, 2.4])
    e3 = np.array([0.0, 0.0, 1.0, 0.0])
    zero = np.zeros(4)
    diagonal = [
        pin.rnea(m.pin_model, m.create_data(), q, zero, e3)[2]
        - pin.rnea(m.pin_model, m.create_data(), q, zero, zero)[2]
        for m in (model, swapped)
    ]
    assert diagonal[0] - diagonal[1] == pytest.approx((81.0 - 36.0) * ROTOR_KGM2, abs=1e-12)
    assert model_digest(swapped) != model_digest(model)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"max_tau_nm": (18.0, 18.0, 19.0, 12.0)}, ["max_tau_nm[2]", "19", "peak 18", "AK80-9"]),
        ({"max_tau_nm": (18.0, 18.0, 18.0, 12.5)}, ["max_tau_nm[3]", "peak 12", "AK80-6"]),
        ({"max_tau_nm": (18.0, 0.0, 18.0, 12.0)}, ["max_tau_nm[1]", "> 0"]),
        ({"max_tau_nm": (18.0, float("nan"), 18.0, 12.0)}, ["max_tau_nm[1]"]),
        ({"max_tau_nm": (18.0, 18.0)}, ["2 given", "4 joints"]),
        ({"max_dq_rad_s": 30.0}, ["max_dq_rad_s[0]", "25.64"]),
        ({"actuators": ("AK80-9", "AK80-9", "AK80-9", "AK10-9")}, ["actuators[3]", "AK10-9"]),
        ({"actuators": ("AK80-9",)}, ["1 given"]),
        # an AK80-6 at the shoulder cannot keep the AK80-9's 18 N m
        (
            {"actuators": ("AK80-6", "AK80-9", "AK80-9", "AK80-6"), "max_tau_nm": 18.0},
            ["max_tau_nm[0]", "peak 12", "AK80-6"],
        ),
    ],
)
def test_limits_above_the_actuator_are_refused(model, kwargs, words) -> None:
    with pytest.raises(ModelError) as caught:
        model.with_limits(**kwargs)
    message = str(caught.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_the_shipped_envelope_is_not_used_for_other_limits(model) -> None:
    from throwopt.planner.factory import default_planner

    shipped = load_envelope(DEFAULT_ENVELOPE_PATH)
    assert shipped is not None
    assert load_default_envelope(model.urdf_path, model=model) == shipped
    derated = model.with_limits(max_tau_nm=(18.0, 18.0, 9.0, 12.0))
    assert load_default_envelope(derated.urdf_path, model=derated) is None
    planner = default_planner(derated, use_fatrop=False)
    assert planner.max_speed_mps(0.0, 20.0) is None
    assert planner.config.warmstart is None and planner.config.warmstart_moving is None
    nominal = default_planner(model, use_fatrop=False)
    assert nominal.config.warmstart is not None
    assert nominal.max_speed_mps(0.0, 20.0) == pytest.approx(shipped.max_speed_mps[2][2], abs=1e-9)
