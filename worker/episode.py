"""Runs one episode: the world in this process, the program in a jailed child, the API between them.

Who is to blame is decided here, by the trusted side alone. Until the child says hello (its jail is
up; no program byte has run) any failure is the infrastructure's and the episode is retried. After
it, whatever happens to the child is the program's outcome, classified from what the trusted side
saw: its exit message, the signal that ended it, the CPU it used, its memory cgroup's OOM kills.
"""

from __future__ import annotations

import hashlib
import logging
import select
import signal
import time
from collections import OrderedDict
from dataclasses import dataclass, field, fields

import numpy as np

from sandbox import jail, protocol, static_check
from sandbox.launcher import JailUnavailable, ProgramProcess, ZygoteClient
from worker import video
from worker.backends import EpisodeEnded
from worker.perception import Perception
from worker.session import ApiSession
from worker.worlds import Worlds, world_key

log = logging.getLogger("encore.episode")
DEFAULT_WALL_SECONDS = 300.0
HELLO_SECONDS = 10.0  # from fork to the child's first message
LAST_WORDS_SECONDS = 1.0  # for the exit message of a program that hung up on a reply
MAX_ERROR_CHARS = 20_000
MAX_VERDICTS = 256


class IntegrityError(Exception):
    """The program's source does not match the hash recorded for its version."""


@dataclass(frozen=True)
class EpisodeSpec:
    backend: str
    env_name: str
    seed: int
    horizon: int
    cameras: list[str]
    source: str
    sha256: str
    budgets: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    objects: dict = field(default_factory=dict)  # prompt phrase -> scene names, for the oracle perception


@dataclass
class EpisodeResult:
    success: bool
    exit_reason: str
    steps: int
    sim_time: float
    wall_time: float
    calls: dict
    error: str | None
    output: str
    trace: list
    environment: dict
    timing: dict = field(default_factory=dict)  # seconds: setup, physics, rendering, program, video, harness

    def as_dict(self) -> dict:
        # Shallow: the result is serialized as it is (dataclasses.asdict would deep-copy the whole trace).
        return {f.name: getattr(self, f.name) for f in fields(self)}


