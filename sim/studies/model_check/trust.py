"""The model-trust figure: how much of a run the profile's drivetrain cannot explain, against what an exact one
leaves (the gyro's own noise).

A free-running copy of the loop (the shadow, shadow.py) parts from a robot with gear play whatever the model:
the play's hunting and the sensors' noise are chaotic, so its gap is ~1 deg with the model exact.  A prediction
re-anchored on the host's estimate each sample fares little better: the estimate's own errors (the play's hidden
state above all) are larger than what a 25 % wrong body changes in 0.1-0.3 s (measured: Table 1's error
0.9-1.4x the truth's on random:0-9).

So each window of WINDOW samples (every STRIDE) is fitted: the start (body angle and rates, where the motor
side sits in the play, the rotor's rate, the yaw rate, the gyro offset; sim/kernels/trust_kernel.py) that makes
the profile's `nxt` physics, driven by each wheel's PWM as the brick got it at the ticks it got it, best
reproduce the window's gyro counts and both tachos.  No start explains a wrong model's window; an exact
model's is explained down to the gyro's noise.  A window's figure is its gyro residual's RMS in counts.

A stretch's figure is the QUANTILE (10 %) of its windows', not their median.  About half of a balancing run's
windows hold a stick-slip or an impact in the play, or the yaw's friction letting go, whose timing the replay
gets only from a start within a hair of the truth (measured: from the true state, 5 mV of battery error put
one window at 4.7 counts against 0.6), which a local fit does not always find, exact model or not.  The
regular windows are fitted to the noise by the right model and by no start of a wrong one; the lower
quantile is theirs.  The windows' median and 90th percentile go in the summary beside it.

The floor, what an exact model shows, is the gyro's own noise: the profile's gyro noise with the ADC's rounding,
sqrt(noise^2 + 1/12) counts (``floor_counts``).  The bring-up's gyro-scale step measures the noise on the robot
at rest; a run's calibration does not serve: the person holding the robot up moves it.

Measured over a real server (`serve --plant emulated --emulated-robot random:N`, N = 0-9, one 20 s run each;
benchmarks/bench_model_trust.py server): the profile equal to the truth 0.80-1.07x the floor, Table 1's
profile on the same robots 4.1-9.9x.  On the simulated plant with a random steer (the same script, sim):
docs/model_trust.md.

Pure computation: samples in, figures out.  The service feeds it from a run's state records on its own
thread (service/runs/trust.py).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.kernels.trust_kernel import N_START, fit_window, start_from_state
from sim.physics.drivetrain import GAP, open_circuit_mv, robot_constants
from sim.physics.nxt_io import TICK
from sim.physics.params import PhysicalParams
from sim.physics.plants import NxtConfig
from sim.physics.yaw import HALF_TRACK, turning_constants, yaw_constants
from sim.studies.identify import PHASES

WINDOW = 40                 # samples fitted together: 0.4 s at 10 ms, several of the body's time constants
STRIDE = WINDOW // 2         # a window every 0.2 s, each starting mid-way in the last one (where its fit knows most)
LIVE_WINDOWS = 25           # the live figure: over the last 10 s of windows
QUANTILE = 10               # % of the windows: the figure is this quantile of their residuals (see the docstring)
MAX_ITERATIONS = 30
PHASE_WINDOWS = 10          # windows the phase is chosen on (by the median of their figures at each)
# the battery's open-circuit voltage: the median over this many samples' readings, each taken back to no load
# (a reading under load is lower; one reading's error, a few tens of mV, moves the stick-slip of a window)
BATTERY_SAMPLES = 500
GOOD_ENOUGH = 1.5           # x the floor: a window whose first start fits this well tries no other
DEFAULT_READ_TO_WRITE = NxtConfig().link_delay   # s: where a run's records carry no link timing (the simulated plant's)


def floor_counts(gyro_noise: float) -> float:
    """What an exact model leaves, counts: a reading's noise (its standard deviation before the ADC rounds it)
    and the rounding's (uniform over one count)."""
    return math.sqrt(gyro_noise * gyro_noise + 1.0 / 12.0)


