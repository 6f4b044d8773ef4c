"""A real NXT on a real computer (issue 27): the ways a host fails to reach a brick, met through the real pyusb code
path (the emulated pyusb backend raising what libusb raises, with its errno), each named by `doctor` with its
cause and its fix; the link on real hosts (no reset on Windows, a re-enumerated brick found again, the sleep
timer); the chain's other links (firmware, battery, gyro, motors, several bricks)."""
from __future__ import annotations

import errno
import subprocess
import sys
import time

import pytest
import usb.backend.libusb0
import usb.backend.libusb1
import usb.backend.openusb
import usb.core

from nxt_link import protocol as P
from nxt_link import usb_host
from nxt_link.brick import Brick
from nxt_link.emulator import BrickConfig, EmulatedBrick, Unplugged
from nxt_link.errors import LinkLost
from nxt_link.transport import UsbTransport
from nxt_link.usb_backend import EmulatedUsbBackend, UsbHostFaults
from nxt_link.usb_host import UsbProblem, holders, usb_problem
from service.cli import main
from service.hardware.doctor import diagnose
from service.hardware.usb_rehearsals import REHEARSALS, rehearse


def doctor(name: str, motors: bool = False, wanted: str | None = None):
    host = rehearse(name)
    return diagnose(host.backend, wanted=wanted, motors=motors, lay_down=host.lay_down, sleep=time.sleep)


def cli(capsys, *args: str) -> tuple[int, str]:
    code = main(["doctor", *args])
    return code, capsys.readouterr().out


# ------------------------------------------------------------------------------------------ the five of the issue
FIVE = {   # failure mode -> (the link that fails, words of its cause, words of its fix)
    "permission": ("open", "no udev rule", f"sudo tee {usb_host.UDEV_RULE_FILE}"),
    "busy": ("claim", "claimed by another program", "close that program"),
    "bootloader": ("bus", "SAM-BA, 03eb:6124", "flash LEGO's firmware again"),
    "other-firmware": ("firmware", "nxtOSEK", "put LEGO's firmware back"),
    "no-backend": ("backend", "no libusb", "sudo apt install libusb-1.0-0"),
}


@pytest.mark.parametrize("mode", FIVE)
def test_doctor_names_the_cause_and_the_fix_of_each_failure_a_new_user_meets(capsys, mode):
    link, cause, fix = FIVE[mode]
    d = doctor(mode)
    assert not d.ready and d.problem is not None
    assert (d.problem.name, d.problem.state) == (link, "problem")
    assert cause in d.problem.cause and fix in d.problem.fix
    after = [c.name for c in d.checks][[c.name for c in d.checks].index(link) + 1:]
    assert all(c.state == "unchecked" for c in d.checks if c.name in after)      # nothing past the failed link
    code, out = cli(capsys, "--emulated", "--rehearse", mode)
    print(out)
    assert code == 1
    assert "PROBLEM" in out and cause in " ".join(out.split()) and fix in " ".join(out.split())


def test_the_errors_are_the_ones_libusb_raises_with_their_errno():
    """What the emulated host raises is what pyusb's libusb1 backend raises on a real one (the words a user would
    search for), so the classification is tested on the real exceptions."""
    host = rehearse("permission")
    dev = usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=host.backend)
    with pytest.raises(usb.core.USBError) as exc:
        dev.set_configuration()
    assert (exc.value.errno, exc.value.backend_error_code, exc.value.strerror) == (
        errno.EACCES, -3, "Access denied (insufficient permissions)")
    busy = rehearse("busy")
    dev = usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=busy.backend)
    with pytest.raises(usb.core.USBError) as exc:
        dev.set_configuration()
    assert (exc.value.errno, exc.value.strerror) == (errno.EBUSY, "Resource busy")


def test_no_backend_is_found_through_pyusbs_own_lookup(monkeypatch, capsys):
    """The real lookup (pyusb's three backends, then libusb-package's) finding nothing, as on a fresh Windows."""
    for module in (usb.backend.libusb1, usb.backend.libusb0, usb.backend.openusb):
        monkeypatch.setattr(module, "get_backend", lambda *a, **k: None)
    monkeypatch.setitem(sys.modules, "libusb_package", None)            # not installed
    assert usb_host.system_backend() is None
    with pytest.raises(UsbProblem) as exc:
        UsbTransport().connect()
    assert exc.value.link == "backend"
    code, out = cli(capsys)                                                # the real chain, not a rehearsal
    assert code == 1 and "no USB library" in out and "libusb-1.0-0" in out


