"""Service settings: CLI flags over environment variables (NXT_BALANCE_*) over defaults."""
from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path

import web

PLANT_KINDS = ("sim", "emulated", "nxt")
LOOP_PLACES = ("process", "thread")     # the loop's own process, or a thread of the service's


@dataclass
class Settings:
    plant: str = "sim"                  # sim | emulated | nxt
    fidelity: str = "full"              # for plant=sim: reduced | full | nxt
    host: str = "127.0.0.1"
    port: int = 8000
    runs_dir: Path = Path("runs")
    token: str | None = None            # required on every /api route and the WebSocket beyond loopback
    cors_origins: list[str] = field(default_factory=list)     # also the origins allowed to change state
    allowed_hosts: list[str] = field(default_factory=list)    # Host names beyond loopback ("*": any)
    max_body_bytes: int = 64 * 1024
    web_dir: Path = web.DIR
    faults: list[str] = field(default_factory=list)          # emulated plant: NAME=VALUE (service/faults.py)
    robot: list[str] = field(default_factory=list)           # a profile FILE and/or NAME=VALUE changes
    emulated_robot: str | None = None                        # emulated: FILE or random:SEED[,wiring=...]
    foxglove_port: int = 0                                   # Foxglove live server (0 = off; serve: 8765)
    foxglove_host: str = "127.0.0.1"                         # loopback unless asked otherwise explicitly
    foxglove_control: bool | None = None                     # None: on for sim/emulated, off for the robot
    shadow: bool = True                                      # step the design model beside each run
    drive_deadman: float = 0.5                               # s a drive command lasts without a fresh one
    loop: str = "thread"                                     # where realtime runs loop: process | thread
    dask: str | None = None                                  # auto-tune's Dask scheduler (None: a LocalCluster)
    brick: str | None = None                                 # NXT plants: the brick's name or serial (several)
    #                                                          (`serve`: process, NXT_BALANCE_LOOP)

    @classmethod
    def from_env(cls, **overrides) -> Settings:
        env = os.environ
        s = cls(
            plant=env.get("NXT_BALANCE_PLANT", "sim"),
            fidelity=env.get("NXT_BALANCE_FIDELITY", "full"),
            host=env.get("NXT_BALANCE_HOST", "127.0.0.1"),
            port=int(env.get("NXT_BALANCE_PORT", "8000")),
            runs_dir=Path(env.get("NXT_BALANCE_RUNS_DIR", "runs")),
            token=env.get("NXT_BALANCE_TOKEN") or None,
            cors_origins=[o for o in env.get("NXT_BALANCE_CORS_ORIGINS", "").split(",") if o],
            allowed_hosts=[h.strip() for h in env.get("NXT_BALANCE_ALLOWED_HOSTS", "").split(",") if h.strip()],
            web_dir=Path(env.get("NXT_BALANCE_WEB_DIR", str(web.DIR))),
            foxglove_port=int(env.get("NXT_BALANCE_FOXGLOVE_PORT", "8765")),
            foxglove_host=env.get("NXT_BALANCE_FOXGLOVE_HOST", "127.0.0.1"),
            foxglove_control={"1": True, "0": False}.get(env.get("NXT_BALANCE_FOXGLOVE_CONTROL", "")),
            shadow=env.get("NXT_BALANCE_SHADOW", "1") != "0",
            loop=env.get("NXT_BALANCE_LOOP", "process"),
            robot=[r.strip() for r in env.get("NXT_BALANCE_ROBOT", "").split(",") if r.strip()],
            emulated_robot=env.get("NXT_BALANCE_EMULATED_ROBOT") or None,
            drive_deadman=float(env.get("NXT_BALANCE_DRIVE_DEADMAN", "0.5")),
            dask=env.get("NXT_BALANCE_DASK") or None,
            brick=env.get("NXT_BALANCE_BRICK") or None,
        )
        for key, value in overrides.items():
            if value is not None and value != []:
                setattr(s, key, Path(value) if key == "runs_dir" else value)
        s.validate()
        return s

    def validate(self) -> None:
        if self.plant not in PLANT_KINDS:
            raise ValueError(f"plant must be one of {', '.join(PLANT_KINDS)}; got {self.plant!r}")
        if self.loop not in LOOP_PLACES:
            raise ValueError(f"loop must be one of {', '.join(LOOP_PLACES)}; got {self.loop!r}")
        if not 0.05 <= self.drive_deadman <= 10.0:
            raise ValueError(f"drive deadman must be within [0.05, 10] s; got {self.drive_deadman}")
        if self.dask is not None and not self.dask.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            raise ValueError(f"dask must be a scheduler address such as tcp://host:8786; got {self.dask!r}")
        if not 0 <= self.foxglove_port <= 65535:
            raise ValueError(f"foxglove port must be within [0, 65535] (0 = off); got {self.foxglove_port}")
        if self.faults and self.plant != "emulated":        # (their syntax: service/hardware/faults.py)
            raise ValueError(f"--fault needs --plant emulated (faults are injected into the emulated brick); "
                             f"the plant is {self.plant}")
        from sim.errors import SimError
        if self.robot:
            _ = self.robot_file                               # one file at most: refused with its own message
            try:
                self.robot_profile()
            except SimError as exc:
                raise ValueError(f"--robot: {exc}") from None
        if self.emulated_robot is not None:
            if self.plant != "emulated":
                raise ValueError(f"--emulated-robot needs --plant emulated (it is the robot inside the emulated "
                                 f"brick); the plant is {self.plant}")
            try:
                self.rehearsal_robot()
            except SimError as exc:
                raise ValueError(f"--emulated-robot: {exc}") from None
        if not self.is_loopback and not self.token:
            raise ValueError(f"bound to {self.host}, which is not loopback: set NXT_BALANCE_TOKEN so that "
                             "every /api route and the WebSocket require it")

    @property
    def robot_file(self) -> Path | None:
        """The profile file given with --robot (the one item that is not NAME=VALUE), where changes are saved."""
        from sim.errors import SimError
        from sim.physics.profile import profile_file
        try:
            path = profile_file(self.robot)
        except SimError as exc:
            raise ValueError(f"--robot: {exc.message}") from None
        return Path(path) if path is not None else None

    def robot_profile(self):  # -> sim.physics.profile.RobotProfile (imported late: settings load before sim)
        """The profile the service starts with: the file's (or the defaults), then the NAME=VALUE changes."""
        from sim.physics.profile import profile_from_arguments
        return profile_from_arguments(self.robot)

    def rehearsal_robot(self):  # -> sim.physics.profile.RobotProfile | None
        from sim.physics.profile import parse_rehearsal
        return parse_rehearsal(self.emulated_robot) if self.emulated_robot is not None else None

    @property
    def is_loopback(self) -> bool:
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False
