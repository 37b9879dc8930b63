"""The reference programs in examples/: each names its cell and solves most development seeds.

The full-band figures come from `bench/examples.py`; here a few seeds per program keep the suite fast.
"""

from pathlib import Path

import pytest

from sandbox.static_check import check
from server.catalog import builtin
from tests.conftest import EXAMPLES
from worker.episode import EpisodeSpec

PROGRAMS = sorted(EXAMPLES.glob("*.py"))
CELLS = {c.id: c for c in builtin.cells()}
TASKS = {t.id: t for t in builtin.TASKS}


def cell_of(path: Path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# cell: "), f"{path.name} must name its cell on its first line"
    return first.removeprefix("# cell: ").strip()


def spec(path: Path, seed: int) -> EpisodeSpec:
    import hashlib

    cell = CELLS[cell_of(path)]
    task = TASKS[cell.task_id]
    source = path.read_text()
    return EpisodeSpec(backend=next(s.backend for s in builtin.SUITES if s.id == task.suite_id),
                       env_name=cell.env_name or task.env_name, seed=seed, horizon=task.horizon,
                       cameras=task.cameras, source=source, sha256=hashlib.sha256(source.encode()).hexdigest(),
                       budgets=cell.budgets, scene=cell.scene, objects=task.objects)


def test_there_are_reference_programs_for_at_least_four_tasks():
    assert len({CELLS[cell_of(p)].task_id for p in PROGRAMS}) >= 4


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.stem)
def test_a_reference_program_passes_the_check_and_solves_development_seeds(path, runner):
    assert cell_of(path) in CELLS and check(path.read_text()).ok
    results = [runner.run(spec(path, seed)) for seed in (51, 52, 53, 54)]
    assert sum(r.success for r in results) >= 3, [(r.exit_reason, r.error) for r in results]