@dataclass(frozen=True)
class TrustSample:
    """One sample of a run as the fit takes it: the sensors (raw gyro counts, each wheel's tacho in whole
    degrees, the battery reading), each wheel's PWM (whole percent, > 0 forward), and when the read started
    and how long it took to the motor command (s; None: no link timing recorded)."""

    k: int
    gyro_raw: float
    tacho_right: float
    tacho_left: float
    right_power: float
    left_power: float
    battery_mv: float
    read_at: float
    read_to_write: float | None = None

    @classmethod
    def of(cls, k: int, gyro_raw: float, tachos: tuple[float, float], volts: float, battery_mv: float,
           command: float | None, steer: float | None, read_at: float, read_to_write: float | None) -> TrustSample:
        """A sample from what a run records: each wheel's PWM from the command (volts) and the yaw loop's steer
        where it steered, else from the volts the brick was sent (sim/studies/identify.py ``wheel_powers``)."""
        from sim.studies.identify import wheel_powers
        steered = command is not None and steer is not None and steer != 0.0
        right, left = wheel_powers(volts, battery_mv, command if steered else None, steer if steered else None)
        return cls(k, float(gyro_raw), float(tachos[0]), float(tachos[1]), right, left, float(battery_mv), read_at,
                   read_to_write)


@dataclass(frozen=True)
class WindowFigure:
    k: int                          # the window's first sample
    rms_counts: float               # the gyro residual's RMS over the window, counts


