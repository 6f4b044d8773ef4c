"""Link benchmark (not part of the test suite): time per direct command and per
control cycle through codec + pyusb + emulated brick, against a baseline in
the same run (the emulator's handle() alone, no pyusb).  Target: <= 150 us per
control cycle.

Run: .venv/bin/python benchmarks/bench_link.py
"""
from __future__ import annotations

import statistics
import time

from nxt_link import protocol as P
from nxt_link.brick import Brick
from nxt_link.emulator import BrickConfig, EmulatedBrick
from nxt_link.transport import UsbTransport
from nxt_link.usb_backend import EmulatedUsbBackend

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
    cycle, cycle_min = per_call(lambda: brick.control_cycle(10), n=2000)
    brick.close()
    paced = EmulatedBrick(config=BrickConfig(telegram_period=0.001))
    paced_brick = Brick(UsbTransport(EmulatedUsbBackend([paced])))
    paced_brick.open()
    paced_cycle, _ = per_call(lambda: paced_brick.control_cycle(10), n=200)
    paced_brick.close()
    print("== NXT link through codec + pyusb + emulated brick")
    print(f"emulator handle() alone (baseline):   {base * 1e6:7.1f} us")
    print(f"GETINPUTVALUES round trip:            {cmd * 1e6:7.1f} us (min {cmd_min * 1e6:.1f}); "
          f"{cmd / base:.1f} x baseline")
    print(f"SETOUTPUTSTATE, no reply:             {write * 1e6:7.1f} us")
    print(f"control cycle (3 reads + 2 writes):   {cycle * 1e6:7.1f} us (min {cycle_min * 1e6:.1f}); "
          f"target <= 150 us -> {'OK' if cycle <= 150e-6 else 'over'}")
    print(f"same cycle with the firmware's 1 telegram/ms pacing: {paced_cycle * 1e3:.2f} ms "
          "(what the service's emulated plant uses)")


if __name__ == "__main__":
    main()
