"""Link benchmark (not part of the test suite): time per direct command and per
control cycle through codec + pyusb + emulated brick, against a baseline in
the same run (the emulator's handle() alone, no pyusb).  Target: <= 150 us per
control cycle.  The cycle timed is the service's own path: the NXT plant's
read() (Brick.read_sensors: the gyro and both tachos) and write()
(Brick.drive_wheels: one telegram per wheel), as the loop calls them, beside
Brick.control_cycle's three-telegram fast cycle (one tacho, one telegram to all
ports), which cannot steer.

Run (from the project root): .venv/bin/python -m benchmarks.bench_link
"""
from __future__ import annotations

import statistics
import time

from nxt_link import protocol as P
from nxt_link.brick import Brick
from nxt_link.emulator import BrickConfig, EmulatedBrick
from nxt_link.transport import UsbTransport
from nxt_link.usb_backend import EmulatedUsbBackend
from service.hardware import EmulatedNxtHardware, NxtHardware, PlantConfig

N = 5000


def per_call(fn, n=N):
    samples = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    return statistics.median(samples), min(samples)


def main() -> None:
    emu = EmulatedBrick()
    backend = EmulatedUsbBackend([emu])
    brick = Brick(UsbTransport(backend))
    brick.open()
    tg = P.get_input_values(3)
    base, _ = per_call(lambda: emu.handle(tg))
    cmd, cmd_min = per_call(brick.gyro_raw)
    write, _ = per_call(lambda: brick.set_power(10, (1,)))
    cycle, cycle_min = per_call(lambda: brick.control_cycle(lambda _sensors: 10), n=2000)
    brick.close()
    five = Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick()])), fast_cycle=False)
    five.open()
    five_cycle, _ = per_call(lambda: five.control_cycle(lambda _sensors: 10), n=2000)
    five.close()
    paced_five = Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick(config=BrickConfig(telegram_period=0.001))])),
                       fast_cycle=False)
    paced_five.open()
    paced_five_cycle, _ = per_call(lambda: paced_five.control_cycle(lambda _sensors: 10), n=200)
    paced_five.close()
    paced_three = Brick(UsbTransport(EmulatedUsbBackend([EmulatedBrick(config=BrickConfig(telegram_period=0.001))])))
    paced_three.open()
    paced_three_cycle, _ = per_call(lambda: paced_three.control_cycle(lambda _sensors: 10), n=200)
    paced_three.close()
    plant = NxtHardware(PlantConfig(kind="emulated"), 0.01, EmulatedUsbBackend([EmulatedBrick()]))
    plant.start(0.0, 0.0)
    service_cycle, service_min = per_call(lambda: plant.write(plant.read().phi), n=2000)
    plant.close()
    paced_plant = EmulatedNxtHardware(PlantConfig(kind="emulated"), 0.01)
    paced_plant.start(0.0, 0.0)
    paced_cycle, _ = per_call(lambda: paced_plant.write(paced_plant.read().phi), n=200)
    paced_plant.close()
    print("== NXT link through codec + pyusb + emulated brick")
    print(f"emulator handle() alone (baseline):   {base * 1e6:7.1f} us")
    print(f"GETINPUTVALUES round trip:            {cmd * 1e6:7.1f} us (min {cmd_min * 1e6:.1f}); "
          f"{cmd / base:.1f} x baseline")
    print(f"SETOUTPUTSTATE, no reply:             {write * 1e6:7.1f} us")
    print(f"Brick.control_cycle (2 reads + 1 write to all ports): {cycle * 1e6:7.1f} us "
          f"(min {cycle_min * 1e6:.1f}); target <= 150 us -> {'OK' if cycle <= 150e-6 else 'over'}")
    print(f"the five-telegram cycle (3 reads + 2 writes):         {five_cycle * 1e6:7.1f} us; "
          f"{five_cycle / cycle:.2f} x")
    print(f"service NXT plant read() + write() (five telegrams: both tachos, each wheel's motor): "
          f"{service_cycle * 1e6:7.1f} us (min {service_min * 1e6:.1f}); {service_cycle / five_cycle:.2f} x the "
          f"five-telegram cycle (the estimator, odometry and the motor model on top)")
    print(f"with the firmware's 1 telegram/ms pacing (what `--plant emulated` runs): the service's plant "
          f"{paced_cycle * 1e3:.2f} ms, the five-telegram cycle {paced_five_cycle * 1e3:.2f} ms, the three-telegram "
          f"cycle (one tacho, one motor telegram to all ports: no steering) {paced_three_cycle * 1e3:.2f} ms; "
          f"driving costs {(paced_five_cycle - paced_three_cycle) * 1e3:.2f} ms of the brick's time a sample")


if __name__ == "__main__":
    main()
