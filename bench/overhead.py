"""The harness's own cost, measured against the bare simulator: per built-in backend, the same policy
program on the same seeds run side by side

  (a) direct: in this process, against the backend, the API served by direct calls (the worker session's
      own dispatch, with the same argument mapping; no jail, no channel, no budgets, no trace, no
      database, no video);
  (b) stack: through the whole stack, a real WorkerLoop on a temporary SQLite database (queue claim, the
      worker's world, zygote fork, jail, channel, session with budgets and trace, result recorded), with
      the episode video off and on;

asserting that each seed's trajectory (steps, success, final simulator state) is the same in every run.
Each mode runs the seeds back to back as one band, as a worker runs a band: what an episode leaves to
the next (the next child's fork, its own child's teardown) is paid inside the band, and a stack band
starts with an untimed lead episode (a capture) so that every timed episode follows another. Bands
settle before the next starts. Each mode's band runs --repeats times (the modes' order rotating), and
each seed's fastest run in each mode is kept: the work is the same every time, so what varies is the
machine's noise (on these VMs a simulator step took up to a quarter longer in one run than in the
next). Printed per backend: the median over the seeds of those episode wall times, in each mode, the
ratios, and where the time goes. Both modes take their world from the worker's pool: one warm world
per task, built once and reset by seed where the simulator allows it, the same instance in both (two
instances of one model ran a tenth apart in speed). The bench pins itself, and so its zygote and children, to one CPU, and its
numerical libraries to one thread, as a worker does (and as the jail does for a program: a direct
run's program would otherwise do its matrix products on two CPUs).

    .venv/bin/python bench/overhead.py [--seeds 3] [--repeats 3]   # Meta-World, robosuite one and two arms
    .venv-libero/bin/python bench/overhead.py               # LIBERO

Targets (issue 18): stack / direct <= 1.05 with the video off; the video <= 10% of an episode when on.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:] = [str(ROOT)] + [p for p in sys.path if p != str(ROOT / "bench")]  # bench/libero.py hides libero

from sandbox.policy import ONE_THREAD  # noqa: E402

os.environ.update(ONE_THREAD)  # before numpy: a direct run's program computes on one thread, as a jailed one does
import numpy as np  # noqa: E402

import worker  # noqa: E402,F401  (headless rendering before mujoco)
from bench._service import cpu_seconds, machine_yardstick_ms  # noqa: E402
from core import queue  # noqa: E402
from core.blobs import BlobStore  # noqa: E402
from core.config import Settings  # noqa: E402
from core.database import make_engine, make_sessionmaker, transaction, upgrade  # noqa: E402
from core.models.runs import Episode  # noqa: E402
from sandbox.api_spec import validate  # noqa: E402
from sandbox.child import Api, ApiError, run_program  # noqa: E402
from server.auth.service import Principal  # noqa: E402
from server.catalog import builtin  # noqa: E402
from server.catalog.service import sync_builtin  # noqa: E402
from server.programs.service import submit  # noqa: E402
from server.runs.service import create_dev_run  # noqa: E402
from worker.backends import EpisodeEnded, available  # noqa: E402
from worker.episode import EpisodeSpec  # noqa: E402
from worker.main import WorkerLoop, pin_threads, spec_for  # noqa: E402
from worker.perception import Perception  # noqa: E402
from worker.session import ApiSession  # noqa: E402
from worker.worlds import Worlds, world_key  # noqa: E402

ADMIN = Principal(key_id=None, role="admin", cell_ids=frozenset())
EXAMPLES = ROOT / "examples"
WARM_UP_SEED = 65
SETTLE_SECONDS = 0.3  # after a band, for what it left running (the last child's teardown, the spare)
WARM_UP = "def run(api):\n    api.capture(CAMERA)\n    api.eef()\n"  # builds the world, starts every process
# Both arms: look, reach over the hammer's handle with robot0, close on it, lift; robot1 comes to meet it.
TWO_ARMS = '''
def run(api):
    frame = api.capture("agentview")
    masks = api.sam3("hammer handle")
    ys, xs = masks[0]["mask"].nonzero() if masks else ([64], [64])
    handle = api.deproject(int(sum(xs) / len(xs)), int(sum(ys) / len(ys)))
    down = api.tool_rotation(0)
    api.grip(0.08, arm=0)
    api.move([handle[0], handle[1], handle[2] + 0.1], down, arm=0)
    api.move([handle[0], handle[1], handle[2] + 0.01], down, arm=0)
    api.grip(0.0, arm=0)
    api.move([handle[0], handle[1], handle[2] + 0.2], down, arm=0)
    meet = api.eef(0)["pos"]
    other = api.eef(1)["pos"]
    api.move([meet[0], (meet[1] + other[1]) / 2 + 0.1, meet[2]], arm=1)
    api.grip(0.0, arm=1)
    api.capture("agentview")
'''
CASES = [  # (label, cell, program)
    ("metaworld", "mw.pick-place.stock.k0", EXAMPLES / "metaworld_pick_place.py"),
    ("robosuite one arm", "rs.lift.stock.k0", EXAMPLES / "robosuite_lift.py"),
    ("robosuite two arms", "rs.two-arm-handover.stock.k0", TWO_ARMS),
    ("libero", "lp.object.0.stock.k0", EXAMPLES / "libero" / "libero_object_alphabet_soup.py"),
]
MODES = ("direct", "stack, video off", "stack, video on")
PARTS = ("setup", "physics", "rendering", "serving", "program", "video", "harness", "queue", "next fork", "after",
         "video proc")


@dataclass
class Measured:
    wall: float
    parts: dict
    outcome: tuple  # (steps, success, exit reason)
    final: np.ndarray = field(repr=False)
    cpu: dict = field(default_factory=dict)  # CPU seconds: "worker" (this process), "jail" (zygote, children)


class _Ended(BaseException):
    """The episode is over (the horizon): in the jail the worker stops answering; here the program stops."""


class DirectChannel:
    """What the program's Api sends its calls to: here the worker session's own dispatch, called directly."""

    def __init__(self, session: ApiSession):
        self.session = session
        self.serving = 0.0
        self.ended: str | None = None

    def call(self, name: str, args: list):
        started = time.perf_counter()
        try:
            call, kwargs = validate(name, args)  # the worker's mapping of the arguments, so the backend sees the same
            return self.session._dispatch(call.name, kwargs)  # the session's dispatch: no budget, no trace
        except EpisodeEnded as ended:
            self.ended = ended.reason
            raise _Ended() from None
        except ValueError as exc:
            raise ApiError(str(exc)) from None
        finally:
            self.serving += time.perf_counter() - started


def final_state(world) -> np.ndarray:
    return np.concatenate([[world.steps], world.data.qpos, world.data.qvel])


def perception(spec: EpisodeSpec, world) -> Perception:
    oracle = getattr(world.descriptor, "oracle_perception", None)  # as the runner makes it
    return Perception(spec.objects) if oracle is None else Perception(spec.objects, oracle=oracle)


def direct_episode(worlds: Worlds, spec: EpisodeSpec) -> Measured:
    started, cpu = time.perf_counter(), time.process_time()
    world, _ = worlds.take(spec.backend, spec.env_name, spec.seed, horizon=spec.horizon, cameras=spec.cameras,
                           scene=spec.scene)
    session = ApiSession(world, spec.budgets, perception(spec, world))
    setup = time.perf_counter() - started
    channel = DirectChannel(session)
    running = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status, error = run_program(spec.source, Api(channel))
    ran = time.perf_counter() - running
    exit_reason = channel.ended or status
    if status == "raised" and channel.ended is None:
        raise RuntimeError(f"the program raised in-process: {error}")
    parts = {"setup": setup, "physics": world.physics_seconds, "rendering": session.rendering_seconds,
             "serving": channel.serving - world.physics_seconds - session.rendering_seconds,
             "program": ran - channel.serving}
    outcome, final = (world.steps, world.succeeded, exit_reason), final_state(world)
    letting_go = time.perf_counter()
    worlds.give_back(world, world_key(spec.backend, spec.env_name, spec.scene, spec.cameras))  # closed if not kept
    parts["after"] = time.perf_counter() - letting_go
    return Measured(time.perf_counter() - started, parts, outcome, final, {"worker": time.process_time() - cpu})


class Stack:
    """A worker loop on a temporary SQLite database, run one claimed episode at a time in this process."""

    def __init__(self, data_dir: Path):
        url = f"sqlite:///{data_dir}/encore.db"
        upgrade(url)
        self.sessions = make_sessionmaker(make_engine(url))
        with transaction(self.sessions) as session:
            sync_builtin(session)
        self.loop = WorkerLoop(Settings(data_dir=data_dir / "data", database_url=url, workers=1, lease_seconds=120),
                               name="overhead-bench")
        queue.register_worker(self.loop.factory, self.loop.owner, os.getpid(), {})
        self.media = BlobStore(data_dir / "data")
        self.finals: list[np.ndarray] = []
        self.video_after = self.next_fork = 0.0
        worlds, runner = self.loop.runner.worlds, self.loop.runner
        give_back, hand_over, prepare = worlds.give_back, self.loop.hand_over_video, runner.prepare

        def keep_final(world, key, reusable=True):  # the world's state as its episode left it
            self.finals.append(final_state(world))
            give_back(world, key, reusable)

        def timed_hand_over(job):
            started = time.perf_counter()
            hand_over(job)
            self.video_after = time.perf_counter() - started

        def timed_prepare():
            started = time.perf_counter()
            prepare()
            self.next_fork = time.perf_counter() - started

        worlds.give_back, self.loop.hand_over_video, runner.prepare = keep_final, timed_hand_over, timed_prepare
        self.video_cpu: dict[int, float] = {}  # CPU seconds of each episode's video, in the video process
        finished = self.loop.videos.finished

        def noting_finished(*args, **kwargs):
            done = finished(*args, **kwargs)
            self.video_cpu.update((job.episode_id, seconds) for job, _, seconds in done)
            return done

        self.loop.videos.finished = noting_finished
        self.versions: dict[tuple[str, str], int] = {}
        runner.zygote.ensure_running()

    def band(self, cell: str, episodes: list[tuple[str, int]], video: bool) -> list[Measured]:
        """The episodes run back to back, as a worker runs a band: what one episode leaves to the next (the
        next child's fork, the last one's teardown) is paid inside the band. The first one leads, untimed;
        each of the others is timed from its claim to its result recorded. Then the band settles."""
        self.loop.runner.media = self.media if video else None
        self.queue_episodes(cell, episodes)
        timed, cpu = [], None
        for index, (_, seed) in enumerate(episodes):
            if index == 1:  # after the lead: the timed episodes' CPU, their children's included once reaped
                cpu = (time.process_time(), self.jail_cpu())
            self.video_after = self.next_fork = 0.0
            started = time.perf_counter()
            job = queue.claim(self.loop.factory, self.loop.owner, 120)
            if job is None or spec_for(job).seed != seed:
                raise RuntimeError(f"claimed {job} instead of the episode on seed {seed}")
            self.loop.execute(job)
            wall = time.perf_counter() - started
            if index:
                timed.append((job, wall, self.video_after, self.next_fork, self.finals[-1]))
        band_cpu = {"worker": (time.process_time() - cpu[0]) / len(timed),
                    "jail": (self.jail_cpu() - cpu[1]) / len(timed)}  # an episode's share of the band's
        self.loop.attach_videos(self.loop.videos.finished(wait=True, timeout=300))  # the video process, after
        time.sleep(SETTLE_SECONDS)  # what the band left running ends before the next band is timed
        return [replace(self._measured(*row, video), cpu=band_cpu) for row in timed]

    def jail_cpu(self) -> float:
        """CPU seconds of the zygote and of its children that it has reaped (namespace keepers, programs)."""
        return cpu_seconds(self.loop.runner.zygote.process.pid, reaped=True)

    def queue_episodes(self, cell: str, episodes: list[tuple[str, int]]) -> None:
        with transaction(self.sessions) as session:
            for source, seed in episodes:
                if (cell, source) not in self.versions:
                    self.versions[cell, source] = submit(session, ADMIN, cell, source)[0].id
                create_dev_run(session, ADMIN, self.versions[cell, source], [seed])

    def claim_specs(self, cell: str, episodes: list[tuple[str, int]]) -> list[EpisodeSpec]:
        """Queue the episodes and claim them: their specs, for direct runs (the jobs are never run)."""
        self.queue_episodes(cell, episodes)
        return [spec_for(queue.claim(self.loop.factory, self.loop.owner, 120)) for _ in episodes]

    def _measured(self, job: queue.Job, wall: float, video_after: float, next_fork: float, final: np.ndarray,
                  video: bool) -> Measured:
        with self.sessions() as session:
            row = session.get(Episode, job.episode_id)
            timing, outcome = dict(row.timing), (row.steps, bool(row.success), row.exit_reason)
            episode_wall = row.wall_time
            if video and not row.video:
                raise RuntimeError(f"episode {job.episode_id} has no video")
        parts = {k: timing.get(k, 0.0) for k in ("setup", "physics", "rendering", "program", "video", "harness")}
        parts["after"] = video_after  # after the result: the recording handed over, the world let go of
        parts["next fork"] = next_fork  # asking for the next episode's child, where the episode did not
        parts["queue"] = wall - episode_wall - video_after - next_fork  # claim, record the result
        if video:
            parts["video proc"] = self.video_cpu[job.episode_id]
        return Measured(wall, parts, outcome, final)

    @property
    def worlds(self) -> Worlds:
        """The worker's pool; the direct runs take theirs from it too: the same simulator instance in both modes."""
        return self.loop.runner.worlds

    def close(self) -> None:
        self.loop.close()


