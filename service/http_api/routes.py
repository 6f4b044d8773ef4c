"""REST routes under /api and the telemetry WebSocket: they translate HTTP to the facade and back, nothing more.

Errors travel as exceptions to the handlers of handlers.py.
"""
from __future__ import annotations

import asyncio
import json
from typing import Any

from fastapi import APIRouter, Depends, Query, Request, WebSocket
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, PlainTextResponse, Response

from ..domain import ServiceCore
from ..hardware import FaultSpec
from ..records import RUN_ID_PATTERN, RunInfo
from ..requests import commands
from ..requests.schemas import (
    AdjustRequest,
    ApplyFitRequest,
    BringUpRequest,
    DesignRequest,
    DisturbRequest,
    DriveRequest,
    DriveSettingsRequest,
    ExperimentRequest,
    FitRequest,
    GainsRequest,
    LimitRequest,
    PlantRequest,
    ReplayRequest,
    RobotRequest,
    RobustnessRequest,
    RunStartRequest,
    SetupContinueRequest,
    SimulateRequest,
    TuneApplyRequest,
    TuneRequest,
    UndoRequest,
)
from .security import bearer, openapi_responses, token_matches


def core(request: Request) -> ServiceCore:
    return request.app.state.core


# Host, Origin, content type and token are checked before any route by security.py
router = APIRouter(prefix="/api", responses=openapi_responses())
RunId = PathParam(..., pattern=RUN_ID_PATTERN, description="e.g. 20261213-101500-a1b2c3")


