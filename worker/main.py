"""A worker process: claim an episode (else a job: a demonstration ingest, a built-in task's demonstrations
to record and ingest, or an analysis run), run it under a renewed lease, record its result, repeat."""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import traceback
import uuid
from importlib.metadata import version

from core.blobs import BlobStore
from core.config import Settings
from core.database import make_engine, make_sessionmaker
from sandbox.jail import sealed_verdict
from core import jobs, queue
from worker.backends import available
from worker.episode import EpisodeRunner, EpisodeSpec
from worker.video_worker import VideoWorker

log = logging.getLogger("encore.worker")
REAP_EVERY_SECONDS = 5.0
JOB_KINDS = ("ingest", "record", "analysis", "start_frames")  # the jobs a worker runs, declared when it registers
SUPERVISOR_CHECK_SECONDS = 1.0
STOP_SECONDS = 4.0  # from a stop request to exit, episode handed back (the server gives 6 s, then SIGKILL)


class Shutdown(BaseException):
    """Raised in the main thread by SIGTERM while an episode runs, so that it is handed back at once."""


class LeaseKeeper:
    """Renews a lease in the background while its episode (or job: `renew=jobs.renew`) runs."""

    def __init__(self, factory, job, lease_seconds: float, renew=queue.renew):
        self._factory, self._job, self._lease, self._renew = factory, job, lease_seconds, renew
        self._stop = threading.Event()
        self.lost = False
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _loop(self) -> None:
        while not self._stop.wait(self._lease / 3):
            try:
                if not self._renew(self._factory, self._job, self._lease):
                    self.lost = True
                    return
            except Exception:  # a transient database error: try again at the next tick
                log.exception("lease renewal failed")


def capabilities() -> dict[str, dict]:
    """What this worker's environment can run: each backend it can import, with the versions of what
    changes its results. Declared when the worker registers, and the claim takes only such work."""
    return {name: {package: version(package) for package in described.packages}
            for name, described in sorted(available().items()) if described.declared_here(os.environ)}


def readable_files() -> list[str]:
    """The backends whose demonstration files this worker can distill without running them: those with
    nothing to replay (a real robot's recordings carry their frames and signals), wherever their descriptor
    imports, declared here or not. Distilling a rig's recording takes no rig, nor its lock."""
    return sorted(name for name, described in available().items() if not described.replays_states)


def arm_facts() -> dict[str, dict]:
    """What the brief tells of each backend's arms: its descriptor's `limits`."""
    return {name: described.limits for name, described in sorted(available().items()) if described.limits}


def spec_for(job: queue.Job) -> EpisodeSpec:
    return EpisodeSpec(
        backend=job.backend, env_name=job.env_name, seed=job.seed, horizon=job.horizon, cameras=job.cameras,
        source=job.source, sha256=job.sha256, budgets=job.budgets, scene=job.scene, objects=job.objects,
    )


