"""REST routes under /api and the telemetry WebSocket; thin: validate, call ServiceCore, shape JSON."""
from __future__ import annotations

import asyncio
import math
import secrets
from dataclasses import asdict

from fastapi import APIRouter, Depends, HTTPException, Path as PathParam, Query, Request, WebSocket
from fastapi.responses import FileResponse, PlainTextResponse

from sim.design import PoleSpec, design_continuous, design_discrete
from sim.gains import DiscreteGains
from sim.linear import predicted_metrics
from sim.discretize import discretize
from sim.errors import SimError
from sim.models import controllability_determinant, controllability_matrix, transfer_function
from sim.plants import make_plant
from sim.simulate import Disturbance, simulate_sampled

from .controller_state import UnstableChange
from .core import Conflict, NotFoundError, RunRequest, ServiceCore
from .hardware import PlantConfig
from .schemas import (AdjustRequest, DesignRequest, DisturbRequest, GainsRequest, LimitRequest, PlantRequest,
                      RunStartRequest, SimulateRequest, UndoRequest)

RUN_ID_PATTERN = r"^[0-9]{8}-[0-9]{6}-[0-9a-f]{6}$"


def core(request: Request) -> ServiceCore:
    return request.app.state.core


def require_token(request: Request) -> None:
    """Mutating routes: when bound beyond loopback, a bearer token is required."""
    settings = request.app.state.core.settings
    if settings.token is None:
        return
    given = request.headers.get("authorization", "").removeprefix("Bearer ").strip()
    if not secrets.compare_digest(given, settings.token):
        raise HTTPException(401, "a valid token is required: Authorization: Bearer <token>")


def unprocessable(field: str, message: str) -> HTTPException:
    return HTTPException(422, [{"loc": ["body", field], "msg": message, "type": "value_error"}])


