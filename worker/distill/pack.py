"""Building a pack from one demonstration, in three variants, as canonical bytes.

Layout of a full pack (documented for agents in the brief):
    pack.json           intent, units, keyframes (step, time, why selected, each arm's state, views),
                        the event table's and state path's file names, the action stream's description
    events.json         the gripper-event table: step, time, arm, open|close, the width signal around it
    state_path.json     every 5th step: each arm's end-effector pose, jaw width, joints; units declared
    actions.npy         the complete action stream as api.act() commands, (T, A) float64 (left out, with the
                        reason in pack.json, where the file's controller has no act() equivalent)
    keyframes/*.png     every camera view at each keyframe
    strips/*.png        tiled frames spanning about 1.5 s around each gripper event, per camera
    manifest.json       every file with its size and SHA-256
The images variant keeps the keyframe views (and their steps) only; the raw variant keeps the
undistilled arrays (arrays/*.npy) and the action stream only.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass, replace

import cv2
import numpy as np

from worker import backends
from worker.distill import BUILDER_VERSION
from worker.distill.actions import for_pack
from worker.distill.reader import ArmSignals, Demo, DemoFile
from worker.distill.signals import GripperEvent, gripper_events, keyframes, width_grip_signs

SCHEMA = "encore.pack/1"
VARIANTS = ("full", "images", "raw")
STATE_STRIDE = 5
STRIP_SECONDS = 1.5
STRIP_FRAMES = 8
WIDTH_SIGNAL_STEPS = 10  # the width signal is given this many steps either side of an event
DIGITS = 6
ZIP_TIME = (1980, 1, 1, 0, 0, 0)

UNITS = {
    "t": "control step (0-based)", "time_s": "seconds since the demonstration began",
    "eef_pos": "metres: the tool point in the robot base frame, as api.eef()['pos'] reports it",
    "eef_quat": "unit quaternion (w, x, y, z): the tool frame's rotation in the robot base frame, as api.eef()['quat'] "
                "reports it",
    "gripper_width": "metres between the pads, as api.gripper()['width'] reports it",
    "joints": "radians, the arm's joint positions", "width": "metres between the pads, as api.gripper()['width'] "
                                                             "reports it",
}
IMAGES = "upright (row 0 at the top), as api.capture() returns the camera's image"


class StateReplay:
    """Replays a demonstration's recorded states where the file lacks images or robot observations."""

    def views(self, demo: Demo, steps: list[int]) -> dict[int, dict[str, np.ndarray]]:
        raise NotImplementedError

    def arm_signals(self, demo: Demo) -> dict[str, ArmSignals]:
        raise NotImplementedError


@dataclass
class Pack:
    variant: str
    files: dict[str, bytes]
    archive: bytes
    sha256: str