def test_the_fix_is_in_the_words_of_the_users_operating_system():
    denied = usb.core.USBError("Access denied (insufficient permissions)", -3, errno.EACCES)
    unsupported = usb.core.USBError("Operation not supported or unimplemented on this platform", -12, errno.ENOSYS)
    linux = usb_problem(denied, platform="linux")
    assert "udev rule" in linux.fix and "plugdev" in linux.fix and "SSH" in linux.fix
    for problem in (usb_problem(denied, platform="windows"), usb_problem(unsupported, platform="windows")):
        assert "Zadig" in problem.fix and "WinUSB" in problem.fix
    assert "brew install libusb" in usb_host.no_backend("macos").fix
    assert "pip install libusb-package" in usb_host.no_backend("windows").fix


def test_the_udev_rule_is_printed_ready_to_install(capsys):
    assert main(["nxt", "udev-rule"]) == 0
    out = capsys.readouterr()
    rule = [line for line in out.out.splitlines() if not line.startswith("#")]
    assert rule == ['SUBSYSTEM=="usb", ATTR{idVendor}=="0694", ATTR{idProduct}=="0002", MODE="0660", '
                    'GROUP="plugdev", TAG+="uaccess"']
    assert "udevadm control --reload-rules" in out.err and usb_host.UDEV_RULE_FILE in out.err


def test_a_brick_held_by_another_program_is_freed_when_it_lets_go():
    """One program at a time: while one transport holds the brick a second is refused BUSY (not a reset of the
    other's device), and connects once the first closed."""
    brick = EmulatedBrick()
    first = UsbTransport(EmulatedUsbBackend([brick]))
    first.connect()
    second = UsbTransport(EmulatedUsbBackend([brick]))
    with pytest.raises(UsbProblem) as exc:
        second.connect()
    assert exc.value.link == "claim" and "Resource busy" in exc.value.detail
    first.close()
    second.connect()
    assert second.connected
    second.close()


def test_who_holds_the_device_file_is_named(tmp_path):
    """On Linux libusb holds /dev/bus/usb/BBB/DDD open: the processes this user can see with it open are named."""
    node = tmp_path / "001" / "005"
    node.parent.mkdir()
    node.write_bytes(b"")
    holder = subprocess.Popen([sys.executable, "-c", f"f = open({str(node)!r}); import time; time.sleep(30)"])
    try:
        deadline = time.monotonic() + 10
        found: list[tuple[int, str]] = []
        while not found and time.monotonic() < deadline:
            found = holders(1, 5, dev_root=str(tmp_path))
            time.sleep(0.05)
        assert [pid for pid, _cmd in found] == [holder.pid] and "time.sleep(30)" in found[0][1]
        assert holders(1, 6, dev_root=str(tmp_path)) == []
    finally:
        holder.kill()
        holder.wait()


# ------------------------------------------------------------------------------------------ the link on real hosts
def test_no_usb_reset_on_windows(monkeypatch):
    monkeypatch.setattr("nxt_link.transport.os.name", "nt")
    assert UsbTransport().reset is False
    monkeypatch.setattr("nxt_link.transport.os.name", "posix")
    assert UsbTransport().reset is True


def test_a_brick_that_a_reset_re_enumerated_is_found_again():
    """A reset on a host where it re-enumerates the device (Windows' drivers): the old handle is dead; the brick
    comes back as a new device 0.3 s later and the transport opens that one."""
    host = rehearse("windows-reset")
    dead = usb.core.find(idVendor=0x0694, idProduct=0x0002, backend=host.backend)
    transport = UsbTransport(host.backend, reset=True)
    transport.connect()
    with Brick(transport) as brick:
        assert brick.handshake().firmware.firmware == (1, 31)
        assert transport.dev.address != dead.address                     # the device it came back as
    with pytest.raises(usb.core.USBError):
        dead.set_configuration()                                          # the old one answers nothing
    assert doctor("windows-reset").ready                                 # and doctor's chain gets through it


def test_the_sleep_timer_turns_a_brick_off_unless_kept_awake_and_the_button_wakes_it():
    brick = EmulatedBrick(config=BrickConfig(sleep_limit_ms=300))
    brick.handle(P.set_output_state(1, 30, P.MOTORON | P.BRAKE))
    for _ in range(4):                                                    # 0.4 s, kept awake every 0.1 s
        time.sleep(0.1)
        brick.handle(P.keep_alive(reply=False))
    assert brick.present() and brick.motor_duty(1) == 30                 # awake; other commands do not count
    time.sleep(0.15)
    brick.handle(P.get_battery_level())
    time.sleep(0.2)                                                       # 0.35 s since the last KEEPALIVE
    assert not brick.present() and brick.motor_duty(1) == 0               # off: off the bus, motors stopped
    with pytest.raises(Unplugged):
        brick.handle(P.keep_alive())
    brick.wake()
    assert brick.present() and brick.motor_duty(1) == 0 and brick.handle(P.keep_alive()) is not None


