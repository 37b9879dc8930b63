"""The policy API's calls: names, parameters, budget families. One table for both sides.

The child builds its `api` object from it; the worker validates every request against it before
acting. Units: metres, seconds, radians; poses in the robot base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

REQUIRED = object()


class ArgumentError(ValueError):
    """A call's arguments do not match the API (reported back to the program as an ApiError)."""


@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # str | text | float | vec3 | mat3 | path | vector | arm
    default: object = REQUIRED


@dataclass(frozen=True)
class Call:
    name: str
    family: str  # the budget it draws on
    params: tuple[Param, ...] = field(default_factory=tuple)
    doc: str = ""


ARM = Param("arm", "arm", None)
CAMERA = Param("cam", "str", None)

CALLS: dict[str, Call] = {
    call.name: call
    for call in (
        # sense
        Call("capture", "capture", (Param("cam", "str"),),
             "RGB-D frame of a camera: rgb (HxWx3 uint8), depth (HxW float32, metres along the optical "
             "axis), K (3x3 intrinsics), T_base_cam (4x4, camera to robot base; camera axes x right, "
             "y down, z forward), cam, time (s)."),
        Call("deproject", "sense", (Param("u", "float"), Param("v", "float"), CAMERA),
             "The 3-D point (robot base frame, m) seen at pixel column u, row v of the latest capture "
             "(of cam, if given); a pixel without depth takes the median of its 5x5 window. Raises "
             "ApiError where there is no surface."),
        Call("eef", "sense", (ARM,), "Tool frame: {'pos': xyz (m), 'quat': wxyz} in the robot base frame."),
        Call("tool_rotation", "sense", (ARM,), "Tool frame rotation, 3x3, in the robot base frame."),
        Call("gripper", "sense", (ARM,), "{'width': jaw opening between the pads (m), 'effort': the closing "
                                          "force of the jaw's servo as a fraction of its maximum, 0..1}."),
        # perceive
        Call("sam3", "perception", (Param("q", "str"), CAMERA),
             "Masks for a text prompt in the latest capture: a list of {'label', 'score', 'mask' (HxW bool)}."),
        Call("ground", "perception", (Param("q", "str"), CAMERA),
             "Boxes for a text prompt in the latest capture: a list of {'label', 'score', 'box' "
             "[u0, v0, u1, v1]} in pixels."),
        Call("vqa", "perception", (Param("q", "str"), CAMERA),
             "An answer (text) to a question about the latest capture, from a vision model."),
        # act
        Call("move", "motion", (Param("xyz", "vec3"), Param("R", "mat3", None), ARM),
             "Move the tool to xyz (and rotation R, where the robot allows). Returns the remaining "
             "position error in metres."),
        Call("move_path", "motion", (Param("pts", "path"), Param("R", "mat3", None), ARM),
             "Move through the points in order (at most 100). Returns the remaining error at the last."),
        Call("grip", "motion", (Param("w", "float"), ARM),
             "Set the jaw width in metres (0 closes fully). Returns the width reached."),
        Call("act", "motion", (Param("action", "vector"),),
             "One control step of the robot's own action space (see the brief). Returns None."),
        Call("log", "log", (Param("message", "text"),), "Record a line in the episode trace."),
    )
}

MAX_PATH_POINTS = 100
MAX_VECTOR = 32
MAX_STR = 200
MAX_TEXT = 4096


def validate(name: object, args: object) -> tuple[Call, dict]:
    """Check a request from the program; returns the call and its keyword arguments."""
    if not isinstance(name, str) or name not in CALLS:
        raise ArgumentError(f"unknown API call {name!r}")
    call = CALLS[name]
    if not isinstance(args, list):
        raise ArgumentError(f"{name}: arguments must be a list")
    if len(args) > len(call.params):
        raise ArgumentError(f"{name}() takes {len(call.params)} arguments, got {len(args)}")
    kwargs = {}
    for index, param in enumerate(call.params):
        if index < len(args):
            kwargs[param.name] = _coerce(name, param, args[index])
        elif param.default is REQUIRED:
            raise ArgumentError(f"{name}() is missing its argument {param.name!r}")
        else:
            kwargs[param.name] = param.default
    return call, kwargs


def _coerce(call: str, param: Param, value: object):
    if value is None and param.default is None:
        return None
    where = f"{call}({param.name})"
    if param.kind == "str":
        if not isinstance(value, str) or len(value) > MAX_STR:
            raise ArgumentError(f"{where}: expected a short string")
        return value
    if param.kind == "text":
        if not isinstance(value, str):
            raise ArgumentError(f"{where}: expected a string")
        return value[:MAX_TEXT]
    if param.kind == "float":
        return _number(where, value)
    if param.kind == "vec3":
        return _vector(where, value, 3)
    if param.kind == "mat3":
        if not isinstance(value, list) or len(value) != 3:
            raise ArgumentError(f"{where}: expected a 3x3 rotation matrix")
        return [_vector(where, row, 3) for row in value]
    if param.kind == "path":
        if not isinstance(value, list) or not 1 <= len(value) <= MAX_PATH_POINTS:
            raise ArgumentError(f"{where}: expected 1 to {MAX_PATH_POINTS} points")
        return [_vector(where, point, 3) for point in value]
    if param.kind == "vector":
        if not isinstance(value, list) or not 1 <= len(value) <= MAX_VECTOR:
            raise ArgumentError(f"{where}: expected a list of at most {MAX_VECTOR} numbers")
        return [_number(where, v) for v in value]
    if param.kind == "arm":
        if isinstance(value, bool) or not isinstance(value, (int, str)) or (isinstance(value, str) and len(value) > 32):
            raise ArgumentError(f"{where}: expected an arm index or name")
        return value
    raise AssertionError(f"unknown parameter kind {param.kind}")


def _number(where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ArgumentError(f"{where}: expected a finite number, got {type(value).__name__}")
    return float(value)


def _vector(where: str, value: object, size: int) -> list[float]:
    if not isinstance(value, list) or len(value) != size:
        raise ArgumentError(f"{where}: expected {size} numbers")
    return [_number(where, v) for v in value]