@router.get("/status", summary="Plant, active run, controller, last sample, loop timing")
def status(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.status()


# -------------------------------------------------------------------------- plant and model
@router.get("/plant", summary="The plant the service owns")
def get_plant(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    """On an NXT plant, ``link`` is the diagnosis of the chain to the brick (what is found, the problem, its cause
    and fix); on any other, ``available.nxt`` says whether a real NXT is on USB, and if not why."""
    info = c.link.plant_info()
    bus = c.link.real_bus() if info["kind"] != "nxt" else info["link"]
    return {**info, "available": {"kinds": ["sim", "emulated", "nxt"], "fidelities": ["reduced", "full", "nxt"],
                                  "nxt_found": bool(bus and bus["bricks"]), "nxt": bus}}


@router.put("/plant", summary="Change the plant (only while no run is active)")
def put_plant(body: PlantRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.set_plant(commands.plant_config(body, c))


@router.get("/plant/faults", summary="Faults injected into the emulated brick")
def get_faults(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.plant.get_faults()


@router.put("/plant/faults", summary="Inject faults into the emulated brick (latency, dropped, corrupt or "
                                     "wrong-status replies, unplug); {} clears them")
def put_faults(body: FaultSpec, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.set_faults(body)


# -------------------------------------------------------------------------- the robot profile
@router.get("/robot", summary="The robot profile: every physical parameter with its unit and provenance, the "
                              "wiring, the bring-up check, the recent changes")
def get_robot(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.robot_setup.info()


@router.put("/robot", summary="Change the robot profile (between runs): parameters entered, or a whole TOML file")
def put_robot(body: RobotRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.robot(c, body)


@router.post("/robot/undo", summary="Go back one change of the robot profile")
def undo_robot(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.robot_setup.undo()


@router.post("/robot/experiments", status_code=201, response_model=RunInfo,
             summary="Start an identification experiment (a run recorded with its excitation)")
def start_experiment(body: ExperimentRequest, c: ServiceCore = Depends(core)) -> RunInfo:
    return commands.experiment(c, body)


BRING_UP_PROMPTS = {"gyro_sign": "tilt the robot forward (nose down) now",
                    "gyro_scale": "hold the robot still, then turn it one full turn about its axle, slowly (3 s or "
                                  "more), and hold it as it was"}


@router.post("/robot/bring-up", summary="One step of the bring-up check of a new robot (motors, gyro_sign, then "
                                        "directions; gyro_scale calibrates the gyro); its findings go into the "
                                        "profile, and a robot that failed is refused runs")
async def bring_up(body: BringUpRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    prompt = BRING_UP_PROMPTS.get(body.step)
    if prompt:
        c.hub.publish("event", {"type": "bring_up", "message": prompt})
    return await asyncio.to_thread(c.robot_setup.bring_up, body.step, body.robot_lying, body.reading_time())


# -------------------------------------------------------------------------- the guided setup (a background job)
@router.post("/robot/setup", status_code=201, summary="Start the guided setup of the robot: a job of steps, each "
                                                       "waiting for the person (POST .../continue), with progress "
                                                       "on the WebSocket ('setup' messages)")
def start_setup(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.setup.start()


@router.get("/robot/setup", summary="The setup job: its state, every step (instructions, state, what it found) and "
                                    "the current one")
def get_setup(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.setup.get()


@router.post("/robot/setup/continue", summary="The person did what the waiting step asks: run it (a failed step: "
                                              "again; ``step``: go back to an earlier one)")
def continue_setup(body: SetupContinueRequest | None = None, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    body = body or SetupContinueRequest()
    return c.setup.proceed(body.inputs, body.step)


@router.post("/robot/setup/skip", summary="Skip the waiting step (refused for a step a later one needs that never "
                                          "passed on this robot)")
def skip_setup(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.setup.skip()


@router.delete("/robot/setup", summary="Cancel the setup: a running step ends at its next telegram, motors off")
async def cancel_setup(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return await asyncio.to_thread(c.setup.cancel)


@router.get("/robot/experiments", summary="The identification experiments recorded on this robot, newest first "
                                          "(what a fit with no runs takes: the latest of each kind)")
def list_experiments(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.robot_setup.experiments.listing()


@router.post("/robot/fit", summary="Fit the robot profile to recorded experiments (nothing changes until applied)")
async def fit_robot(body: FitRequest | None = None, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    """Without ``runs``: the latest experiment of each kind recorded on this robot (GET /api/robot/experiments),
    the body tests with the scale's readings (``body``) included."""
    if body is None or not body.runs:
        scale = {str(k): v for k, v in body.body.items()} if body is not None and body.body else None
        return await asyncio.to_thread(c.robot_setup.fit_latest, scale)
    return await asyncio.to_thread(c.robot_setup.fit, list(body.runs))


@router.post("/robot/fit/{fit_id}/apply", summary="Put a fit's values into the profile (journaled; undo: POST "
                                                  "/api/robot/undo), optionally redesigning the controller")
def apply_fit(fit_id: str = PathParam(..., pattern=r"^\d{1,9}$"), body: ApplyFitRequest | None = None,
              c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.robot_setup.apply_fit(fit_id, body.redesign if body else False)


@router.post("/robot/redesign", summary="Design the balancer (applied) and the paper's PID on the live profile")
def redesign(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.designs.redesign()


@router.get("/robot/profile.toml", summary="The robot profile as a file to keep (TOML)")
def robot_file(c: ServiceCore = Depends(core)) -> Response:
    return PlainTextResponse(c.robot.profile.to_toml(), media_type="application/toml",
                             headers={"content-disposition": 'attachment; filename="robot.toml"'})


@router.get("/model", summary="The current plant's model, discretization and controllability")
def get_model(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.designs.model_info()


@router.post("/plant/disturb", summary="A push: the body rate jumps (simulated plants)")
def disturb(body: DisturbRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.disturb(body.phi_dot_change)


@router.put("/drive", summary="Drive while balancing: forward speed (m/s) and turn rate (rad/s, > 0 left); in force "
                           "for the dead-man time (GET /api/drive), then the references return to zero")
def drive(body: DriveRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.driving.command(body.speed, body.turn, body.source)


@router.get("/drive", summary="Whether the live controller can drive, the limits, the dead-man time, the last command")
def drive_status(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.driving.status()


@router.put("/drive/settings", summary="Set the dead-man time (s) for the run in progress and the next ones")
def drive_settings(body: DriveSettingsRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.driving.set_deadman(body.deadman)


# -------------------------------------------------------------------------- design and controller
@router.post("/design", summary="PID by pole placement; apply=true makes it live")
def design(body: DesignRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.design(c, body)


@router.get("/controller", summary="The live controller")
def get_controller(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.tuner.as_dict()


@router.put("/controller", summary="Set the PID's gains explicitly")
def put_controller(body: GainsRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.put_controller(c, body)


@router.put("/controller/limit", summary="Set the output limit (between runs)")
def put_limit(body: LimitRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    c.tuner.set_u_limit(body.u_limit)
    return c.tuner.as_dict()


@router.post("/controller/adjust", summary="Change one gain by a percentage (q0 +3%)")
def adjust(body: AdjustRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.adjust(c, body)


@router.get("/controller/history", summary="Every gain change: before, after, when, which sample")
def history(c: ServiceCore = Depends(core)) -> list[dict[str, Any]]:
    return [e.as_dict() for e in c.tuner.journal]


@router.post("/controller/undo", summary="Go back one change")
def undo(body: UndoRequest | None = None, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.with_entry(c, c.tuner.undo(body.force if body else False))


@router.post("/robustness",
             summary="Monte Carlo robustness of the live balancing design (fraction up, p95 |phi|, p95 travel)")
async def robustness(body: RobustnessRequest | None = None, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return await asyncio.to_thread(commands.robustness, c, body or RobustnessRequest())


TuneId = PathParam(..., pattern=r"^tune-[0-9]{1,9}$", description="an auto-tune job's id (tune-N)")


@router.post("/tune", status_code=202, summary="Start an auto-tune job: the balancer's weights and T0 searched for the "
                                               "lowest robust cost (progress: \"tune\" messages on the WebSocket)")
def start_tune(body: TuneRequest | None = None, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.autotune.start(commands.tune_settings(body or TuneRequest())).as_dict(full=False)


@router.get("/tune", summary="Every auto-tune job of this service, newest first (without their candidates)")
def list_tunes(c: ServiceCore = Depends(core)) -> list[dict[str, Any]]:
    return [j.as_dict(full=False) for j in reversed(list(c.autotune.jobs.values()))]


@router.get("/tune/{job_id}", summary="One auto-tune job: progress, the best candidates, the Pareto front")
def get_tune(job_id: str = TuneId, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.autotune.get(job_id).as_dict()


@router.delete("/tune/{job_id}", summary="Cancel an auto-tune job (it stops within a chunk; what it evaluated stays)")
def cancel_tune(job_id: str = TuneId, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.autotune.cancel(job_id).as_dict(full=False)


@router.post("/tune/{job_id}/apply", summary="Make a candidate the live controller (journaled; undo: POST "
                                            "/api/controller/undo)")
def apply_tune(body: TuneApplyRequest, job_id: str = TuneId, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return c.designs.apply_tune(job_id, body.candidate, body.force)


@router.post("/simulate", summary="Offline prediction of a candidate design on the current plant's model")
def simulate(body: SimulateRequest, c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return commands.simulate(c, body)


# -------------------------------------------------------------------------- runs
@router.post("/runs", status_code=201, response_model=RunInfo, summary="Start a run")
def start_run(body: RunStartRequest | None = None, c: ServiceCore = Depends(core)) -> RunInfo:
    return commands.start_run(c, body or RunStartRequest())


@router.get("/runs", response_model=list[RunInfo], summary="All runs, newest first")
def list_runs(c: ServiceCore = Depends(core)) -> list[RunInfo]:
    return c.store.listing()


@router.get("/runs/{run_id}", response_model=RunInfo, summary="One run with its summary")
def get_run(run_id: str = RunId, c: ServiceCore = Depends(core)) -> RunInfo:
    return c.store.info(run_id)


@router.post("/runs/{run_id}/stop", response_model=RunInfo, summary="Stop a run (motors off)")
async def stop_run(run_id: str = RunId, c: ServiceCore = Depends(core)) -> RunInfo:
    return await asyncio.to_thread(c.stop_run, run_id)


@router.post("/estop", summary="Emergency stop: motors off now, end the run")
async def estop(c: ServiceCore = Depends(core)) -> dict[str, Any]:
    return await asyncio.to_thread(c.emergency_stop)


@router.post("/runs/{run_id}/replay", status_code=201, response_model=RunInfo,
             summary="Re-simulate a recorded run (its start, pushes and gain changes) with another controller on "
                     "the live profile's model: an offline run of its own, marked replay_of")
def replay_run(run_id: str = RunId, body: ReplayRequest | None = None, c: ServiceCore = Depends(core)) -> RunInfo:
    return commands.replay(c, run_id, body or ReplayRequest())


@router.get("/runs/{run_id}/mcap", summary="Download the run's MCAP file")
def download_mcap(run_id: str = RunId, c: ServiceCore = Depends(core)) -> Response:
    """Always a readable file: one the recording left cut off is repaired first (service/runs/store.py)."""
    found = c.store.mcap_download(run_id)
    if isinstance(found, bytes):
        return Response(found, media_type="application/octet-stream",
                        headers={"content-disposition": f'attachment; filename="{run_id}.mcap"'})
    return FileResponse(found, media_type="application/octet-stream", filename=f"{run_id}.mcap")


@router.get("/runs/{run_id}/csv", summary="The run's state samples as CSV")
def download_csv(run_id: str = RunId, c: ServiceCore = Depends(core)) -> PlainTextResponse:
    return PlainTextResponse(c.store.csv_export(run_id), media_type="text/csv",
                             headers={"content-disposition": f'attachment; filename="{run_id}.csv"'})


@router.get("/runs/{run_id}/samples", summary="The run's state samples as JSON columns (for charts)")
def run_samples(run_id: str = RunId, fields: str = Query("t,phi", description="comma-separated state fields"),
                max_points: int = Query(5000, ge=2, le=100_000),
                c: ServiceCore = Depends(core)) -> dict[str, list[Any]]:
    return c.store.series_export(run_id, [f.strip() for f in fields.split(",") if f.strip()], max_points)


# -------------------------------------------------------------------------- telemetry
AUTH_TIMEOUT = 5.0       # s a client has to send its token as the first message


async def telemetry(websocket: WebSocket, rate: float | None = Query(None, ge=0.1, le=1000)) -> None:
    """Beyond loopback the token comes in an ``Authorization: Bearer`` header or, from a browser (which
    cannot set headers on a WebSocket), as the first message ``{"type": "auth", "token": "..."}``."""
    c: ServiceCore = websocket.app.state.core
    token = c.settings.token
    if token is not None and token_matches(bearer(websocket.headers), token):
        token = None
    await websocket.accept()
    if token is not None and not await _first_message_authenticates(websocket, token):
        await websocket.close(code=1008, reason="a valid token is required")
        return
    await c.hub.serve(websocket, rate)


async def _first_message_authenticates(websocket: WebSocket, token: str) -> bool:
    try:
        message = await asyncio.wait_for(websocket.receive(), AUTH_TIMEOUT)
        body = json.loads(message.get("text") or "null")
        return isinstance(body, dict) and body.get("type") == "auth" and isinstance(body.get("token"), str) \
            and token_matches(body["token"], token)
    except (TimeoutError, ValueError, RuntimeError):
        return False
