"""The AK80 codec against the spec (``docs/ak80.md``) and an independent
public driver.

The independent reference is TMotorCANControl 1.2.6 ([TMCC] in the spec): its encoder is a
different formula (its largest code is 2^n - 2 and 0.0 encodes as 2^(n-1)), so its codes must
agree with ours within 1 LSB per field, and its decoder is the firmware formula, so replies must
decode identically. When the package is not installed, the same encoder formula, written here
from the spec, stands in for it (and the library comparison is skipped).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from throwopt.errors import CodecError
from throwopt.motors import ak80
from throwopt.motors.ak80 import (
    ERROR_CODE_NAMES,
    MOTOR_MODELS,
    MotorReply,
    SpecialFrame,
    decode_command,
    decode_reply,
    encode_command,
    encode_reply,
    parameter_table,
)
from throwopt.motors.command import MotorCommand

FIELDS_BITS = (16, 12, 12, 12, 12)  # p, v, kp, kd, t
MODELS = st.sampled_from(MOTOR_MODELS)
FIRMWARES = st.sampled_from(
    [("AK80-6", fw) for fw in ("V1.0.8", "V1", "V1.1", "V2")]
    + [("AK80-9", fw) for fw in ("V1.0.8", "V1.1", "V2")]
)


def ranges(model: str, firmware: str = "V1.0.8") -> list[tuple[float, float]]:
    tab = parameter_table(model, firmware)
    return [
        (-tab.max_p_rad, tab.max_p_rad),
        (-tab.max_v_rad_s, tab.max_v_rad_s),
        (0.0, tab.max_kp),
        (0.0, tab.max_kd),
        (-tab.max_t_nm, tab.max_t_nm),
    ]


def lsb(lo: float, hi: float, bits: int) -> float:
    return (hi - lo) / ((1 << bits) - 1)


def command_codes(data: bytes) -> tuple[int, ...]:
    """The five fields of a command, read as one 64-bit big-endian word (spec section 3)."""
    word = int.from_bytes(data, "big")
    return (
        word >> 48,
        (word >> 36) & 0xFFF,
        (word >> 24) & 0xFFF,
        (word >> 12) & 0xFFF,
        word & 0xFFF,
    )


def finite_in(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


@st.composite
def command_values(draw: st.DrawFn, model: str, firmware: str = "V1.0.8") -> list[float]:
    return [draw(finite_in(lo, hi)) for lo, hi in ranges(model, firmware)]


# ---------------------------------------------------------------------- the reference encoder


def tmcc_float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    """TMCC 1.2.6 ``CAN_Manager.float_to_uint`` as the spec quotes it (section 3)."""
    span = x_max - x_min
    bitratio = (1 << bits) / span
    x = min(max(x, x_min), x_max - 2 / bitratio)
    return min(max(int((x - x_min) * bitratio), 0), int(span * bitratio))


def tmcc_spec_command(model: str, values: list[float]) -> bytes:
    codes = [
        tmcc_float_to_uint(x, lo, hi, bits)
        for x, (lo, hi), bits in zip(values, ranges(model), FIELDS_BITS, strict=True)
    ]
    word = codes[0] << 48 | codes[1] << 36 | codes[2] << 24 | codes[3] << 12 | codes[4]
    return word.to_bytes(8, "big")


class _CaptureFrames:
    """Stands in for TMCC's CAN_Manager instance: its methods only need these two members."""

    debug = False

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def send_MIT_message(self, motor_id: int, data: list[int]) -> None:  # noqa: N802 (TMCC's name)
        self.frames.append(bytes(data))


def tmcc_library():
    """TMCC's CAN_Manager class, without instantiating it (that would open can0 via sudo)."""
    mit_can = pytest.importorskip("TMotorCANControl.mit_can")
    return mit_can.CAN_Manager


def tmcc_library_command(model: str, values: list[float]) -> bytes:
    manager = tmcc_library()
    capture = _CaptureFrames()
    manager.MIT_controller(capture, 1, model, *values)
    return capture.frames[-1]