def bench_case(stack: Stack, cell: str, source: str, seeds: list[int], repeats: int) -> dict:
    """Each mode runs the seeds as one band, `repeats` times, the modes' order rotating (each goes first
    in turn); per seed and mode, the fastest run is kept: the same work each time, so the rest is the
    machine's noise. A stack band starts with an untimed lead episode (a capture), so that every timed
    episode follows another as in a worker's band."""
    camera = builtin.task_by_id(cell.rsplit(".", 2)[0]).cameras[0]
    lead = (WARM_UP.replace("CAMERA", repr(camera)), WARM_UP_SEED)
    band = [(source, seed) for seed in seeds]
    for spec in stack.claim_specs(cell, [lead]):  # builds the world both modes use
        direct_episode(stack.worlds, spec)
    runs = {mode: {seed: [] for seed in seeds} for mode in MODES}
    for repeat in range(repeats):
        for mode in MODES[repeat % len(MODES):] + MODES[:repeat % len(MODES)]:
            if mode == "direct":
                measured = [direct_episode(stack.worlds, spec) for spec in stack.claim_specs(cell, band)]
                time.sleep(SETTLE_SECONDS)
            else:
                measured = stack.band(cell, [lead, *band], video=mode == "stack, video on")
            for seed, run in zip(seeds, measured):
                runs[mode][seed].append(run)
    for seed in seeds:
        reference = runs["direct"][seed][0]
        for mode, run in ((mode, run) for mode in MODES for run in runs[mode][seed]):
            if run.outcome[:2] != reference.outcome[:2] or not np.array_equal(run.final, reference.final):
                raise AssertionError(f"{cell} seed {seed}: {mode} took another trajectory "
                                     f"({run.outcome} vs direct {reference.outcome})")
    return {mode: [min(runs[mode][seed], key=lambda run: run.wall) for seed in seeds] for mode in MODES}


