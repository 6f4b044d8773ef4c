import pytest
from hypothesis import given
from hypothesis import strategies as st

from nxt_link import protocol as P
from nxt_link.errors import BrickStatusError, InvalidRequest, OutOfRangeError, ProtocolError, UnknownOpcodeError


def h(s: str) -> bytes:
    return bytes.fromhex(s)


def test_requests_are_byte_exact():
    # reference example: port B, power -37, MOTORON|BRAKE, unregulated, RUNNING, no limit
    assert P.set_output_state(1, -37, P.MOTORON | P.BRAKE) == h("80 04 01 DB 03 00 00 20 00 00 00 00")
    assert P.set_output_state(P.PORT_ALL, 0, 0, run_state=0) == h("80 04 FF 00 00 00 00 00 00 00 00 00")
    assert P.set_input_mode(3, P.SENSOR_LIGHT_INACTIVE, P.MODE_RAW, reply=False) == h("80 05 03 06 00")
    assert P.get_output_state(2) == h("00 06 02")
    assert P.get_input_values(3) == h("00 07 03")
    assert P.reset_input_scaled_value(0) == h("00 08 00")
    assert P.reset_motor_position(1, relative=False) == h("00 0A 01 00")
    assert P.reset_motor_position(1, relative=True) == h("00 0A 01 01")
    assert P.get_battery_level() == h("00 0B")
    assert P.keep_alive() == h("00 0D")
    assert P.get_firmware_version() == h("01 88")
    assert P.get_device_info() == h("01 9B")
    with pytest.raises(InvalidRequest, match="power"):        # an NxtError, as every error of nxt_link
        P.set_output_state(1, 101, 0)
    with pytest.raises(InvalidRequest, match="port"):
        P.set_output_state(256, 0, 0)
    from nxt_link.gyro import calibrate
    with pytest.raises(InvalidRequest, match="2 samples"):
        calibrate(lambda: 600, samples=1)


def test_replies_decode():
    assert P.decode_battery_level(h("02 0B 00 40 1F")) == 8000
    assert P.decode_keep_alive(h("02 0D 00 C0 27 09 00")) == 600000
    fw = P.decode_firmware_version(h("02 88 00 7C 01 1F 01"))
    assert fw.protocol == (1, 124) and fw.firmware == (1, 31)
    iv = P.decode_input_values(h("02 07 00 03 01 00 06 00 58 02 34 01 34 01 34 01"))
    assert (iv.port, iv.valid, iv.sensor_type, iv.raw, iv.normalized, iv.scaled) == (3, True, 6, 600, 308, 308)
    os_ = P.decode_output_state(h("02 06 00 01 DB 03 00 00 20 00 00 00 00 FF FF FF FF 0A 00 00 00 F6 FF FF FF"))
    assert (os_.port, os_.power, os_.mode, os_.run_state, os_.tacho_count, os_.block_tacho_count,
            os_.rotation_count) == (1, -37, 3, 0x20, -1, 10, -10)
    name = b"NXT".ljust(15, b"\0")
    di = P.decode_device_info(h("02 9B 00") + name + h("00 16 53 0A 0B 0C 00") + bytes(4) + h("10 A4 00 00"))
    assert di.name == "NXT" and di.address == "00:16:53:0A:0B:0C" and di.free_flash == 42000
    assert P.decode(h("02 04 00"), P.SETOUTPUTSTATE) is None


def test_status_errors_are_typed():
    with pytest.raises(OutOfRangeError) as exc:
        P.decode_input_values(h("02 07 C0") + bytes(13))
    assert exc.value.code == 0xC0 and "out-of-range" in exc.value.meaning
    with pytest.raises(UnknownOpcodeError):
        P.decode_status(h("02 04 BE"), P.SETOUTPUTSTATE)
    with pytest.raises(BrickStatusError) as exc:
        P.decode_device_info(h("02 9B 90") + bytes(30))
    assert "module not found" in exc.value.meaning


@pytest.mark.parametrize("data,why", [
    (h("02 0B 00 40"), "bytes"),                 # short
    (h("02 0B 00 40 1F 00"), "bytes"),           # long
    (h("03 0B 00 40 1F"), "type"),               # wrong type
    (h("02 0D 00 40 1F"), "echoes"),             # wrong opcode echo
    (h("02 0B 77 40 1F"), "unknown status"),     # unknown status
])
def test_strict_decoding(data, why):
    with pytest.raises(ProtocolError, match=why):
        P.decode_battery_level(data)


@given(data=st.binary(max_size=70), opcode=st.sampled_from(sorted(P.REPLY_LENGTH)))
def test_decoder_fuzz_raises_only_documented_errors(data, opcode):
    try:
        P.decode(data, opcode)
    except (ProtocolError, BrickStatusError):
        pass
