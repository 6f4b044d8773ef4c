"""Foxglove's well-known channels of a run: the 3D view (/tf transforms, a /scene of boxes) and /log.

Conventions: ../shared/reference/mcap-and-foxglove.md, section 4.4 (well-known
schema names, {sec, nsec} times).  Frames: world -> axle (x = R theta, at
wheel height) -> body (pitched by phi about y; phi > 0 leans toward +x).
/tf goes out at most 30 times a second; /log carries each event for Foxglove's Log panel.
"""
from __future__ import annotations

import math

VIZ_RATE = 30.0   # Hz

_NUM = {"type": "number"}
_VEC3 = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM}}
_QUAT = {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_COLOR = {"type": "object", "properties": {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_PRIMITIVE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR,
                                               "bottom_scale": _NUM, "top_scale": _NUM}}

SCHEMAS = {
    "/tf": ("foxglove.FrameTransforms", {
        "type": "object", "title": "foxglove.FrameTransforms",
        "properties": {"transforms": {"type": "array", "items": {
            "type": "object", "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                                             "child_frame_id": {"type": "string"}, "translation": _VEC3,
                                             "rotation": _QUAT}}}}}),
    "/scene": ("foxglove.SceneUpdate", {
        "type": "object", "title": "foxglove.SceneUpdate",
        "properties": {"deletions": {"type": "array", "items": {"type": "object", "properties": {
            "timestamp": _TIME, "type": {"type": "integer"}, "id": {"type": "string"}}}},
            "entities": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "cubes": {"type": "array", "items": _PRIMITIVE},
                "cylinders": {"type": "array", "items": _PRIMITIVE}}}}}}),
}


SCHEMAS["/log"] = ("foxglove.Log", {
    "type": "object", "title": "foxglove.Log",
    "properties": {"timestamp": _TIME, "level": {"type": "integer"}, "message": {"type": "string"},
                   "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"}}})

INFO, WARNING, ERROR = 2, 3, 4          # foxglove.Log levels (1 DEBUG ... 5 FATAL)
# run ends that mean something went wrong, and events that deserve a look
_ERROR_ENDS = {"fell", "saturated", "link_lost", "deadline_misses", "error", "calibration_failed"}
_WARNING_EVENTS = {"recording_failed": ERROR, "push": WARNING, "faults": WARNING}


def log_level(event_type: str, reason: str | None = None) -> int:
    if event_type == "run_ended" and reason is not None:
        return ERROR if reason in _ERROR_ENDS else WARNING if reason in ("emergency_stop", "shutdown") else INFO
    return _WARNING_EVENTS.get(event_type, INFO)


def log(ns: int, level: int, message: str, name: str) -> dict:
    """One foxglove.Log entry."""
    return {"timestamp": _stamp(ns), "level": level, "message": message, "name": name, "file": "", "line": 0}


def _stamp(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def transforms(ns: int, phi: float, theta: float, R: float,
               pose: tuple[float, float, float] | None = None) -> dict:
    """/tf for one state: the axle at the robot's pose in the plane (x, y, yaw about z; without one it rolls
    R theta along x), the body pitches phi about the axle's y."""
    half = phi / 2
    x, y, yaw = pose if pose is not None else (R * theta, 0.0, 0.0)
    return {"transforms": [
        {"timestamp": _stamp(ns), "parent_frame_id": "world", "child_frame_id": "axle",
         "translation": {"x": x, "y": y, "z": R},
         "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}},
        {"timestamp": _stamp(ns), "parent_frame_id": "axle", "child_frame_id": "body",
         "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
         "rotation": {"x": 0.0, "y": math.sin(half), "z": 0.0, "w": math.cos(half)}}]}


def scene(ns: int, R: float, L: float) -> dict:
    """The robot's shapes, once: a body box locked to `body`, a wheel cylinder locked to `axle`."""
    white, yellow = {"r": 0.2, "g": 0.2, "b": 0.2, "a": 1.0}, {"r": 0.96, "g": 0.72, "b": 0.04, "a": 1.0}
    lying = {"x": math.sqrt(0.5), "y": 0.0, "z": 0.0, "w": math.sqrt(0.5)}     # cylinder axis along y
    upright = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    forever = {"sec": 0, "nsec": 0}
    return {"deletions": [], "entities": [
        {"timestamp": _stamp(ns), "frame_id": "body", "id": "body", "lifetime": forever, "frame_locked": True,
         "cubes": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": L}, "orientation": upright},
                    "size": {"x": 0.04, "y": 0.14, "z": 2 * L}, "color": yellow}], "cylinders": []},
        {"timestamp": _stamp(ns), "frame_id": "axle", "id": "wheels", "lifetime": forever, "frame_locked": True,
         "cubes": [], "cylinders": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": lying},
                                     "size": {"x": 2 * R, "y": 2 * R, "z": 0.16}, "color": white,
                                     "bottom_scale": 1.0, "top_scale": 1.0}]}]}