def test_an_asleep_brick_fails_the_link_as_a_gone_device():
    brick = EmulatedBrick(config=BrickConfig(sleep_limit_ms=200))
    transport = UsbTransport(EmulatedUsbBackend([brick]), timeout_ms=100)
    b = Brick(transport)
    b.open()
    time.sleep(0.3)
    with pytest.raises(LinkLost):
        b.battery()
    b.close()
    with pytest.raises(UsbProblem) as exc:                               # and it is no longer on the bus
        UsbTransport(EmulatedUsbBackend([brick])).connect()
    assert exc.value.link == "bus"


def test_the_brick_tells_how_often_to_keep_it_awake():
    with Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick(config=BrickConfig(sleep_limit_ms=120_000))]))) as b:
        assert b.sleep_limit_ms == 120_000 and b.keep_alive_every() == 30.0
    with Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick(config=BrickConfig(sleep_limit_ms=3000))]))) as b:
        assert b.keep_alive_every() == pytest.approx(1.0)
    with Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick(config=BrickConfig(sleep_limit_ms=0))]))) as b:
        assert b.keep_alive_every() == 30.0                               # never sleeps: now and then anyway


# ------------------------------------------------------------------------------------------ the rest of the chain
def test_all_well_every_link_is_ok_and_a_run_could_start(capsys):
    d = doctor("none", motors=True)
    assert d.ready and [(c.name, c.state) for c in d.checks] == [
        ("backend", "ok"), ("bus", "ok"), ("open", "ok"), ("claim", "ok"), ("firmware", "ok"), ("battery", "ok"),
        ("gyro", "ok"), ("motors", "ok")]
    assert d.brick == {"name": "NXT", "address": "00:16:53:0A:0B:0C", "firmware": "1.31", "protocol": "1.124",
                       "sleep_limit_ms": 600000}
    code, out = cli(capsys, "--emulated")
    assert code == 0 and "A run can start" in out and "skipped  motors" in out


@pytest.mark.parametrize("mode,kind", [("no-gyro", "nothing plugged in"), ("touch-sensor", "pressed touch sensor"),
                                       ("light-sensor", "light sensor")])
def test_something_else_where_the_gyro_should_be_is_named(mode, kind):
    d = doctor(mode)
    assert d.problem is not None and d.problem.name == "gyro" and kind in d.problem.found
    assert not d.ready


def test_a_gyro_on_another_port_is_found_and_the_fix_says_which():
    d = doctor("gyro-on-s2")
    assert d.problem.name == "gyro" and "S2 reads" in d.problem.cause and 'gyro = "S2"' in d.problem.fix


def test_the_battery_levels_refuse_and_warn():
    low = doctor("low-battery")
    assert low.problem.name == "battery" and "below 6500 mV: balancing is refused" in low.problem.found
    from service.hardware.brick_checks import battery_verdict
    assert battery_verdict(6800)[0] == "warning" and battery_verdict(7500)[0] == "ok"


def test_several_bricks_are_listed_and_one_is_picked_by_serial_or_by_name(capsys):
    d = doctor("two-bricks")
    assert d.problem.name == "bus" and "2 NXTs on USB" in d.problem.found and "--brick" in d.problem.fix
    assert [b["serial"] for b in d.bricks] == ["0016530A0B0C", "00165300AB02"]
    by_serial = doctor("two-bricks", wanted="00:16:53:00:AB:02")
    assert by_serial.ready and by_serial.brick["name"] == "NXT-2"
    by_name = doctor("two-bricks", wanted="NXT-2")
    assert by_name.ready and by_name.brick["address"] == "00:16:53:00:AB:02"
    nobody = doctor("two-bricks", wanted="Wall-E")
    assert nobody.problem.name == "bus" and "no NXT named 'Wall-E'" in nobody.problem.found
    code, out = cli(capsys, "--emulated", "--rehearse", "two-bricks", "--brick", "NXT-2")
    assert code == 0 and "brick 'NXT-2'" in out


def test_motors_that_do_not_turn_where_the_profile_says_are_a_problem():
    from dataclasses import replace

    from sim.physics.profile import RobotProfile, Wiring
    host = rehearse("none")
    d = diagnose(host.backend, replace(RobotProfile(), wiring=Wiring(right_motor=0, left_motor=2)).wiring,
                 motors=True, lay_down=host.lay_down)
    assert d.problem.name == "motors" and "not the right wheel's on A" in d.problem.found


def test_every_rehearsal_runs_and_doctor_exits_non_zero_for_each_problem(capsys):
    for name in REHEARSALS:
        d = doctor(name)
        expected_ready = name in ("none", "windows-reset")
        assert d.ready is expected_ready, (name, d.words())
        assert len(d.checks) == 8 and d.words()


def test_the_emulated_host_faults_change_nothing_when_unset():
    """UsbHostFaults() is the emulated bus as before: the brick opens, resets and answers."""
    backend = EmulatedUsbBackend([EmulatedBrick()], host=UsbHostFaults())
    transport = UsbTransport(backend, reset=True)
    with Brick(transport) as b:
        assert b.battery() > 7000 and transport.dev.address == 2          # reset, and the same device after it
