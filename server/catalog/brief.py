"""The brief: one text shared by every cell, with the cell's own facts filled in."""

from __future__ import annotations

from sandbox.api_spec import CALLS
from sandbox.static_check import MAX_SOURCE_BYTES
from server.catalog.models import Cell

TEMPLATE = """\
# Cell {cell_id}

## Task
{intent}

## Robot and scene
{notes}
Cameras: {cameras}. Horizon: {horizon} control steps.

## What you write
A Python module with a top-level function `run(api)` (at most {max_bytes} bytes). It runs in a separate
process that holds no simulator; everything it knows comes from `api`. numpy is available.
An optional top-level literal dict `PROVENANCE` may say where each constant came from.

## The API
{api}

Calls raise `ApiError` when the worker refuses them (bad arguments, an unknown camera). There is no
success or termination flag: the program must verify its own outcome (grasp, placement) from what it
senses. The episode ends when `run` returns, the horizon is reached, a budget is spent, the wall clock
runs out, or the task's success predicate holds (success is latched).

## Budgets per episode
{budgets}

## Development
Run development episodes on seeds {dev_lo}-{dev_hi} (the development band). Sealed evaluation uses other
seeds that you never see.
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


def render(cell: Cell) -> str:
    task = cell.task
    return TEMPLATE.format(
        cell_id=cell.id, intent=cell.intent, notes=task.notes, cameras=", ".join(task.cameras),
        horizon=task.horizon, max_bytes=MAX_SOURCE_BYTES, api=api_reference(), budgets=budget_lines(cell.budgets),
        dev_lo=cell.dev_seed_lo, dev_hi=cell.dev_seed_hi,
    )
