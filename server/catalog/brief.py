"""The brief: one text shared by every cell, with the cell's own facts filled in."""

from __future__ import annotations

from sandbox.api_spec import CALLS
from sandbox.static_check import MAX_SOURCE_BYTES
from server.catalog.development import QUEUE_CAP
from core.models.catalog import Cell

TEMPLATE = """\
# Cell {cell_id}

## Task
{intent}

## Robot and scene
{notes}
Cameras: {cameras}. Horizon: {horizon} control steps.

## Arms, and what act() and move() do
{arms}

## What you write
A Python module with a top-level function `run(api)` (at most {max_bytes} bytes). It runs in a separate
process that holds no simulator; everything it knows comes from `api`. numpy is available.
An optional top-level literal dict `PROVENANCE` may say where each constant came from.

## The API
{api}

Calls raise `ApiError` when the worker refuses them (bad arguments, an unknown camera). There is no
success or termination flag: the program must verify its own outcome (grasp, placement) from what it
senses. The episode ends when `run` returns or raises, the horizon is reached, a budget is spent or the
wall clock runs out, never because the task was achieved; whether it was is judged by the benchmark.

## Budgets per episode
{budgets}

## Demonstrations
{packs}

## Development
Run development episodes on seeds {dev_lo}-{dev_hi} (the development band). Sealed evaluation uses other
seeds that you never see.
{development}
Name a program version by CELL@NUMBER, as submitting it tells you (e.g. `{cell_id}@1`), or by its id.
"""


def api_reference() -> str:
    lines = []
    for call in CALLS.values():
        params = ", ".join(p.name if p.default is not None else f"{p.name}=None" for p in call.params)
        if call.name == "log":
            params = "*parts"
        lines.append(f"- `api.{call.name}({params})` [{call.family}] {call.doc}")
    return "\n".join(lines)


def budget_lines(budgets: dict) -> str:
    return "\n".join(f"- {family}: {limit}" for family, limit in sorted(budgets.items()))


PACK_LAYOUT = """\
Download them all with GET /api/v1/cells/{cell_id}/packs.zip (`encore packs download {cell_id}`): one
directory per pack, and a manifest. A pack holds:
  pack.json        the intent sentence, units, and the keyframes: the step, the time, why it was selected
                   (first, last, a gripper sign transition, a heading break of the smoothed end-effector
                   velocity), each arm's state (end-effector position and quaternion, jaw width, joints)
                   and the file of every camera view
  events.json      each gripper open and close: step, time, arm, and the jaw-width signal around it
  state_path.json  every 5th step: each arm's end-effector pose, jaw width and joints, units declared
  actions.npy      the complete action stream as `api.act()` commands, one row per control step, that
                   reproduce the demonstration from its first state; pack.json names each component's
                   meaning, unit and frame (where a file's controller has no act() equivalent, the stream is
                   left out and pack.json says why)
  keyframes/*.png  the camera views at each keyframe; strips/*.png the frames around each gripper event
Every number is in the API's own terms, whoever recorded the file: positions in the robot base frame as
`api.eef()` reports them, quaternions (w, x, y, z) as `api.eef()` gives them, jaw widths as
`api.gripper()` reports them, images as `api.capture()` returns them (so a pixel of a keyframe view is that
pixel of the camera, scaled to the image size). An images-only pack keeps the keyframe views alone; a raw pack
keeps only the recorded arrays (arrays/*.npy) and the action stream. Nothing in a pack says what a moment
means."""


BUILDING = (
    "This cell's packs are still being built: a worker is recording this task's demonstrations and distilling "
    "them, which takes a few minutes on a fresh deployment. Read this brief again (or GET "
    "/api/v1/cells/{cell_id}/packs) until it lists them. Development runs of this cell queued before then wait "
    "for them: their episodes start once the packs are ready.")
FAILED = (
    "This cell's packs could not be built (an admin sees why on the dashboard's Workers page, and a restart "
    "of the server tries again). Until they are, everything comes from what you measure in development.")


def pack_lines(cell: Cell, packs: list[tuple[int, object]], state: str | None = None) -> str:
    if not packs and state == "building":
        return BUILDING.format(cell_id=cell.id)
    if not packs and state == "failed":
        return FAILED
    if not packs:
        return "This cell has no demonstrations: everything comes from what you measure in development."
    listed = "\n".join(f"- pack {position}: {pack.variant}, {pack.demonstration.steps} steps, sha256 {pack.sha256}"
                       for position, pack in packs)
    return f"This cell has {len(packs)} pack(s), one per demonstration:\n{listed}\n" + PACK_LAYOUT.format(cell_id=cell.id)


def development_lines(cell: Cell) -> str:
    if cell.dev_episode_budget == 0:
        runs = ("This cell has no development episodes: the verification loop is removed. Submit versions "
                "and freeze the one you judge best without running it.")
    else:
        runs = (f"This cell's development budget: {cell.dev_episode_budget} development episodes in all, and at "
                f"most {QUEUE_CAP} of them waiting to start at once.")
    versions = f"At most {cell.dev_version_budget} program versions in all."
    feedback = ("Development feedback is on for this cell: each development episode's result says whether the "
                "task's success predicate held (`success`)." if cell.dev_feedback else
                "You are not told whether a development episode succeeded: judge from what your program senses, "
                "logs and prints, and from the trace.")
    return (f"{runs} {versions} A request past a budget is refused (HTTP 429, saying which budget); "
            f"GET /api/v1/cells/{cell.id} shows what is left. {feedback}")


def arm_lines(arms: dict | None) -> str:
    """The arms' facts as the backend's workers declare them (worker/backends/<backend>.py DESCRIPTOR.limits)."""
    if not arms:
        return ("No worker with this task's backend has registered yet: read this brief again once one has (it "
                "then states the arms' reach, joint and jaw limits, and what act()'s numbers mean).")
    lines = []
    if "act" in arms:
        lines.append(f"- act(): {arms['act']}")
    if "move" in arms:
        lines.append(f"- move(): {arms['move']}")
    if "workspace" in arms:
        lines.append(f"- Reach: {arms['workspace']}.")
    if "jaw_m" in arms:
        closed, opened = arms["jaw_m"]
        lines.append(f"- Jaw: gripper()['width'] runs from {closed:g} m (closed on nothing) to {opened:g} m (open).")
    if "joints_rad" in arms:
        joints = ", ".join(f"{name} {lo:g}..{hi:g}" for name, (lo, hi) in arms["joints_rad"].items())
        lines.append(f"- Joint limits (rad), each arm: {joints}.")
    return "\n".join(lines)


def render(cell: Cell, packs: list[tuple[int, object]] = (), packs_state: str | None = None,
           arms: dict | None = None) -> str:
    """`packs_state`: why a cell that draws on demonstrations has none yet ("building", "failed"); `arms`: what
    the backend's workers declare of its arms (server/catalog/service.py declared_arms)."""
    task = cell.task
    return TEMPLATE.format(
        cell_id=cell.id, intent=cell.intent, notes=task.notes, cameras=", ".join(task.cameras),
        horizon=task.horizon, max_bytes=MAX_SOURCE_BYTES, api=api_reference(), budgets=budget_lines(cell.budgets),
        dev_lo=cell.dev_seed_lo, dev_hi=cell.dev_seed_hi, packs=pack_lines(cell, list(packs), packs_state),
        development=development_lines(cell), arms=arm_lines(arms),
    )
