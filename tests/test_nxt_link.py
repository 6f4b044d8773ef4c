import time
from pathlib import Path

import pytest
import usb.core

from nxt_link import protocol as P
from nxt_link.brick import Brick, volts_to_power
from nxt_link.emulator import BrickConfig, EmulatedBrick, Faults
from nxt_link.errors import BrickStatusError, LinkLost, LinkTimeout, NotFound, OutOfRangeError, ProtocolError
from nxt_link.gyro import RobotMoving, calibrate
from nxt_link.transport import UsbTransport
from nxt_link.usb_backend import EmulatedUsbBackend


def make(faults=None, **cfg):
    brick = EmulatedBrick(config=BrickConfig(**cfg), faults=faults or Faults())
    backend = EmulatedUsbBackend([brick])
    return brick, backend, Brick(UsbTransport(backend, timeout_ms=100))


def test_pyusb_finds_the_emulated_brick():
    brick, backend, _ = make()
    dev = usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=backend)
    assert dev is not None and dev.serial_number == "0016530A0B0C"


def test_choose_among_several_bricks():
    a = EmulatedBrick(config=BrickConfig(name="left", address=bytes.fromhex("001653000001")))
    b = EmulatedBrick(config=BrickConfig(name="right", address=bytes.fromhex("001653000002")))
    backend = EmulatedUsbBackend([a, b])
    with Brick(UsbTransport(backend, serial="00:16:53:00:00:02")) as brick:
        assert brick.handshake().device.name == "right"
    with pytest.raises(NotFound):
        UsbTransport(backend, serial="001653FFFFFF").connect()


def test_whole_session_through_usb():
    brick, _, api = make()
    info = api.open()
    assert info.firmware.firmware == (1, 31) and info.battery_mv == pytest.approx(8000, abs=14)
    assert info.sleep_limit_ms == 600000
    assert brick.inputs[3].sensor_type == P.SENSOR_LIGHT_INACTIVE
    time.sleep(0.03)                       # 'valid' comes back ~20 ms after a type change
    assert api.gyro_values().valid
    seen = []
    cycle = api.control_cycle(lambda sensors: seen.append(sensors) or 60)
    assert seen == [cycle.sensors] and cycle.power == 60       # the update saw this cycle's reading
    s = cycle.sensors
    assert 550 <= s.gyro_raw <= 650 and s.round_trip_s > 0 and api.last_round_trip == s.round_trip_s
    assert cycle.read_to_write_s >= s.round_trip_s
    assert brick.motor_duty(P.PORT_B) == 60 and brick.motor_duty(P.PORT_C) == 60
    time.sleep(0.1)
    assert api.control_cycle(lambda _: 60).sensors.tacho_right > 10      # the wheel turned, in whole degrees
    api.reset_tacho(P.PORT_B)
    assert abs(api.tacho(P.PORT_B)) < 10
    api.close()
    assert brick.motors_off()


def test_emulator_replies_only_when_asked_and_checks_ports():
    brick = EmulatedBrick()
    assert brick.handle(P.set_output_state(1, 50, P.MOTORON)) is None              # 0x80: never a reply
    assert brick.handle(bytes([0x02, 0x0B, 0x00])) is None                         # a reply sent to it
    assert brick.handle(bytes([0x00, 0x55])) == bytes([0x02, 0x55, 0xBE])          # unknown opcode
    bad = brick.handle(P.get_input_values(7))
    assert bad[:3] == bytes([0x02, 0x07, 0xC0]) and len(bad) == 16 and bad[3:] == bytes(13)
    assert brick.handle(P.set_output_state(5, 10, P.MOTORON, reply=True)) == bytes([0x02, 0x04, 0xC0])
    assert brick.handle(bytes([0x00, 0x0B, 0x00])) == bytes([0x02, 0x0B, 0xBF, 0, 0])  # strict length
    assert brick.handle(bytes([0x01, 0x77])) is None                                # unknown system opcode


def test_last_command_persists_without_a_watchdog():
    brick = EmulatedBrick()
    brick.handle(P.set_output_state(1, 40, P.MOTORON | P.BRAKE))
    time.sleep(0.05)
    brick.handle(P.keep_alive())
    assert brick.motor_duty(1) == 40


@pytest.mark.parametrize("faults,error", [
    (Faults(drop_next_replies=1), LinkTimeout),
    (Faults(corrupt_next_replies=1), ProtocolError),
    (Faults(wrong_status_next=0xC0), OutOfRangeError),
    (Faults(unplug_after_commands=2), LinkLost),
])
def test_faults_give_typed_errors_and_leave_motors_off(faults, error):
    brick, _, api = make()
    api.open()
    api.set_power(70)
    assert brick.motor_duty(P.PORT_B) == 70
    for key, value in vars(faults).items():
        setattr(brick.faults, key, value)
    if faults.unplug_after_commands is not None:
        brick.faults.unplug_after_commands = brick.handled
    t0 = time.perf_counter()
    with pytest.raises(error):
        api.control_cycle(lambda _: 70)          # a failed command stops the wheels before it raises
    assert time.perf_counter() - t0 < 1.0
    if not brick.unplugged:
        assert brick.motors_off()
    else:
        assert brick.motor_duty(P.PORT_B) == 70   # an unplugged brick keeps its last duty: the firmware has no watchdog