@dataclass
class ModelTrust:
    """Windows fitted as samples come (``add``); ``figure`` over the last ones, ``summary`` over the run."""

    params: PhysicalParams
    gyro_scale: float               # counts per deg/s, in the robot's sense (the profile's scale times its sign)
    sample_time: float = 0.01
    floor_counts: float = field(default_factory=lambda: floor_counts(0.5))
    window: int = WINDOW
    stride: int = STRIDE
    # s: where the host's clock falls in the brick's tick, which no record holds: the first PHASE_WINDOWS windows
    # are fitted at each of these and the one that fits them best is kept (one phase: no search)
    phases: tuple[float, ...] = tuple(float(p) for p in PHASES)
    # how the samples were taken: "nxt", five telegrams a sample, paced a tick or more apart (``_ticks``); or
    # "simulated", the simulated plant's reads at once and both commands acting from the first tick at or after
    # their arrival
    link: str = "nxt"
    constants: np.ndarray = field(init=False)
    turning: np.ndarray = field(init=False)
    yaw: np.ndarray = field(init=False)
    strengths: np.ndarray = field(init=False)
    samples: deque[TrustSample] = field(init=False)
    open_circuit: deque[float] = field(init=False)
    windows: list[WindowFigure] = field(default_factory=list, init=False)
    pushes: set[int] = field(default_factory=set, init=False)      # samples an outside push came at (``mark_push``)
    # the last window's fit: (its first sample, path, yaw path, gyro offset), where the next one starts
    _path: tuple[int, np.ndarray, np.ndarray, float] | None = field(default=None, init=False)
    _since: int = field(default=0, init=False)
    _phase_figures: list[np.ndarray] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        self.constants = robot_constants(self.params)
        self.turning = turning_constants(self.constants)
        self.yaw = yaw_constants(self.params)
        self.strengths = np.array([self.params.right_motor_strength, self.params.left_motor_strength])
        self.samples = deque(maxlen=self.window + 1)        # the window and the sample before it
        self.open_circuit = deque(maxlen=BATTERY_SAMPLES)

    def add(self, sample: TrustSample) -> WindowFigure | None:
        """Take one sample; when a window's worth has come since the last, fit it and return its figure."""
        if self.samples and sample.k != self.samples[-1].k + 1:
            self.samples.clear()                # a missed deadline's gap: the replay needs every sample
            self._path = None
        if self.samples:        # the motor sides' rate from the tachos, for the reading's load
            last = self.samples[-1]
            omega = math.radians(0.5 * (sample.tacho_right - last.tacho_right + sample.tacho_left - last.tacho_left)
                                 / self.sample_time)
            duty = 0.5 * (last.right_power + last.left_power) / 100.0
            self.open_circuit.append(open_circuit_mv(self.constants, sample.battery_mv, duty, omega))
        self.samples.append(sample)
        self._since += 1
        if len(self.samples) <= self.window or self._since < self.stride:
            return None
        self._since = 0
        found = self._fit(list(self.samples))
        if found is not None:
            self.windows.append(found)
        return found

    def mark_push(self, k: int) -> None:
        """An outside push at sample k (no model explains it): no window that holds it is fitted."""
        self.pushes.add(k)

    def figure(self, last: int | None = LIVE_WINDOWS) -> float | None:
        """The figure, counts: the QUANTILE of the window residuals over the last ``last`` windows (None: all);
        None before any."""
        chosen = self.windows if last is None else self.windows[-last:]
        return float(np.percentile([w.rms_counts for w in chosen], QUANTILE)) if chosen else None

    def summary(self) -> dict[str, Any]:
        """The run's figure, its ratio to the floor, and how the windows spread (their median and 90th percentile)."""
        figure = self.figure(None)
        rms = np.array([w.rms_counts for w in self.windows])
        return {"figure_counts": figure, "floor_counts": self.floor_counts,
                "ratio": None if figure is None else figure / self.floor_counts,
                "windows": len(self.windows), "window_s": self.window * self.sample_time,
                "median_counts": float(np.median(rms)) if len(rms) else None,
                "p90_counts": float(np.percentile(rms, 90)) if len(rms) else None}

    # -- one window --------------------------------------------------------------------------------
    def _fit(self, samples: list[TrustSample]) -> WindowFigure | None:
        before, window = samples[0], samples[1:]
        if any(s.k in self.pushes for s in samples):
            self._path = None
            return None
        gyro = np.array([s.gyro_raw for s in window])
        tachos = np.array([[s.tacho_right, s.tacho_left] for s in window])
        right = np.array([before.right_power] + [s.right_power for s in window])
        left = np.array([before.left_power] + [s.left_power for s in window])
        c = self.constants
        voc = float(np.median(self.open_circuit))
        starts = self._starts(window[0].k, gyro, tachos)
        fits = []
        robot = (c, self.turning, self.yaw, self.strengths)
        for phase in self.phases:
            inputs = (right, left, self._ticks(window, phase), gyro, tachos, voc, TICK, self.gyro_scale)
            fits.append(fit_window(robot, inputs, starts, GOOD_ENOUGH * self.floor_counts, MAX_ITERATIONS))
        if len(fits) > 1:
            self._choose_phase(np.array([f[1] for f in fits]))
        q, rms, path, yaw_path = min(fits, key=lambda f: f[1])
        if not math.isfinite(rms):
            self._path = None
            return None
        self._path = (window[0].k, path, yaw_path, float(q[5]))
        return WindowFigure(window[0].k, float(rms))

    def _choose_phase(self, rms: np.ndarray) -> None:
        """A window's figure at each phase; after PHASE_WINDOWS of them the phase whose median is least is kept."""
        self._phase_figures.append(np.where(np.isfinite(rms), rms, 1e9))
        if len(self._phase_figures) >= PHASE_WINDOWS:
            self.phases = (self.phases[int(np.argmin(np.median(np.array(self._phase_figures), axis=0)))],)

    def _ticks(self, window: list[TrustSample], phase: float) -> np.ndarray:
        """Each sample's ticks (n x 5, from the window's first gyro read; sim/kernels/trust_kernel.py): the gyro's,
        the right and the left tacho's reads, the first ticks of the right and the left motor's new duty.

        On an NXT (service/hardware/nxt.py, nxt_link/emulator.py) a sample is five telegrams, gyro, right tacho,
        left tacho, right motor, left motor, each handled at least a tick after the last (the firmware reads one
        packet per tick), from when the read began to when the write ended: four intervals of read_to_write / 4
        (the law's computing is a fraction of one).  A read sees the state after the whole ticks before it; a
        duty acts from the tick its telegram was handled in.  ``phase``: where the host's clock falls in the
        brick's tick, which no record holds."""
        at = np.array([s.read_at for s in window]) + phase
        rtw = np.array([DEFAULT_READ_TO_WRITE if s.read_to_write is None else s.read_to_write for s in window])
        ticks = np.empty((len(window), 5), dtype=np.int64)
        if self.link == "nxt":
            step = np.maximum(rtw / 4.0, TICK)
            for column, offset in enumerate((0.0, 1.0, 2.0, 3.0, 4.0)):
                ticks[:, column] = np.floor((at + offset * step) / TICK + 1e-9)
        else:
            ticks[:, :3] = np.floor(at / TICK + 1e-9)[:, None]
            ticks[:, 3:] = np.ceil((at + rtw) / TICK - 1e-9)[:, None]
        relative: np.ndarray = ticks - ticks[0, 0]
        return relative

    def _starts(self, k0: int, gyro: np.ndarray, tachos: np.ndarray) -> np.ndarray:
        """Where the fit starts: the last window's fitted path at this window's first sample, then the play at
        either flank and in the gap, the rates from the first samples' gyro and tachos.  With the last path to
        start from, one of the three others in turn (a fit that lost the robot finds it again within a few windows;
        each start costs ~15 ms)."""
        rows = []
        psi0 = math.radians(0.5 * (tachos[0, 0] + tachos[0, 1]))
        turn0 = math.radians(0.5 * (tachos[0, 0] - tachos[0, 1]))
        gap = float(self.constants[GAP])
        if self._path is not None:
            k_path, path, yaw_path, offset = self._path
            if 0 <= k0 - k_path < path.shape[0]:
                rows.append(start_from_state(path[k0 - k_path], yaw_path[k0 - k_path], psi0, turn0, gap, self.yaw,
                                             offset))
        offset = float(np.median(gyro))
        phi_dot = math.radians((gyro[0] - offset) / self.gyro_scale)
        span = min(4, len(gyro) - 1)
        slope = (tachos[span] - tachos[0]) / (span * self.sample_time) if span > 0 else np.zeros(2)
        omega = math.radians(0.5 * (slope[0] + slope[1]))
        yaw_rate = math.radians(0.5 * (slope[0] - slope[1])) / float(self.yaw[HALF_TRACK])
        plays = (-0.5 * gap - 1e-4, 0.5 * gap + 1e-4, 0.0)
        for play in (plays if not rows else plays[len(self.windows) % 3:][:1]):
            rows.append(np.array([0.0, phi_dot, omega + phi_dot, play, omega, offset, 0.5, yaw_rate, 0.0, 0.0]))
        starts = np.array(rows)
        assert starts.shape[1] == N_START + 1
        return starts


