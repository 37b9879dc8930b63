"""The whitelist validator: a pack holds only the declared files and fields, and no string in it leads
outside the pack (no file paths, no benchmark file names). Anything else is refused, not dropped:
the builder only ever writes declared fields, so an unknown one means something went wrong."""

from __future__ import annotations

import json
import re
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationError

ARM = Annotated[str, StringConstraints(pattern=r"^robot[0-9]$")]
CAMERA = Annotated[str, StringConstraints(pattern=r"^[A-Za-z][A-Za-z0-9_]{0,40}$")]
UNIT_KEY = Literal["t", "time_s", "eef_pos", "eef_quat", "gripper_width", "joints", "width"]
Vector = list[float]

FILE_PATTERNS = {
    "full": r"pack\.json|manifest\.json|events\.json|state_path\.json|actions\.npy"
            r"|keyframes/t[0-9]{4}_[A-Za-z0-9_]+\.png|strips/e[0-9]{2}_robot[0-9]_(open|close)_[A-Za-z0-9_]+\.png",
    "images": r"pack\.json|manifest\.json|keyframes/t[0-9]{4}_[A-Za-z0-9_]+\.png",
    "raw": r"pack\.json|manifest\.json|actions\.npy|arrays/robot[0-9]_(eef_pos|eef_quat|gripper_width|joints)\.npy",
}
SUSPECT = re.compile(r"(^|[\s\"'(=])(/|~/|\./|\.\./|[A-Za-z]:\\)|\.(xml|hdf5|h5|stl|obj|msh|urdf|bddl|mjb|npz|pkl|pickle)\b",
                     re.IGNORECASE)


class InvalidPack(ValueError):
    pass


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class ArmState(Strict):
    eef_pos: Vector
    eef_quat: Vector | None = None
    gripper_width: float | None = None
    joints: Vector | None = None


class Keyframe(Strict):
    t: int
    views: dict[CAMERA, str]
    time_s: float | None = None
    selected_by: list[Literal["first", "last", "gripper", "heading"]] | None = None
    state: dict[ARM, ArmState] | None = None


class Strip(Strict):
    event: int
    steps: list[int]
    views: dict[CAMERA, str]


class Actions(Strict):
    file: Literal["actions.npy"]
    shape: list[int]
    dtype: Literal["float64"]
    components: list[str]
    control_period_s: float
    meaning: str


class ActionsLeftOut(Strict):
    omitted: str
    control_period_s: float


class RawArray(Strict):
    arm: ARM
    signal: Literal["eef_pos", "eef_quat", "gripper_width", "joints"]
    units: str
    shape: list[int]


class PackJson(Strict):
    schema_: Literal["encore.pack/1"] = Field(alias="schema")
    builder: str
    variant: Literal["full", "images", "raw"]
    intent: str
    cameras: list[CAMERA] | None = None
    images: str | None = None
    keyframes: list[Keyframe] | None = None
    arms: list[ARM] | None = None
    control_period_s: float | None = None
    steps: int | None = None
    units: dict[UNIT_KEY, str] | None = None
    events: Literal["events.json"] | None = None
    state_path: Literal["state_path.json"] | None = None
    strips: list[Strip] | None = None
    actions: Actions | ActionsLeftOut | None = None
    arrays: dict[str, RawArray] | None = None


class Event(Strict):
    t: int
    time_s: float
    arm: ARM
    kind: Literal["open", "close"]
    command_before: float
    command_after: float
    width_signal_from_t: int | None = None
    width_signal: Vector | None = None
    width_before: float | None = None
    width_after: float | None = None


class EventsJson(Strict):
    units: dict[UNIT_KEY, str]
    events: list[Event]


class ArmColumns(Strict):
    eef_pos: list[Vector]
    eef_quat: list[Vector] | None = None
    gripper_width: Vector | None = None
    joints: list[Vector] | None = None


class StatePathJson(Strict):
    stride: int
    units: dict[UNIT_KEY, str]
    t: list[int]
    time_s: Vector
    arms: dict[ARM, ArmColumns]


class FileEntry(Strict):
    bytes: int
    sha256: Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]


class ManifestJson(Strict):
    schema_: Literal["encore.pack/1"] = Field(alias="schema")
    builder: str
    variant: Literal["full", "images", "raw"]
    files: dict[str, FileEntry]


MODELS = {"pack.json": PackJson, "events.json": EventsJson, "state_path.json": StatePathJson,
          "manifest.json": ManifestJson}


def validate(files: dict[str, bytes]) -> None:
    """Raise InvalidPack naming the first thing that is not allowed."""
    if "pack.json" not in files:
        raise InvalidPack("a pack needs pack.json")
    try:
        variant = json.loads(files["pack.json"]).get("variant")
    except (json.JSONDecodeError, AttributeError):
        raise InvalidPack("pack.json is not a JSON object") from None
    allowed = re.compile(f"^({FILE_PATTERNS.get(variant, '$^')})$")
    for path, data in files.items():
        if not allowed.match(path):
            raise InvalidPack(f"file {path!r} is not part of a {variant} pack")
        if path in MODELS:
            _check_json(path, data, set(files))


def _check_json(path: str, data: bytes, paths: set[str]) -> None:
    try:
        MODELS[path].model_validate_json(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise InvalidPack(f"{path}: {'.'.join(map(str, first['loc']))}: {first['msg']}") from None
    for text in _strings(json.loads(data)):
        if text in paths or text.startswith(("encore.pack/", "encore-distiller/")):
            continue
        if SUSPECT.search(text) or "/" in text:
            raise InvalidPack(f"{path}: the string {text[:80]!r} looks like a file path or a benchmark file")


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield key
            yield from _strings(item)
    elif isinstance(value, list):
        for item in value:
            yield from _strings(item)