# ---------------------------------------------------------------------- literal vectors


@pytest.mark.parametrize("model", MOTOR_MODELS)
def test_spec_vectors_firmware_formula(model: str) -> None:
    zero = encode_command(model, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert zero.hex().upper() == "7FFF7FF0000007FF"
    top = [hi for _, hi in ranges(model)]
    assert encode_command(model, *top).hex().upper() == "FFFFFFFFFFFFFFFF"
    bottom = [lo for lo, _ in ranges(model)]
    assert encode_command(model, *bottom).hex().upper() == "0000000000000000"


@pytest.mark.parametrize("model", MOTOR_MODELS)
def test_spec_vectors_tmcc_reference(model: str) -> None:
    assert tmcc_spec_command(model, [0.0] * 5).hex().upper() == "8000800000000800"
    top = [hi for _, hi in ranges(model)]
    assert tmcc_spec_command(model, top).hex().upper() == "FFFEFFEFFEFFEFFE"


@pytest.mark.parametrize("model", MOTOR_MODELS)
def test_spec_vectors_tmcc_library(model: str) -> None:
    assert tmcc_library_command(model, [0.0] * 5).hex().upper() == "8000800000000800"
    top = [hi for _, hi in ranges(model)]
    assert tmcc_library_command(model, top).hex().upper() == "FFFEFFEFFEFFEFFE"


def test_tmcc_library_tables_match_ours() -> None:
    tmcc_library()
    from TMotorCANControl.mit_can import MIT_Params

    for model in MOTOR_MODELS:
        theirs = MIT_Params[model]
        ours = [
            (theirs["P_min"], theirs["P_max"]),
            (theirs["V_min"], theirs["V_max"]),
            (theirs["Kp_min"], theirs["Kp_max"]),
            (theirs["Kd_min"], theirs["Kd_max"]),
            (theirs["T_min"], theirs["T_max"]),
        ]
        assert ours == ranges(model), model


# ---------------------------------------------------------------------- agreement per field


@settings(max_examples=300, deadline=None)
@given(data=st.data(), model=MODELS)
def test_agrees_with_tmcc_reference_within_one_lsb(data: st.DataObject, model: str) -> None:
    values = data.draw(command_values(model))
    ours = command_codes(encode_command(model, *values))
    theirs = command_codes(tmcc_spec_command(model, values))
    for name, a, b in zip(("p", "v", "kp", "kd", "t"), ours, theirs, strict=True):
        assert abs(a - b) <= 1, f"{model} {name}: firmware code {a} vs TMCC code {b} for {values}"


@settings(max_examples=200, deadline=None)
@given(data=st.data(), model=MODELS)
def test_agrees_with_tmcc_library_within_one_lsb(data: st.DataObject, model: str) -> None:
    values = data.draw(command_values(model))
    ours = command_codes(encode_command(model, *values))
    theirs = command_codes(tmcc_library_command(model, values))
    for name, a, b in zip(("p", "v", "kp", "kd", "t"), ours, theirs, strict=True):
        assert abs(a - b) <= 1, f"{model} {name}: firmware code {a} vs TMCC code {b} for {values}"


@settings(max_examples=200, deadline=None)
@given(
    model=MODELS,
    dlc=st.sampled_from([6, 8]),
    payload=st.binary(min_size=7, max_size=7),
)
def test_reply_decoding_matches_tmcc_library(model: str, dlc: int, payload: bytes) -> None:
    manager = tmcc_library()
    data = payload[: dlc - 1]
    data = bytes([3]) + data
    theirs = manager.parse_MIT_message(_CaptureFrames(), data, model)
    ours = decode_reply(model, data)
    assert ours.position_rad == pytest.approx(theirs.position, abs=1e-12)
    assert ours.velocity_rad_s == pytest.approx(theirs.velocity, abs=1e-12)
    assert ours.torque_nm == pytest.approx(theirs.current, abs=1e-12)  # TMCC calls it current
    assert ours.temperature_c == theirs.temperature
    assert ours.error_code == theirs.error


# ---------------------------------------------------------------------- bit layout


@settings(max_examples=300, deadline=None)
@given(
    firmware=FIRMWARES,
    codes=st.tuples(*(st.integers(0, (1 << b) - 1) for b in FIELDS_BITS)),
)
def test_command_bit_layout(firmware: tuple[str, str], codes: tuple[int, ...]) -> None:
    """Each field lands in its bits: p in D0-D1, v in D2 + high nibble of D3, kp in the low
    nibble of D3 + D4, kd in D5 + high nibble of D6, t in the low nibble of D6 + D7."""
    model, fw = firmware
    tab = parameter_table(model, fw)
    # Mid-bin values encode to their code robustly (the top code is reached by saturation).
    values = [
        (code + 0.5) * (hi - lo) / ((1 << bits) - 1) + lo
        for code, (lo, hi), bits in zip(codes, ranges(model, fw), FIELDS_BITS, strict=True)
    ]
    sign = tab.axis_direction
    values[0] *= sign
    values[1] *= sign
    values[4] *= sign
    data = encode_command(model, *values, table=fw)
    p, v, kp, kd, t = codes
    expected = bytes(
        [
            p >> 8,
            p & 0xFF,
            v >> 4,
            (v & 0xF) << 4 | kp >> 8,
            kp & 0xFF,
            kd >> 4,
            (kd & 0xF) << 4 | t >> 8,
            t & 0xFF,
        ]
    )
    if ak80.is_special_frame(expected):
        return  # covered by test_command_never_collides_with_a_special_frame
    assert data == expected, f"{data.hex()} != {expected.hex()} for codes {codes}"
    assert command_codes(data) == codes


@settings(max_examples=300, deadline=None)
@given(
    model=MODELS,
    motor_id=st.integers(0, 255),
    codes=st.tuples(st.integers(0, 0xFFFF), st.integers(0, 0xFFF), st.integers(0, 0xFFF)),
    tail=st.binary(min_size=0, max_size=2),
)
def test_reply_bit_layout(
    model: str, motor_id: int, codes: tuple[int, int, int], tail: bytes
) -> None:
    """D0 id, p in D1-D2, v in D3 + high nibble of D4, t in the low nibble of D4 + D5."""
    p, v, t = codes
    word = motor_id << 40 | p << 24 | v << 12 | t
    data = word.to_bytes(6, "big") + tail
    reply = decode_reply(model, data)
    (p_lo, p_hi), (v_lo, v_hi), _, _, (t_lo, t_hi) = ranges(model)
    assert reply.motor_id == motor_id
    assert reply.position_rad == p * (p_hi - p_lo) / 0xFFFF + p_lo
    assert reply.velocity_rad_s == v * (v_hi - v_lo) / 0xFFF + v_lo
    assert reply.torque_nm == t * (t_hi - t_lo) / 0xFFF + t_lo
    if len(data) == 8:
        assert (reply.temperature_c, reply.error_code) == (data[6], data[7])
        assert reply.bus_voltage_v is None
    elif len(data) == 7:
        assert reply.temperature_c is None and reply.error_code is None
        assert reply.bus_voltage_v == pytest.approx(data[6] * 40.0 / 255.0, abs=1e-12)
    else:
        assert reply.temperature_c is None and reply.error_code is None
        assert reply.bus_voltage_v is None


# ---------------------------------------------------------------------- round trips


@settings(max_examples=300, deadline=None)
@given(data=st.data(), firmware=FIRMWARES)
def test_command_round_trip_within_one_lsb(data: st.DataObject, firmware: tuple[str, str]) -> None:
    model, fw = firmware
    values = data.draw(command_values(model, fw))
    decoded = decode_command(model, encode_command(model, *values, table=fw), table=fw)
    back = [decoded.p_rad, decoded.v_rad_s, decoded.kp, decoded.kd, decoded.tau_ff_nm]
    for name, x, y, (lo, hi), bits in zip(
        ("p", "v", "kp", "kd", "t"), values, back, ranges(model, fw), FIELDS_BITS, strict=True
    ):
        step = lsb(lo, hi, bits)
        # Truncation: one LSB towards the range's minimum on the wire (towards +x where the
        # table flips the axis, as for p, v, t of AK80-6 V1 / V1.1).
        flipped = parameter_table(model, fw).axis_direction < 0 and name in ("p", "v", "t")
        low, high = (x, x + step) if flipped else (x - step, x)
        slack = 1e-9 * step
        assert low - slack <= y <= high + slack, f"{model}/{fw} {name}: {x} -> {y}, LSB {step}"


@settings(max_examples=300, deadline=None)
@given(data=st.data(), firmware=FIRMWARES, motor_id=st.integers(0, 255))
def test_reply_round_trip_within_one_lsb(
    data: st.DataObject, firmware: tuple[str, str], motor_id: int
) -> None:
    model, fw = firmware
    (p_r, v_r, _, _, t_r) = ranges(model, fw)
    p = data.draw(finite_in(*p_r))
    v = data.draw(finite_in(*v_r))
    t = data.draw(finite_in(*t_r))
    temperature = data.draw(st.integers(0, 255))
    code = data.draw(st.integers(0, 255))
    raw = encode_reply(
        model, motor_id, p, v, t, temperature_c=temperature, error_code=code, table=fw
    )
    reply = decode_reply(model, raw, table=fw)
    assert (reply.motor_id, reply.temperature_c, reply.error_code) == (motor_id, temperature, code)
    for x, y, (lo, hi), bits in zip(
        (p, v, t),
        (reply.position_rad, reply.velocity_rad_s, reply.torque_nm),
        (p_r, v_r, t_r),
        (16, 12, 12),
        strict=True,
    ):
        step = lsb(lo, hi, bits)
        assert abs(y - x) <= step * (1 + 1e-9), f"{model}/{fw}: {x} -> {y}, LSB {step}"


@pytest.mark.parametrize("dlc", [6, 7, 8])
def test_reply_lengths(dlc: int) -> None:
    raw = encode_reply(
        "AK80-9", 2, 1.0, -3.0, 4.0, temperature_c=41.4, error_code=0, bus_voltage_v=24.0, dlc=dlc
    )
    assert len(raw) == dlc
    reply = decode_reply("AK80-9", raw)
    assert reply.motor_id == 2
    assert reply.position_rad == pytest.approx(1.0, abs=25 / 65535)
    if dlc == 8:
        assert (reply.temperature_c, reply.error_code) == (41, 0)
    if dlc == 7:
        assert reply.bus_voltage_v == pytest.approx(24.0, abs=40 / 255)


# ---------------------------------------------------------------------- saturation, refusals


@settings(max_examples=200, deadline=None)
@given(
    model=MODELS,
    field=st.integers(0, 4),
    excess=st.floats(min_value=1e-6, max_value=1e12, allow_nan=False),
    side=st.sampled_from([-1.0, 1.0]),
)
def test_out_of_range_saturates(model: str, field: int, excess: float, side: float) -> None:
    lo, hi = ranges(model)[field]
    bound = hi if side > 0 else lo
    outside = bound + side * excess * max(1.0, hi - lo)
    values = [0.0, 0.0, 1.0, 0.1, 0.0]
    clamped = list(values)
    values[field] = outside
    clamped[field] = bound
    assert encode_command(model, *values) == encode_command(model, *clamped)
    assert command_codes(encode_command(model, *values))[field] in (
        0,
        (1 << FIELDS_BITS[field]) - 1,
    )


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", range(5))
def test_non_finite_command_refused(bad: float, field: int) -> None:
    values = [0.0] * 5
    values[field] = bad
    with pytest.raises(ValueError, match="not finite") as info:
        encode_command("AK80-6", *values)
    assert isinstance(info.value, CodecError)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_reply_refused(bad: float) -> None:
    with pytest.raises(CodecError, match="velocity_rad_s"):
        encode_reply("AK80-9", 1, 0.0, bad, 0.0)
    with pytest.raises(CodecError, match="temperature_c"):
        encode_reply("AK80-9", 1, 0.0, 0.0, 0.0, temperature_c=bad)


def test_text_is_not_a_number() -> None:
    with pytest.raises(CodecError, match="not a number"):
        encode_command("AK80-6", "1", 0.0, 0.0, 0.0, 0.0)  # type: ignore[arg-type]


def test_unknown_model_lists_the_known_ones() -> None:
    with pytest.raises(CodecError, match=r"AK80-6, AK80-9"):
        encode_command("AK80-64", 0, 0, 0, 0, 0)
    with pytest.raises(CodecError, match=r"AK80-6, AK80-9"):
        decode_reply("ak80-9", bytes(8))


@pytest.mark.parametrize("length", [0, 1, 5, 9, 12])
def test_malformed_reply_length(length: int) -> None:
    with pytest.raises(CodecError, match=f"got {length}"):
        decode_reply("AK80-6", bytes(length))


@pytest.mark.parametrize("length", [0, 6, 7, 9])
def test_malformed_command_length(length: int) -> None:
    with pytest.raises(CodecError, match=f"got {length}"):
        decode_command("AK80-6", bytes(length))


def test_reply_field_bounds() -> None:
    with pytest.raises(CodecError, match="motor_id=256"):
        encode_reply("AK80-6", 256, 0, 0, 0)
    with pytest.raises(CodecError, match="error_code=300"):
        encode_reply("AK80-6", 1, 0, 0, 0, error_code=300)
    with pytest.raises(CodecError, match="dlc=5"):
        encode_reply("AK80-6", 1, 0, 0, 0, dlc=5)
    cold = decode_reply("AK80-6", encode_reply("AK80-6", 1, 0, 0, 0, temperature_c=-20.0))
    assert cold.temperature_c == 0


# ---------------------------------------------------------------------- tables


def test_default_table_is_v108() -> None:
    six, nine = parameter_table("AK80-6"), parameter_table("AK80-9")
    assert (six.max_p_rad, six.max_v_rad_s, six.max_t_nm) == (12.5, 76.0, 12.0)
    assert (nine.max_p_rad, nine.max_v_rad_s, nine.max_t_nm) == (12.5, 50.0, 18.0)
    for tab in (six, nine):
        assert (tab.max_kp, tab.max_kd, tab.firmware) == (500.0, 5.0, "V1.0.8")


@pytest.mark.parametrize(
    ("model", "firmware", "expected"),
    [
        ("AK80-6", "V1", (95.5, 45.0, 18.0, -1)),
        ("AK80-6", "V1.1", (12.5, 22.5, 12.0, -1)),
        ("AK80-9", "V1.1", (12.5, 22.5, 18.0, 1)),
        ("AK80-6", "V2", (12.5, 76.0, 12.0, 1)),
        ("AK80-9", "V2", (12.5, 25.64, 18.0, 1)),
    ],
)
def test_dfki_tables(model: str, firmware: str, expected: tuple[float, ...]) -> None:
    tab = parameter_table(model, firmware)
    assert (tab.max_p_rad, tab.max_v_rad_s, tab.max_t_nm, tab.axis_direction) == expected
    assert tab.name == f"{model}/{firmware}"


def test_table_selection_changes_the_velocity_scale() -> None:
    # 10 rad/s on AK80-9: V1.0.8 (+-50) and V2 (+-25.64) give different codes.
    default = command_codes(encode_command("AK80-9", 0, 10.0, 0, 0, 0))[1]
    v2 = command_codes(encode_command("AK80-9", 0, 10.0, 0, 0, 0, table="V2"))[1]
    assert default == int(60.0 * 4095 / 100.0)
    assert v2 == int(35.64 * 4095 / 51.28)
    tab = parameter_table("AK80-9", "V2")
    assert encode_command("AK80-9", 0, 10.0, 0, 0, 0, table=tab) == encode_command(
        "AK80-9", 0, 10.0, 0, 0, 0, table="V2"
    )


def test_axis_direction_flips_p_v_t_only() -> None:
    flipped = encode_command("AK80-6", 1.0, 2.0, 30.0, 0.5, 3.0, table="V1.1")
    plain = encode_command("AK80-6", -1.0, -2.0, 30.0, 0.5, -3.0, table="V1.0.8")
    p, v, kp, kd, t = command_codes(flipped)
    # p, t, kp, kd ranges are the same in both tables; v differs (22.5 vs 76 rad/s).
    assert (p, kp, kd, t) == tuple(command_codes(plain)[i] for i in (0, 2, 3, 4))
    assert v == int((22.5 - 2.0) * 4095 / 45.0)
    decoded = decode_command("AK80-6", flipped, table="V1.1")
    assert decoded.p_rad == pytest.approx(1.0, abs=25 / 65535)
    assert decoded.kp == pytest.approx(30.0, abs=500 / 4095)


def test_table_errors() -> None:
    with pytest.raises(CodecError, match="V3"):
        parameter_table("AK80-9", "V3")
    with pytest.raises(CodecError, match=r"available: V1\.0\.8, V1\.1, V2"):
        parameter_table("AK80-9", "V1")
    with pytest.raises(CodecError, match="is for AK80-6"):
        encode_command("AK80-9", 0, 0, 0, 0, 0, table=parameter_table("AK80-6"))


# ---------------------------------------------------------------------- special frames


def test_special_frames() -> None:
    assert ak80.enter_motor_mode().hex().upper() == "FFFFFFFFFFFFFFFC"
    assert ak80.exit_motor_mode().hex().upper() == "FFFFFFFFFFFFFFFD"
    assert ak80.set_zero_position().hex().upper() == "FFFFFFFFFFFFFFFE"
    for frame in SpecialFrame:
        assert ak80.is_special_frame(frame.value)
        assert ak80.special_frame(bytearray(frame.value)) is frame
        with pytest.raises(CodecError, match="special frame"):
            decode_command("AK80-9", frame.value)
    assert not ak80.is_special_frame(bytes.fromhex("FFFFFFFFFFFFFFFF"))
    assert not ak80.is_special_frame(bytes.fromhex("FFFFFFFFFFFFFC"))


@pytest.mark.parametrize("model", MOTOR_MODELS)
def test_command_never_collides_with_a_special_frame(model: str) -> None:
    """All other fields at their maximum: torque codes FFC..FFE would read as enter/exit/zero."""
    (_, p), (_, v), (_, kp), (_, kd), (lo_t, hi_t) = ranges(model)
    for code in range(0xFF8, 0x1000):
        t = hi_t if code == 0xFFF else (code + 0.5) * (hi_t - lo_t) / 0xFFF + lo_t
        data = encode_command(model, p, v, kp, kd, t)
        assert not ak80.is_special_frame(data), data.hex()
        expected = 0xFFB if code in (0xFFC, 0xFFD, 0xFFE) else code
        assert command_codes(data) == (0xFFFF, 0xFFF, 0xFFF, 0xFFF, expected)


def test_error_code_names() -> None:
    assert ERROR_CODE_NAMES[0] == "no error"
    assert ak80.error_code_name(2) == "over-current"
    assert ak80.error_code_name(6) == "phase-current unbalance"
    assert ak80.error_code_name(42) == "unknown error code 42"
    reply = MotorReply(1, 0.0, 0.0, 0.0, 30, 1)
    assert reply.has_error and reply.error_name == "over-temperature"
    assert not MotorReply(1, 0.0, 0.0, 0.0).has_error
    with pytest.raises(AttributeError):
        reply.motor_id = 2  # type: ignore[misc]


def test_decoded_command_is_a_motor_command() -> None:
    command = decode_command("AK80-6", encode_command("AK80-6", 0.5, -1.0, 20.0, 1.0, 2.0))
    assert isinstance(command, MotorCommand)
    assert command.kd == pytest.approx(1.0, abs=5 / 4095)