def report(label: str, cell: str, seeds: list[int], measured: dict) -> None:
    steps = [m.outcome[0] for m in measured["direct"]]
    wins = sum(m.outcome[1] for m in measured["direct"])
    print(f"\n{label}: {cell}, seeds {seeds[0]}-{seeds[-1]}: the same trajectories in all three "
          f"(steps {steps}, {wins}/{len(steps)} successes)")
    print(f"  {'median s':<18}" + "".join(f"{p:>11}" for p in PARTS) + f"{'episode':>10}{'ratio':>8}")
    base = statistics.median(m.wall for m in measured["direct"])
    for mode in MODES:
        runs = measured[mode]
        cells = []
        for part in PARTS:
            values = [m.parts[part] for m in runs if part in m.parts]
            cells.append(f"{statistics.median(values):>11.3f}" if values else f"{'-':>11}")
        wall = statistics.median(m.wall for m in runs)
        print(f"  {mode:<18}" + "".join(cells) + f"{wall:>10.3f}{wall / base:>8.3f}")
    on = measured["stack, video on"]
    off_after = statistics.median(m.parts["after"] for m in measured["stack, video off"])  # the world let go of
    worker_share = statistics.median((m.parts["video"] + m.parts["after"] - off_after) / m.wall for m in on)
    path = statistics.median(m.parts["video"] / m.wall for m in on)
    process_share = statistics.median(m.parts["video proc"] / m.wall for m in on)
    off = statistics.median(m.wall for m in measured["stack, video off"])
    print(f"  stack/direct, video off: {off / base:.3f} (target <= 1.05); the video with it on: "
          f"{worker_share:.1%} of an episode's time in the worker ({path:.1%} before the result; target <= 10%), "
          f"and {process_share:.1%} of it in CPU time of the video process (nice 19, on any idle CPU)")
    simulator = statistics.median(m.parts["physics"] + m.parts["rendering"] for m in measured["direct"])
    harness_only = statistics.median(m.wall - m.parts["physics"] - m.parts["rendering"]
                                     for m in measured["stack, video off"])
    print(f"  the same, with the simulator's own time (physics, rendering: the same work, the trajectories being "
          f"equal) taken from the direct run: {(harness_only + simulator) / base:.3f}")
    direct_cpu = statistics.median(m.cpu["worker"] for m in measured["direct"])
    stack_off = measured["stack, video off"]
    worker_cpu, jail_cpu = (statistics.median(m.cpu[k] for m in stack_off) for k in ("worker", "jail"))
    print(f"  CPU an episode (video off): direct {direct_cpu:.3f} s; stack {worker_cpu + jail_cpu:.3f} s, "
          f"{worker_cpu:.3f} in the worker and {jail_cpu:.3f} in the zygote and the jailed children "
          f"(forks, jails, programs, exits), ratio {(worker_cpu + jail_cpu) / direct_cpu:.3f}")
    direct, stacked = (_medians(measured[mode]) for mode in ("direct", "stack, video off"))
    print("  where the difference (video off) goes: "
          f"setup {stacked['setup'] - direct['setup']:+.3f} s (the waiting child's handshake), "
          f"program+channel {stacked['program'] - direct['program']:+.3f} s, "
          f"serving+harness {stacked['harness'] - direct['serving']:+.3f} s (validation, budgets, trace), "
          f"queue {stacked['queue']:+.3f} s (claim, result), "
          f"the next child's fork {stacked['next fork']:+.3f} s, "
          f"after {stacked['after'] - direct['after']:+.3f} s, "
          f"physics {stacked['physics'] - direct['physics']:+.3f} s, rendering {stacked['rendering'] - direct['rendering']:+.3f} s")