class EpisodeRunner:
    """Runs episodes one after another through one zygote (a worker holds one of these).

    `media` is where episode videos and captured frames go (a BlobStore); None records none. An episode's
    video is drawn after its result is recorded and before the next episode starts (which otherwise drops
    it): here (`store_video`), or in another process (`hand_over_video`, as the worker does). Worlds are kept
    warm between episodes (worker/worlds.py)."""

    def __init__(self, zygote: ZygoteClient | None = None, media=None):
        self.zygote = zygote or ZygoteClient()
        self.media = media
        self.worlds = Worlds()
        self._last: tuple | None = None  # the last episode's (world, its key, its recorder), until settled
        self._verdicts: OrderedDict[str, static_check.Verdict] = OrderedDict()  # by source sha256
        self._spare: tuple[jail.Limits, ProgramProcess] | None = None  # the next episode's child (prepare)
        self._limits: jail.Limits | None = None  # the last episode's: most likely the next one's (a run's budgets)

    @property
    def profile(self) -> list[str]:
        return self.zygote.ensure_running().profile

    def close(self) -> None:
        self._settle()
        self.worlds.close()
        if self._spare is not None:
            self._spare[1].kill()
            self._spare = None
        self.zygote.close()

    def prepare(self) -> None:
        """Fork the next episode's jailed child now, between episodes, under the last episode's limits: it says
        hello and waits in its jail, having run no program byte, for the source (an episode under other
        limits forks its own)."""
        if self._spare is not None or self._limits is None:
            return
        try:
            self._spare = (self._limits, self.zygote.spawn(self._limits))
        except Exception as exc:  # the episode will fork its own (and fail as infrastructure if it cannot)
            log.warning("no spare jailed child: %s: %s", type(exc).__name__, exc)

    def _child(self, limits: jail.Limits) -> tuple[ProgramProcess, bool]:
        """A jailed child for an episode under `limits`: the spare if it has them; whether it was."""
        spare, self._spare = self._spare, None
        if spare is not None:
            if spare[0] == limits:
                return spare[1], True
            spare[1].kill()
        return self.zygote.spawn(limits), False

    def store_video(self) -> tuple[str | None, float]:
        """The last episode's video, drawn from its recorded states, encoded and stored now; (its sha256, the
        seconds that took). Then its world goes back to be reset for the next episode."""
        recorder = self._last[2] if self._last is not None else None
        try:
            if recorder is None or self.media is None:
                return None, 0.0
            return recorder.store_video(self.media), recorder.video_seconds
        finally:
            self._settle()

    def hand_over_video(self, submit) -> bool:
        """Hand the last episode's recording to `submit(model, recording)` (the worker's video process draws
        it: worker/video_worker.py); then its world goes back to be reset. False if there was none."""
        recorder = self._last[2] if self._last is not None else None
        try:
            if recorder is None or not recorder.states:
                return False
            submit(recorder.backend.model, recorder.recording())
            return True
        finally:
            self._settle()

    def _settle(self) -> None:
        if self._last is not None:
            world, key, _ = self._last
            self._last = None
            self.worlds.give_back(world, key)

    def _verdict(self, spec: EpisodeSpec) -> static_check.Verdict:
        """The static check's verdict on a source, once per worker (a run's episodes share one source)."""
        if spec.sha256 not in self._verdicts:
            self._verdicts[spec.sha256] = static_check.check(spec.source)
            while len(self._verdicts) > MAX_VERDICTS:
                self._verdicts.popitem(last=False)
        return self._verdicts[spec.sha256]

    def run(self, spec: EpisodeSpec) -> EpisodeResult:
        if hashlib.sha256(spec.source.encode()).hexdigest() != spec.sha256:
            raise IntegrityError("program source does not match its recorded sha256")
        self._settle()  # the previous episode's video, if nobody stored it, is dropped with its states
        started = time.monotonic()
        key = world_key(spec.backend, spec.env_name, spec.scene, spec.cameras)
        backend, warm = self.worlds.take(spec.backend, spec.env_name, spec.seed, horizon=spec.horizon,
                                         cameras=spec.cameras, scene=spec.scene)
        session = ApiSession(backend, spec.budgets,
                             Perception(spec.objects, oracle=backend.descriptor.oracle_perception))
        session.setup_seconds = time.monotonic() - started  # building (or resetting) the world
        recorder = None
        try:
            if self.media is not None:
                recorder = video.Recorder(backend)
                session.on_capture = recorder.on_capture
            verdict = self._verdict(spec)
            initial_state = self._initial_state(backend)  # a rig's: every camera's frame and the arms, before the program
            if not verdict.ok:  # checked at submission too; a refused program never runs
                exit_reason, error, output = "refused", "; ".join(map(str, verdict.violations)), ""
            else:
                exit_reason, error, output = self._run_program(spec, session)
            if recorder is not None:
                recorder.finish()
            environment = {"versions": backend.versions(), "jail": self.zygote.profile,
                           "video_camera": backend.descriptor.scene_camera if recorder is not None else None,
                           "world": "reset" if warm else "built"}
            if initial_state is not None:
                environment["initial_state"] = initial_state
        except BaseException:
            self.worlds.give_back(backend, key, reusable=False)
            raise
        self._last = (backend, key, recorder)
        if recorder is not None:
            recorder.store_captures(self.media, session.trace)
        wall = time.monotonic() - started
        timing = {"setup": session.setup_seconds, "physics": backend.physics_seconds,
                  "rendering": session.rendering_seconds, "program": session.program_seconds,
                  "video": recorder.seconds if recorder is not None else 0.0}
        timing["harness"] = max(wall - sum(timing.values()), 0.0)
        return EpisodeResult(
            success=backend.succeeded if backend.descriptor.judge == "predicate" else None, exit_reason=exit_reason, steps=backend.steps,
            sim_time=round(backend.sim_time, 6), wall_time=round(wall, 4),
            calls=session.counts(), error=error[:MAX_ERROR_CHARS] if error else None, output=output,
            trace=session.trace, environment=environment, timing={k: round(v, 4) for k, v in timing.items()},
        )

    def _initial_state(self, backend) -> dict | None:
        """What a backend with a physical scene records before the program starts (the rig's initial
        state: the arms' state, and every camera's frame, stored as JPEG in the media store by hash)."""
        record = getattr(backend, "initial_state", None)
        if record is None:
            return None
        state = record()
        frames = {}
        for cam, frame in state.pop("frames").items():
            stored = {"K": np.asarray(frame["K"]).tolist(), "T_base_cam": np.asarray(frame["T_base_cam"]).tolist(),
                      "shape": list(frame["rgb"].shape)}
            if self.media is not None:
                stored["frame"] = self.media.put(video.FRAMES, video.encode_jpeg(frame["rgb"]), video.FRAME_SUFFIX)
            frames[cam] = stored
        return {**state, "frames": frames}

    def _run_program(self, spec: EpisodeSpec, session: ApiSession) -> tuple[str, str | None, str]:
        wall_seconds = float(spec.budgets.get("wall_seconds", DEFAULT_WALL_SECONDS))
        limits = jail.Limits(cpu_seconds=int(wall_seconds) + 5,
                             memory_mib=int(spec.budgets.get("memory_mib", jail.Limits.memory_mib)))
        spawning = time.monotonic()
        self._limits = limits
        program, spared = self._child(limits)
        try:
            try:
                _handshake(program, spec.source)
            except jail.JailError:
                if not spared:
                    raise
                program.kill()  # a spare that did not last (its hello came, it went): a child of its own
                program = self.zygote.spawn(limits)
                _handshake(program, spec.source)
            session.setup_seconds += time.monotonic() - spawning
            deadline = time.monotonic() + wall_seconds
            session.backend.watchdog = _watchdog(program, deadline)  # reaches into a motion (the rig's)
            exit_reason, error = _serve(program, session, deadline)
        finally:
            session.backend.watchdog = None
            program.kill()
        if program.returncode is None and not self.zygote.alive:  # the jail went away: not the program's doing
            raise JailUnavailable("the zygote died during the episode")
        if exit_reason == "crashed":
            exit_reason, error = _classify_death(program, limits)
        return exit_reason, error, program.output.text()