class WorkerLoop:
    def __init__(self, settings: Settings, name: str | None = None):
        self.settings = settings
        self.owner = name or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.factory = make_sessionmaker(make_engine(settings.resolved_database_url()))
        # Its zygote starts on first use, after the CPU is pinned; videos and frames go to the data dir.
        self.runner = EpisodeRunner(media=BlobStore(settings.data_dir) if settings.episode_media else None)
        self.videos = VideoWorker(settings.data_dir) if settings.episode_media else None  # started on first use
        self.stopping = threading.Event()
        self.busy = False
        self.job: queue.Job | None = None
        self.work: jobs.Claimed | None = None  # the job (not an episode) under way
        self.blobs = BlobStore(settings.data_dir)
        self._analysis_zygote = None  # started on the first analysis job
        self.capabilities: dict[str, dict] | None = None  # known once run() has looked (None: claim anything)
        self.readable = readable_files()  # the ingest jobs it takes beside its capabilities' (rig recordings)
        self._last_reap = 0.0

    def on_signal(self, *_):
        if self.stopping.is_set():  # Ctrl-C reaches the worker and its server's SIGTERM follows: act once
            return
        self.stopping.set()
        threading.Thread(target=self._exit_if_stuck, name="stop-deadline", daemon=True).start()
        if self.busy:
            raise Shutdown()

    def watch_supervisor(self, pid: int) -> None:
        """Stop as on SIGTERM within a second of process `pid` (the `encore serve` whose child this worker
        is) being gone, however it died."""
        def watch():
            while os.getppid() == pid:
                time.sleep(SUPERVISOR_CHECK_SECONDS)
            log.warning("the server that started this worker (pid %s) is gone; stopping", pid)
            # At the main thread itself: a signal taken by another thread would not interrupt a blocking call there.
            signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)
            self._exit_if_stuck()

        threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()

    def _exit_if_stuck(self) -> None:
        """A stopping worker is gone within STOP_SECONDS, even if cleanup hangs (a renderer's teardown
        interrupted halfway, say): then the episode is handed back from here and the process exits. (A
        daemon thread: it ends with the process when the worker stops in time.)"""
        time.sleep(STOP_SECONDS)
        if (job := self.job) is not None:
            queue.release(self.factory, job)
        if (work := self.work) is not None:
            jobs.release(self.factory, work)
        log.error("worker %s did not stop within %s s; exiting", self.owner, STOP_SECONDS)
        os._exit(1)

    def run(self) -> None:
        # Before the zygote and any thread start, so that they inherit both.
        os.nice(self.settings.worker_nice)
        if self.settings.cpu is not None:
            pin_threads(self.settings.cpu % os.cpu_count())
        self.capabilities = capabilities()
        queue.register_worker(self.factory, self.owner, os.getpid(),
                              {"jail": self.runner.profile, "backends": self.capabilities, "jobs": list(JOB_KINDS),
                               "arms": arm_facts()})
        log.info("worker %s ready; backends: %s; jail: %s", self.owner, ", ".join(self.capabilities),
                 "+".join(self.runner.profile))
        try:
            self._loop()
        finally:
            self.close()

    def close(self) -> None:
        if self.videos is not None:
            self.attach_videos(self.videos.close())
        self.runner.close()
        if self._analysis_zygote is not None:
            self._analysis_zygote.close()
            self._analysis_zygote = None

    def _loop(self) -> None:
        while not self.stopping.is_set():
            self._reap_now_and_then()
            self.attach_videos()
            if not self.step():
                self.stopping.wait(self.settings.poll_seconds)

    def step(self) -> bool:
        """Claim an episode, else a job, and run it; False if there was nothing this worker can run."""
        job = queue.claim(self.factory, self.owner, self.settings.lease_seconds, backends=self.capabilities)
        if job is None:
            return self.step_job()
        self.busy, self.job = True, job
        try:
            self.execute(job)
        except Shutdown:
            queue.release(self.factory, job)
            log.info("episode %s handed back on shutdown", job.episode_id)
        except Exception:  # a worker outlives any episode; the lease makes the episode someone else's
            log.exception("episode %s could not be recorded", job.episode_id)
        finally:
            self.busy, self.job = False, None
        return True

    def step_job(self) -> bool:
        """Claim a job (an ingest only if this worker has the task's backend, or can read its files) and run it."""
        work = jobs.claim_job(self.factory, self.owner, self.settings.lease_seconds, backends=self.capabilities,
                              kinds=JOB_KINDS, readable=self.readable)
        if work is None:
            return False
        self.busy, self.work = True, work
        try:
            self.execute_job(work)
        except Shutdown:
            jobs.release(self.factory, work)
            log.info("job %s handed back on shutdown", work.id)
        except Exception:
            log.exception("job %s could not be recorded", work.id)
        finally:
            self.busy, self.work = False, None
        return True

    def execute_job(self, work: jobs.Claimed) -> None:
        from worker import analysis, ingest, start_frames

        log.info("job %s (%s, attempt %s)", work.id, work.kind, work.attempt)
        with LeaseKeeper(self.factory, work, self.settings.lease_seconds, renew=jobs.renew) as lease:
            try:
                runners = {
                    "ingest": lambda: ingest.run(self.factory, self.blobs, work),
                    "record": lambda: ingest.run_record(self.factory, self.blobs, work),
                    "analysis": lambda: analysis.run_job(self.factory, self.blobs, self.analysis_zygote(), work),
                    "start_frames": lambda: start_frames.run_job(self.factory, self.settings.data_dir, work),
                }
                if work.kind not in runners:
                    raise ingest.Refused(f"this worker cannot run {work.kind!r} jobs")
                recorded = runners[work.kind]()
            except ingest.Refused as exc:
                jobs.fail(self.factory, work, str(exc))
                log.warning("job %s refused: %s", work.id, exc)
                recorded = None
            except Exception:
                jobs.fail(self.factory, work, traceback.format_exc(), retry=True,
                          max_attempts=self.settings.max_attempts)
                log.exception("job %s failed in the worker", work.id)
                return
        if work.kind == "ingest":
            ingest.discard_upload(self.blobs, work)  # kept in the store as the demonstration file, if it was one
        if recorded is False or lease.lost:
            log.warning("job %s: lease lost; result of attempt %s discarded", work.id, work.attempt)

    def analysis_zygote(self):
        if self._analysis_zygote is None:
            from sandbox.launcher import ZygoteClient

            self._analysis_zygote = ZygoteClient(role="analysis")
        return self._analysis_zygote

    def execute(self, job: queue.Job) -> None:
        log.info("episode %s (run %s, seed %s, attempt %s)", job.episode_id, job.run_id, job.seed, job.attempt)
        if refusal := self.jail_refusal(job):
            queue.record_infra_failure(self.factory, job, refusal, self.settings.max_attempts)
            log.error("episode %s: %s", job.episode_id, refusal)
            return
        with LeaseKeeper(self.factory, job, self.settings.lease_seconds) as lease:
            try:
                result = self.runner.run(spec_for(job))
            except Exception:
                queue.record_infra_failure(self.factory, job, traceback.format_exc(), self.settings.max_attempts)
                log.exception("episode %s failed in the worker", job.episode_id)
                return
        result.environment["worker_backends"] = self.capabilities or {}  # what the worker that ran it carried
        if lease.lost or not queue.record_result(self.factory, job, result.as_dict()):
            log.warning("episode %s: lease lost; result of attempt %s discarded", job.episode_id, job.attempt)
            return
        self.hand_over_video(job)
        self.runner.prepare()  # the next episode's jailed child, forked now rather than on its path

    def hand_over_video(self, job: queue.Job) -> None:
        """The episode's video is drawn and encoded in the video process once its result is recorded: off
        the episode's path, and off the worker's CPU where another one is idle."""
        def submit(model, recording) -> None:
            if self.videos is not None:
                self.videos.submit(job, model, recording)

        self.runner.hand_over_video(submit)  # and the episode's world is let go of, with or without a video
        self.attach_videos()

    def attach_videos(self, finished: list | None = None) -> None:
        """Attach the videos the video process has finished to their episodes."""
        if self.videos is None:
            return
        for job, sha256, seconds in self.videos.finished() if finished is None else finished:
            if sha256 is not None:
                queue.record_video(self.factory, job, sha256)
                log.info("episode %s: video drawn in %.2f s of CPU", job.episode_id, seconds)

    def jail_refusal(self, job: queue.Job) -> str | None:
        """Why this worker's jail may not run the job, if it may not."""
        verdict = sealed_verdict(self.runner.profile, self.settings.jail_minimum, self.settings.jail_allow_weaker)
        if job.kind != "sealed" or verdict.runs_sealed:
            return None
        return f"sealed evaluation refused: this worker's jail {verdict.sentence()}"

    def _reap_now_and_then(self) -> None:
        if time.monotonic() - self._last_reap > min(REAP_EVERY_SECONDS, self.settings.lease_seconds / 2):
            self._last_reap = time.monotonic()
            if reaped := queue.reap_expired(self.factory, self.settings.max_attempts):
                log.warning("requeued %d episodes with expired leases", reaped)
            if reaped := jobs.reap(self.factory, self.settings.max_attempts):
                log.warning("requeued %d jobs with expired leases", reaped)
            queue.heartbeat(self.factory, self.owner)


def pin_threads(cpu: int) -> None:
    """Every thread of this process on `cpu`, those started at import (a BLAS pool's) too; what starts
    later inherits it."""
    for thread in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(thread), {cpu})
        except ProcessLookupError:  # it ended meanwhile
            pass


def main(settings: Settings, name: str | None = None, supervisor: int | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    loop = WorkerLoop(settings, name)
    signal.signal(signal.SIGTERM, loop.on_signal)
    signal.signal(signal.SIGINT, loop.on_signal)
    if supervisor is not None:  # started by `encore serve`; a standalone `encore worker` has none
        loop.watch_supervisor(supervisor)
    loop.run()