def build(demo_file: DemoFile, demo: Demo, *, intent: str, variant: str = "full",
          renderer: StateReplay | None = None) -> Pack:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}")
    demo = _with_arm_signals(demo, renderer)
    files = _raw(demo_file, demo, intent) if variant == "raw" else _distilled(demo_file, demo, intent, variant, renderer)
    files["manifest.json"] = _json({
        "schema": SCHEMA, "builder": BUILDER_VERSION, "variant": variant,
        "files": {path: {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
                  for path, data in sorted(files.items())},
    })
    from worker.distill.validate import validate

    validate(files)
    archive = _zip(files)
    return Pack(variant, files, archive, hashlib.sha256(archive).hexdigest())


def build_variants(demo_file: DemoFile, demo: Demo, *, intent: str, renderer: StateReplay | None = None) -> list[Pack]:
    """One pack per variant, the demonstration's states replayed (where needed) once for all of them."""
    demo = _with_arm_signals(demo, renderer)
    return [build(demo_file, demo, intent=intent, variant=v, renderer=renderer) for v in VARIANTS]


def _with_arm_signals(demo: Demo, renderer: StateReplay | None) -> Demo:
    if demo.arms or renderer is None:
        return demo
    return replace(demo, arms=renderer.arm_signals(demo))  # e.g. robosuite's own tools: states and actions only


# --- the distilled variants -------------------------------------------------------------------------
def _distilled(demo_file: DemoFile, demo: Demo, intent: str, variant: str, renderer) -> dict[str, bytes]:
    arms = sorted(demo.arms) or ["robot0"]
    channels = backends.descriptor(demo_file.backend).gripper_channels(demo.actions.shape[1], arms)
    events = _gripper_events(demo_file, demo.actions, channels)
    selected = keyframes(demo.length, events, [demo.arms[a].eef_pos for a in sorted(demo.arms)])
    period = demo_file.control_period
    strip_steps = {i: _strip_steps(e.t, demo.length, period) for i, e in enumerate(events)}
    needed = sorted(set(selected) | {t for steps in strip_steps.values() for t in steps})
    views = _views(demo, needed, renderer)
    cameras = sorted(next(iter(views.values()), {}))
    files: dict[str, bytes] = {}
    keyframe_rows = []
    for t, reasons in selected.items():
        row = {"t": t, "views": {}}
        for cam in cameras:
            path = f"keyframes/t{t:04d}_{cam}.png"
            files[path] = _png(views[t][cam])
            row["views"][cam] = path
        if variant == "full":
            row |= {"time_s": _r(t * period), "selected_by": reasons, "state": _state(demo, t)}
        keyframe_rows.append(row)
    pack = {"schema": SCHEMA, "builder": BUILDER_VERSION, "variant": variant, "intent": intent,
            "cameras": cameras, "images": IMAGES, "keyframes": keyframe_rows}
    if variant == "full":
        files["events.json"] = _json({"units": {k: UNITS[k] for k in ("t", "time_s", "width")},
                                      "events": [_event_row(demo, e, period) for e in events]})
        for index, event in enumerate(events):
            for cam in cameras:
                path = f"strips/e{index:02d}_{event.arm}_{event.kind}_{cam}.png"
                files[path] = _png(np.concatenate([views[t][cam] for t in strip_steps[index]], axis=1))
        files["state_path.json"] = _json(_state_path(demo, period))
        commands, description = _act_commands(demo_file, demo)
        if commands is not None:
            files["actions.npy"] = _npy(commands)
        pack |= {
            "arms": arms, "control_period_s": _r(period), "steps": demo.length, "units": UNITS,
            "events": "events.json", "state_path": "state_path.json",
            "strips": [{"event": i, "steps": strip_steps[i], "views": {
                cam: f"strips/e{i:02d}_{e.arm}_{e.kind}_{cam}.png" for cam in cameras}} for i, e in enumerate(events)],
            "actions": description,
        }
    files["pack.json"] = _json(pack)
    return files


def _gripper_events(demo_file: DemoFile, actions: np.ndarray, channels: dict[str, int]) -> list[GripperEvent]:
    """Where a file commands its jaws by width (the rig's teleoperation), its events are where the width
    command crosses into closing or opening; command_before/after are then the widths commanded (m)."""
    if demo_file.producer is None or not demo_file.producer.jaw_widths:
        return gripper_events(actions, channels)
    signs = actions.copy()
    for channel in channels.values():
        signs[:, channel] = width_grip_signs(actions[:, channel])
    return [replace(e, command_before=float(actions[e.t - 1, channels[e.arm]]),
                    command_after=float(actions[e.t, channels[e.arm]])) for e in gripper_events(signs, channels)]


def _views(demo: Demo, steps: list[int], renderer) -> dict[int, dict[str, np.ndarray]]:
    if demo.images:
        return {t: {cam: frames[t] for cam, frames in demo.images.items()} for t in steps}
    if renderer is None:
        raise ValueError(f"{demo.key} has no images and no renderer was given to draw them from its states")
    return renderer.views(demo, steps)


def _strip_steps(t: int, length: int, period: float) -> list[int]:
    half = int(round(STRIP_SECONDS / 2 / period))
    steps = np.linspace(max(t - half, 0), min(t + half, length - 1), STRIP_FRAMES)
    return sorted({int(round(s)) for s in steps})


def _state(demo: Demo, t: int) -> dict:
    state = {}
    for arm, signals in sorted(demo.arms.items()):
        entry = {"eef_pos": _r(signals.eef_pos[t])}
        if signals.eef_quat is not None:
            entry["eef_quat"] = _r(signals.eef_quat[t])
        if signals.gripper_width is not None:
            entry["gripper_width"] = _r(signals.gripper_width[t])
        if signals.joints is not None:
            entry["joints"] = _r(signals.joints[t])
        state[arm] = entry
    return state


def _event_row(demo: Demo, event: GripperEvent, period: float) -> dict:
    row = {"t": event.t, "time_s": _r(event.t * period), "arm": event.arm, "kind": event.kind,
           "command_before": _r(event.command_before), "command_after": _r(event.command_after)}
    width = demo.arms[event.arm].gripper_width if event.arm in demo.arms else None
    if width is not None:
        lo, hi = max(event.t - WIDTH_SIGNAL_STEPS, 0), min(event.t + WIDTH_SIGNAL_STEPS, demo.length - 1)
        row |= {"width_signal_from_t": lo, "width_signal": _r(width[lo:hi + 1]),
                "width_before": _r(width[lo]), "width_after": _r(width[hi])}
    return row


def _state_path(demo: Demo, period: float) -> dict:
    steps = list(range(0, demo.length, STATE_STRIDE))
    if steps[-1] != demo.length - 1:
        steps.append(demo.length - 1)
    return {"stride": STATE_STRIDE, "units": UNITS, "t": steps, "time_s": _r(np.array(steps) * period),
            "arms": {arm: _state_columns(demo, arm, steps) for arm in sorted(demo.arms)}}


def _state_columns(demo: Demo, arm: str, steps: list[int]) -> dict:
    signals = demo.arms[arm]
    columns = {"eef_pos": _r(signals.eef_pos[steps])}
    for name in ("eef_quat", "gripper_width", "joints"):
        values = getattr(signals, name)
        if values is not None:
            columns[name] = _r(values[steps])
    return columns


def _act_commands(demo_file: DemoFile, demo: Demo) -> tuple[np.ndarray | None, dict]:
    return for_pack(demo_file.backend, demo_file.producer, demo.actions, demo.arms, demo.model_file,
                    demo_file.control_period)


# --- the raw variant --------------------------------------------------------------------------------
def _raw(demo_file: DemoFile, demo: Demo, intent: str) -> dict[str, bytes]:
    files = {}
    commands, description = _act_commands(demo_file, demo)
    if commands is not None:
        files["actions.npy"] = _npy(commands)
    arrays = {}
    for arm, signals in sorted(demo.arms.items()):
        for name in ("eef_pos", "eef_quat", "gripper_width", "joints"):
            values = getattr(signals, name)
            if values is not None:
                path = f"arrays/{arm}_{name}.npy"
                files[path] = _npy(values)
                arrays[path] = {"arm": arm, "signal": name, "units": UNITS[name], "shape": list(values.shape)}
    files["pack.json"] = _json({"schema": SCHEMA, "builder": BUILDER_VERSION, "variant": "raw", "intent": intent,
                                "steps": demo.length, "control_period_s": _r(demo_file.control_period),
                                "arrays": arrays, "actions": description})
    return files


# --- canonical bytes --------------------------------------------------------------------------------
def _r(value):
    """Round for JSON, so that the text is the same wherever the numbers are."""
    if isinstance(value, np.ndarray):
        return np.round(value.astype(np.float64), DIGITS).tolist()
    return round(float(value), DIGITS)


def _json(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def _png(image: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def _zip(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        for path in sorted(files):
            info = zipfile.ZipInfo(path, date_time=ZIP_TIME)
            info.external_attr = 0o644 << 16
            archive.writestr(info, files[path])
    return buffer.getvalue()