def run_episode(spec: EpisodeSpec) -> EpisodeResult:
    """One episode with a zygote of its own (tools and tests; workers keep an EpisodeRunner)."""
    runner = EpisodeRunner()
    try:
        return runner.run(spec)
    finally:
        runner.close()


def _handshake(program: ProgramProcess, source: str) -> None:
    """The child's hello and the program's source. No program code has run yet: a failure here is the
    jail's (JailError, retried as infrastructure), whatever the child's exit status says."""
    deadline = time.monotonic() + HELLO_SECONDS
    try:
        hello = protocol.recv(program.up_fd, max_bytes=64, arrays=False, deadline=deadline)
        if hello.get("op") != "hello":
            raise protocol.ProtocolError("malformed", "no hello from the program's process")
        protocol.send(program.down_fd, {"op": "start", "source": source}, deadline=deadline)
    except protocol.ProtocolError as exc:
        raise jail.JailError(f"the jailed child did not start ({exc}): {program.output.text(0.5)[-400:]}") from None


def _serve(program: ProgramProcess, session: ApiSession, deadline: float) -> tuple[str, str | None]:
    """Answer the program's requests until it exits or the episode ends; returns (exit_reason, error)."""
    while True:
        waiting = time.perf_counter()
        try:
            message = protocol.recv(program.up_fd, max_bytes=protocol.MAX_REQUEST_BYTES, arrays=False,
                                    deadline=deadline)
        except protocol.ProtocolError as exc:
            return _channel_failure(exc)
        finally:
            session.program_seconds += time.perf_counter() - waiting
        outcome = _answer(program, session, message, deadline)
        if outcome is not None:
            return outcome


def _answer(program: ProgramProcess, session: ApiSession, message: dict, deadline: float):
    """Serve one message; returns (exit_reason, error) when the episode is over, else None."""
    op = message.get("op")
    if op == "exit":
        status, error = message.get("status"), message.get("error")
        if status == "raised" and isinstance(error, str):
            return "raised", error
        if status == "returned":
            return "returned", None
        return "protocol_error", "a malformed exit message"
    if op != "call":
        return "protocol_error", f"unexpected message op {str(op)[:40]!r}"
    try:
        reply = session.serve(message.get("name"), message.get("args"))
    except EpisodeEnded as ended:
        return ended.reason, ended.detail
    try:
        protocol.send(program.down_fd, reply, deadline=deadline, frames=program.frames)
    except protocol.ProtocolError as exc:
        return _last_words(program, session, deadline) if exc.kind == "closed" else _channel_failure(exc)
    return None


def _last_words(program: ProgramProcess, session: ApiSession, deadline: float) -> tuple[str, str | None]:
    """The program hung up before its reply was sent. A program may send a request and then its exit
    without reading the reply (a refused call's error read as the next call's reply, then a traceback):
    its exit message, if it is the next thing it sent, still decides the outcome."""
    try:
        message = protocol.recv(program.up_fd, max_bytes=protocol.MAX_REQUEST_BYTES, arrays=False,
                                deadline=min(deadline, time.monotonic() + LAST_WORDS_SECONDS))
    except protocol.ProtocolError:
        return "crashed", None
    if message.get("op") != "exit":
        return "crashed", None
    return _answer(program, session, message, deadline)


def _watchdog(program: ProgramProcess, deadline: float):
    """Why a motion under way must stop now: the episode's wall clock ran out, or the program's process is
    gone (its end of the channel hung up). None while neither."""
    poller = select.poll()
    poller.register(program.up_fd, select.POLLHUP | select.POLLERR)

    def reason() -> str | None:
        if time.monotonic() >= deadline:
            return "wall_clock"
        if any(events & (select.POLLHUP | select.POLLERR) for _, events in poller.poll(0)):
            return "crashed"
        return None

    return reason


def _channel_failure(exc: protocol.ProtocolError) -> tuple[str, str | None]:
    if exc.kind == "timeout":
        return "wall_clock", "the episode's wall-clock limit was reached"
    if exc.kind == "closed":
        return "crashed", None
    return "protocol_error", str(exc)


def _classify_death(program: ProgramProcess, limits: jail.Limits) -> tuple[str, str]:
    """The outcome of a program whose process ended without saying so (after its hello)."""
    status, exit = program.returncode, program.exit
    if status is None:
        return "crashed", "the program's process did not exit when killed"
    if status >= 0:
        return "crashed", f"the program's process exited with status {status} without finishing"
    name = signal.Signals(-status).name
    if name == "SIGSYS":
        return "jail_violation", "the program attempted a forbidden system call (killed by seccomp)"
    if name == "SIGXCPU" or (name == "SIGKILL" and exit.get("cpu_seconds", 0) >= limits.cpu_seconds):
        return "cpu_limit", "the program used up its CPU-time limit"
    if name == "SIGKILL" and exit.get("oom_killed"):
        return "memory_limit", f"the program exceeded its memory limit ({limits.memory_mib} MiB) and was killed"
    return "crashed", f"the program's process was killed by {name}"