# --------------------------------------------------------------------------- the play from a balancing run
PLAY_GRID_DEG = np.geomspace(1.0, 10.0, 9)      # the plays tried (27 % apart), then two about the best
PLAY_SECONDS = 20.0                             # of the run, after its first second (the balancer settling)


def samples_of(rec: Any) -> list[TrustSample]:
    """A recorded run (sim/studies/identify.py ``Recording`` with both tachos) as the fit's samples, each wheel's PWM
    as the service wrote it."""
    if rec.tachos is None:
        raise ValueError("the recording has no tacho of each wheel")
    steered = rec.command is not None and rec.steer is not None
    return [TrustSample.of(int(round(rec.read_at[i] / rec.sample_time)), rec.gyro_raw[i], tuple(rec.tachos[i]),
                           float(rec.volts[i]), float(rec.battery_mv[i]),
                           float(rec.command[i]) if steered else None, float(rec.steer[i]) if steered else None,
                           float(rec.read_at[i]), float(rec.read_to_write[i]))
            for i in range(len(rec.gyro_raw))]


def play_from_windows(samples: list[TrustSample], params: PhysicalParams, gyro_scale: float,
                      sample_time: float = 0.01, workers: int = 2, link: str = "nxt",
                      seconds: float = PLAY_SECONDS) -> tuple[float, tuple[float, float], dict[float, float]]:
    """The gear play (deg) with which the profile's physics best explains a balancing run's windows: the least
    median window figure over PLAY_GRID_DEG, then twice two plays about the best, each pair half the last's
    step away (to ~3 %); the rest of the profile as it is (the body and motor found before).  The plays run on
    ``workers`` threads (the fit releases the GIL).  Returns the play, the plays either side of it that were
    tried (what the run tells apart), and the figure (counts) at each play tried.  ``link``: ModelTrust's;
    ``seconds``: of the run used (after its first)."""
    from concurrent.futures import ThreadPoolExecutor
    start = int(1.0 / sample_time)
    chosen = samples[start:start + int(seconds / sample_time)]
    figures: dict[float, float] = {}

    def trust_at(gap: float, phases: tuple[float, ...]) -> ModelTrust:
        trust = ModelTrust(params.with_changes(gap_deg=gap), gyro_scale, sample_time, phases=phases, link=link)
        for sample in chosen:
            trust.add(sample)
        rms = [w.rms_counts for w in trust.windows]
        figures[gap] = float(np.median(rms)) if rms else math.inf
        return trust

    first = float(PLAY_GRID_DEG[len(PLAY_GRID_DEG) // 2])
    phase = trust_at(first, tuple(float(p) for p in PHASES) if link == "nxt" else (0.0,)).phases   # kept for the rest
    with ThreadPoolExecutor(workers) as pool:
        list(pool.map(lambda g: trust_at(float(g), phase), [g for g in PLAY_GRID_DEG if g != first]))
        step = float(PLAY_GRID_DEG[1] / PLAY_GRID_DEG[0])
        for _ in range(2):
            step = step ** 0.5
            best = min(figures, key=lambda g: figures[g])
            list(pool.map(lambda g: trust_at(g, phase), (best / step, best * step)))
    gaps = sorted(figures)
    i = gaps.index(min(figures, key=lambda g: figures[g]))
    return gaps[i], (gaps[max(i - 1, 0)], gaps[min(i + 1, len(gaps) - 1)]), figures