def _call(fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except SimError as exc:
        raise unprocessable(exc.field, exc.message) from exc
    except UnstableChange as exc:
        raise HTTPException(422, [{"loc": ["body", "force"], "msg": str(exc), "type": "unstable",
                                   "closed_loop_poles": [[p.real, p.imag] for p in exc.poles]}]) from exc
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from exc
    except NotFoundError as exc:
        raise HTTPException(404, f"no run {exc}") from exc


router = APIRouter(prefix="/api")
mutating = [Depends(require_token)]


@router.get("/status", summary="Plant, active run, controller, last sample, loop timing")
def status(c: ServiceCore = Depends(core)):
    return c.status()


# -------------------------------------------------------------------------- plant and model
@router.get("/plant", summary="The plant the service owns")
def get_plant(c: ServiceCore = Depends(core)):
    return {**c.plant_info(), "available": {"kinds": ["sim", "emulated", "nxt"],
                                            "fidelities": ["reduced", "full", "nxt"], "nxt_found": _nxt_found()}}


def _nxt_found() -> bool:
    try:
        from nxt_link.transport import find_bricks
        return bool(find_bricks())
    except Exception:  # noqa: BLE001 - no libusb, no permission: not found
        return False


@router.put("/plant", dependencies=mutating, summary="Change the plant (only while no run is active)")
def put_plant(body: PlantRequest, c: ServiceCore = Depends(core)):
    cfg = PlantConfig(kind=body.kind, fidelity=body.fidelity if body.kind == "sim" else "nxt", model=body.model,
                      input_mode=body.input_mode)
    return _call(c.set_plant, cfg)


@router.get("/model", summary="The current plant's model, discretization and controllability")
def get_model(c: ServiceCore = Depends(core)):
    m = c.plant_config.linear_model()
    T = c.controller.sample_time
    num, den = transfer_function(m)
    out = {"preset": c.plant_config.model, "a21": m.a21, "b2": m.b2,
           "G_s": {"num": num.tolist(), "den": den.tolist()},
           "controllability_matrix": controllability_matrix(m).tolist(),
           "controllability_determinant": controllability_determinant(m), "sample_time": T,
           "open_loop_poles_s": [math.sqrt(m.a21), -math.sqrt(m.a21)]}
    for method in ("zoh", "paper"):
        d = discretize(m, T, method)
        zn, zd = d.transfer_function()
        out[f"discrete_{method}"] = {"Phi": d.Phi.tolist(), "Gamma": d.Gamma[:, 0].tolist(),
                                     "G_z": {"num": zn.tolist(), "den": zd.tolist()}}
    params = c.plant_config.params()
    if params is not None:
        out["parameters"] = params.derived()
    return out


@router.post("/plant/disturb", dependencies=mutating, summary="A push: the body rate jumps (simulated plants)")
def disturb(body: DisturbRequest, c: ServiceCore = Depends(core)):
    return _call(c.disturb, body.phi_dot_change)


# -------------------------------------------------------------------------- design and controller
@router.post("/design", dependencies=mutating, summary="PID by pole placement; apply=true makes it live")
def design(body: DesignRequest, c: ServiceCore = Depends(core)):
    from sim.params import model_preset
    spec = PoleSpec(poles=tuple(body.poles) if body.poles is not None else None, zeta=body.zeta, wn=body.wn,
                    extra=tuple(body.extra) if body.extra is not None else None, allow_unstable=body.allow_unstable)
    model = model_preset(body.model)
    if body.domain == "continuous":
        if body.apply:
            raise unprocessable("apply", "only a discrete design can drive the loop; use domain=discrete")
        result = _call(design_continuous, model, spec)
    else:
        result = _call(design_discrete, model, spec, body.sample_time, body.discretization)
    out = result.as_dict()
    out["predicted"] = predicted_metrics(result, model)
    if body.apply:
        entry = _call(c.change_gains, result.gains, body.sample_time, "design", body.force, out)
        out["applied"] = entry.as_dict()
    return out


@router.get("/controller", summary="The live controller")
def get_controller(c: ServiceCore = Depends(core)):
    return c.controller.as_dict()


@router.put("/controller", dependencies=mutating, summary="Set the gains explicitly")
def put_controller(body: GainsRequest, c: ServiceCore = Depends(core)):
    gains = DiscreteGains(body.q0, body.q1, body.q2, body.gamma)
    entry = _call(c.change_gains, gains, body.sample_time or c.controller.sample_time, "put", body.force)
    return {**c.controller.as_dict(), "applied": entry.as_dict()}


@router.put("/controller/limit", dependencies=mutating, summary="Set the output limit (between runs)")
def put_limit(body: LimitRequest, c: ServiceCore = Depends(core)):
    _call(c.set_u_limit, body.u_limit)
    return c.controller.as_dict()


@router.post("/controller/adjust", dependencies=mutating, summary="Change one gain by a percentage (q0 +3%)")
def adjust(body: AdjustRequest, c: ServiceCore = Depends(core)):
    current = asdict(c.controller.gains)
    current[body.gain] = current[body.gain] * (1 + body.percent / 100.0)
    entry = _call(c.change_gains, DiscreteGains(**current), c.controller.sample_time, "adjust", body.force)
    return {**c.controller.as_dict(), "applied": entry.as_dict()}


@router.get("/controller/history", summary="Every gain change: before, after, when, which sample")
def history(c: ServiceCore = Depends(core)):
    return [e.as_dict() for e in c.controller.journal]


@router.post("/controller/undo", dependencies=mutating, summary="Go back one change")
def undo(body: UndoRequest | None = None, c: ServiceCore = Depends(core)):
    entry = _call(c.undo, body.force if body else False)
    return {**c.controller.as_dict(), "applied": entry.as_dict()}


@router.post("/simulate", summary="Offline prediction of a candidate design on the current plant's model")
def simulate(body: SimulateRequest, c: ServiceCore = Depends(core)):
    g = asdict(c.controller.gains)
    given = {k: getattr(body, k) for k in ("q0", "q1", "q2", "gamma") if getattr(body, k) is not None}
    if given and len(given) != 4:
        raise unprocessable("q0", "give all four of q0, q1, q2, gamma, or none (the live gains)")
    g.update(given)
    cfg = c.plant_config
    fidelity = body.fidelity or (cfg.fidelity if cfg.kind == "sim" else "nxt")
    T = body.sample_time or c.controller.sample_time
    limit = (body.u_limit or c.controller.u_limit) if body.use_u_limit else None
    plant = _call(make_plant, fidelity, model=cfg.linear_model(), params=cfg.params(),
                  input_mode=body.input_mode or (cfg.mode if fidelity != "reduced" else "v"))
    dist = Disturbance(body.push_at or 1.0, body.push) if body.push else None
    traj = _call(simulate_sampled, plant, DiscreteGains(**g), T, body.duration, phi0=math.radians(body.phi0_deg),
                 u_limit=limit, disturbance=dist)
    return {"gains": g, "sample_time": T, "fidelity": fidelity, "u_limit": limit, **traj.as_dict(max_points=1000)}


# -------------------------------------------------------------------------- runs
@router.post("/runs", dependencies=mutating, status_code=201, summary="Start a run")
def start_run(body: RunStartRequest | None = None, c: ServiceCore = Depends(core)):
    body = body or RunStartRequest()
    if c.active is not None:
        raise HTTPException(409, f"run {c.active.id} is active; stop it first")
    if body.plant is not None:
        put_plant(body.plant, c)
    if body.controller is not None:
        g = body.controller
        _call(c.change_gains, DiscreteGains(g.q0, g.q1, g.q2, g.gamma), g.sample_time or c.controller.sample_time,
              "put", g.force)
    req = RunRequest(math.radians(body.phi0_deg), body.phi_dot0, body.duration, math.radians(body.fall_limit_deg))
    return _call(c.start_run, req)


@router.get("/runs", summary="All runs, newest first")
def list_runs(c: ServiceCore = Depends(core)):
    runs = [c.run_info(i) for i in list(c.runs)]
    return sorted(runs, key=lambda r: r["id"], reverse=True)


RunId = PathParam(..., pattern=RUN_ID_PATTERN, description="e.g. 20261213-101500-a1b2c3")


@router.get("/runs/{run_id}", summary="One run with its summary")
def get_run(run_id: str = RunId, c: ServiceCore = Depends(core)):
    return _call(c.run_info, run_id)


@router.post("/runs/{run_id}/stop", dependencies=mutating, summary="Stop a run (motors off)")
async def stop_run(run_id: str = RunId, c: ServiceCore = Depends(core)):
    return await asyncio.to_thread(_call, c.stop_run, run_id)


@router.post("/estop", dependencies=mutating, summary="Emergency stop: motors off now, end the run")
async def estop(c: ServiceCore = Depends(core)):
    return await asyncio.to_thread(c.emergency_stop)


@router.get("/runs/{run_id}/mcap", summary="Download the run's MCAP file")
def download_mcap(run_id: str = RunId, c: ServiceCore = Depends(core)):
    path = _call(c.run_path, run_id)
    return FileResponse(path, media_type="application/octet-stream", filename=f"{run_id}.mcap")


@router.get("/runs/{run_id}/csv", summary="The run's state samples as CSV")
def download_csv(run_id: str = RunId, c: ServiceCore = Depends(core)):
    text = _call(c.csv_export, run_id)
    return PlainTextResponse(text, media_type="text/csv",
                             headers={"content-disposition": f'attachment; filename="{run_id}.csv"'})


# -------------------------------------------------------------------------- telemetry
async def telemetry(websocket: WebSocket, rate: float | None = Query(None, ge=0.1, le=1000),
                    token: str | None = Query(None)):
    c: ServiceCore = websocket.app.state.core
    if c.settings.token is not None and not secrets.compare_digest(token or "", c.settings.token):
        await websocket.close(code=1008)
        return
    await websocket.accept()
    await c.hub.serve(websocket, rate)