def _medians(runs: list[Measured]) -> dict:
    return {part: statistics.median(m.parts.get(part, 0.0) for m in runs) for part in PARTS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="development seeds from 51 (default 3)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="runs of each seed in each mode, the fastest kept (default 3)")
    parser.add_argument("--only", help="one backend label (e.g. metaworld)")
    args = parser.parse_args()
    pin_threads(0)  # as a worker pins itself, its zygote and its programs to one CPU
    print(f"machine yardstick (bench/_service.py): {machine_yardstick_ms()} ms")
    seeds = list(range(51, 51 + args.seeds))
    cases = [(label, cell, program) for label, cell, program in CASES
             if cell_backend(cell) in available() and (args.only is None or args.only == label)]
    with tempfile.TemporaryDirectory(prefix="encore-overhead-") as tmp:
        stack = Stack(Path(tmp))
        try:
            for label, cell, program in cases:
                source = program.read_text() if isinstance(program, Path) else program
                started = time.monotonic()
                measured = bench_case(stack, cell, source, seeds, args.repeats)
                report(label, cell, seeds, measured)
                print(f"  ({time.monotonic() - started:.0f} s for this backend)")
        finally:
            stack.close()


def cell_backend(cell: str) -> str:
    return builtin.backend_of(builtin.task_by_id(cell.rsplit(".", 2)[0]))


if __name__ == "__main__":
    main()