def test_unplug_at_a_time_and_reconnect():
    brick, backend, api = make()
    api.open()
    brick.faults.unplug_at = brick.now()
    with pytest.raises(LinkLost):
        api.battery()
    brick.unplugged = False
    brick.faults.unplug_at = None
    api.transport.reconnect()
    assert api.battery() > 7000
    api.close()


def test_latency_is_measured_in_the_round_trip():
    brick, _, api = make(Faults(latency=0.01))
    api.open()
    assert api.control_cycle(lambda _: 0).sensors.round_trip_s >= 0.02      # two reply-required telegrams
    api.close()


def test_status_error_carries_meaning():
    brick, _, api = make()
    api.open()
    with pytest.raises(BrickStatusError) as exc:
        api.tacho(5)
    assert exc.value.code == 0xC0
    api.close()


def test_power_clipping_and_volts():
    assert volts_to_power(100.0, 8000) == 100 and volts_to_power(-100.0, 8000) == -100
    assert volts_to_power(4.0, 8000) == round(100 * 4 / (0.001089 * 8000 - 0.625))
    assert volts_to_power(float("nan"), 8000) == 0


def test_gyro_calibration_and_refusal():
    values = iter([600, 600, 601, 599, 600, 600, 601, 599, 600, 600, 600])
    cal = calibrate(lambda: next(values), samples=10, sleep=lambda s: None)
    assert cal.offset == pytest.approx(600.0) and cal.noise < 1 and cal.samples == 10
    moving = iter([600] + [600 + 5 * k for k in range(10)])
    with pytest.raises(RobotMoving):
        calibrate(lambda: next(moving), samples=10, sleep=lambda s: None)


def test_bluetooth_transport_with_length_prefix():
    import socket
    import threading

    from nxt_link.bluetooth import BluetoothTransport, serve_emulated_brick
    host, peer = socket.socketpair()
    brick = EmulatedBrick()
    threading.Thread(target=serve_emulated_brick, args=(peer, brick), daemon=True).start()
    api = Brick(BluetoothTransport(host, timeout_s=1.0))
    info = api.handshake()
    assert info.firmware.firmware == (1, 31) and info.device.name == "NXT"
    api.set_power(30)
    api.battery()
    assert brick.motor_duty(P.PORT_B) == 30
    brick.faults.drop_next_replies = 1
    with pytest.raises(LinkTimeout):
        api.battery()
    deadline = time.time() + 2
    while not brick.motors_off() and time.time() < deadline:   # the coast telegram is on its way
        time.sleep(0.01)
    assert brick.motors_off()          # the failed command coasted the motors
    api.transport.close()


def test_bluetooth_framing_is_checked():
    import socket
    import struct

    from nxt_link.bluetooth import BluetoothTransport
    host, peer = socket.socketpair()
    t = BluetoothTransport(host, timeout_s=0.5)
    peer.sendall(struct.pack("<H", 200))
    with pytest.raises(ProtocolError, match="length prefix"):
        t.receive()
    peer.close()
    with pytest.raises(LinkLost):
        t.receive()


def test_keyboard_interrupt_mid_command_leaves_motors_off(monkeypatch):
    brick, _, api = make()
    api.open()
    api.set_power(80)
    real = api.transport.request

    def interrupted(telegram):
        real(telegram)
        raise KeyboardInterrupt
    monkeypatch.setattr(api.transport, "request", interrupted)
    with pytest.raises(KeyboardInterrupt):
        api.gyro_raw()
    assert brick.motors_off()


def test_interpreter_exit_leaves_motors_off(tmp_path):
    import subprocess
    import sys
    script = tmp_path / "exit_running.py"
    script.write_text(
        "import atexit\n"
        "state = {}\n"
        "atexit.register(lambda: print('motors_off', state['brick'].motors_off()))  # runs after nxt_link's\n"
        "from nxt_link.brick import Brick\n"
        "from nxt_link.emulator import EmulatedBrick\n"
        "from nxt_link.transport import UsbTransport\n"
        "from nxt_link.usb_backend import EmulatedUsbBackend\n"
        "state['brick'] = EmulatedBrick()\n"
        "api = Brick(UsbTransport(EmulatedUsbBackend([state['brick']])))\n"
        "api.open()\n"
        "api.set_power(90)\n"
        "print('running', state['brick'].motor_duty(1))\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parent.parent).stdout
    assert "running 90.0" in out and "motors_off True" in out


@pytest.mark.parametrize("fast,telegrams", [(True, 3), (False, 5)])
def test_the_balancing_cycle_uses_as_few_telegrams_as_the_firmware_allows(fast, telegrams):
    brick = EmulatedBrick()
    api = Brick(UsbTransport(EmulatedUsbBackend([brick])), fast_cycle=fast)
    api.open()
    before = len(brick.log)
    cycle = api.control_cycle(lambda _sensors: 40)
    sent = list(brick.log)[before:]
    assert len(sent) == telegrams
    assert [t[1] for t in sent[:2]] == [P.GETINPUTVALUES, P.GETOUTPUTSTATE]
    assert brick.motor_duty(P.PORT_B) == brick.motor_duty(P.PORT_C) == 40
    if fast:
        assert sent[-1][:3] == bytes([P.DIRECT_NO_REPLY, P.SETOUTPUTSTATE, P.PORT_ALL])   # one write, no reply
        assert cycle.sensors.tacho_left is None and cycle.sensors.tacho == cycle.sensors.tacho_right
    else:
        assert cycle.sensors.tacho_left is not None
    api.close()
