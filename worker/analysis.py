"""Running an agent's analysis code on a cell's packs, in the jail, with the packs read-only."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from sandbox import jail, protocol
from sandbox.launcher import ZygoteClient

WALL_SECONDS = 60.0
MAX_IMAGES = 8  # enforced here, whatever the child's runtime does
MAX_IMAGE_BYTES = 4 << 20
MAX_OUTPUT_IMAGE_BYTES = 12 << 20  # all the images of one analysis run together
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass
class AnalysisResult:
    exit_reason: str  # returned | raised | wall_clock | crashed | jail_violation | protocol_error
    output: str
    error: str | None = None
    images: list[tuple[str, bytes]] = field(default_factory=list)
    images_dropped: int = 0  # past MAX_IMAGES or MAX_OUTPUT_IMAGE_BYTES


def workspace(packs: list[tuple[int, Path]], key: str) -> Path:
    """The packs unpacked as pack_<position>/..., read-only for everyone, in a directory the jailed
    child (running as nobody) can reach. Reused while the cell's packs stay the same."""
    root = Path(tempfile.gettempdir()) / f"encore-workspaces-{os.getuid()}"
    root.mkdir(mode=0o755, exist_ok=True)
    root.chmod(0o755)
    target = root / key
    if target.is_dir():
        return target
    staging = Path(tempfile.mkdtemp(dir=root))
    for position, archive in packs:
        with zipfile.ZipFile(archive) as z:
            z.extractall(staging / f"pack_{position}")
    for path in [staging, *staging.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        os.rename(staging, target)
    except OSError:  # another request made it first
        shutil.rmtree(staging, ignore_errors=True)
    return target


def run(zygote: ZygoteClient, code: str, directory: Path, wall_seconds: float | None = None) -> AnalysisResult:
    wall_seconds = wall_seconds or WALL_SECONDS
    child = zygote.ensure_running().spawn(jail.Limits(cpu_seconds=int(wall_seconds) + 5), workspace=str(directory))
    images = _Images()
    outcome: tuple[str, str | None] = ("crashed", None)
    deadline = time.monotonic() + wall_seconds
    try:
        hello = protocol.recv(child.up_fd, max_bytes=64, arrays=False, deadline=time.monotonic() + 10)
        if hello.get("op") != "hello":
            raise protocol.ProtocolError("malformed", "no hello")
        protocol.send(child.down_fd, {"op": "start", "code": code}, deadline=deadline)
        outcome = _collect(child, images, deadline)
    except protocol.ProtocolError as exc:
        outcome = ("wall_clock", "the analysis ran out of time") if exc.kind == "timeout" else \
            ("crashed", None) if exc.kind == "closed" else ("protocol_error", str(exc))
    finally:
        status = child.kill()
    exit_reason, error = outcome
    if exit_reason == "crashed" and status is not None and status < 0:
        import signal

        name = signal.Signals(-status).name
        exit_reason = "jail_violation" if name == "SIGSYS" else "crashed"
        error = "a forbidden system call (writing, sockets, processes...)" if name == "SIGSYS" else f"killed by {name}"
    output = child.output.text()
    if images.dropped:
        output += f"\n[{images.dropped} images dropped: at most {MAX_IMAGES} images, {MAX_OUTPUT_IMAGE_BYTES} bytes]\n"
    return AnalysisResult(exit_reason, output, error, images.kept, images.dropped)


class _Images:
    """The images an analysis run returns, within the limits, counted here rather than in the child."""

    def __init__(self):
        self.kept: list[tuple[str, bytes]] = []
        self.bytes = self.dropped = 0

    def add(self, name: object, png: bytes) -> None:
        if len(self.kept) >= MAX_IMAGES or self.bytes + len(png) > MAX_OUTPUT_IMAGE_BYTES:
            self.dropped += 1
            return
        self.bytes += len(png)
        self.kept.append((name[:80] if isinstance(name, str) else "image", png))


def _collect(child, images: _Images, deadline: float) -> tuple[str, str | None]:
    while True:
        message = protocol.recv(child.up_fd, max_bytes=MAX_IMAGE_BYTES + 1024, arrays=False, deadline=deadline)
        if message.get("op") == "exit":
            status, error = message.get("status"), message.get("error")
            if status == "raised" and isinstance(error, str):
                return "raised", error
            return ("returned", None) if status == "returned" else ("protocol_error", "a malformed exit message")
        png = message.get("png")
        if message.get("op") != "image" or not isinstance(png, bytes) or not png.startswith(PNG_SIGNATURE):
            return "protocol_error", "the analysis sent something other than a PNG image or its exit"
        images.add(message.get("name"), png)


def run_job(factory, blobs, zygote: ZygoteClient, job) -> bool:
    """Execute an analysis job (core.jobs.Claimed): the cell's packs as the workspace, the images into
    the blob store; True if this attempt recorded the result."""
    import hashlib

    from core import jobs
    from core.packs import ANALYSIS_IMAGES, PACKS, packs_of

    with factory() as session:
        packs = [(position, pack.sha256) for position, pack in packs_of(session, job.cell_id)]
    key = hashlib.sha256("".join(sha for _, sha in packs).encode()).hexdigest()[:24]
    directory = workspace([(position, blobs.path(PACKS, sha, ".zip")) for position, sha in packs], key)
    result = run(zygote, job.payload["code"], directory)
    images = [{"name": name, "sha256": blobs.put(ANALYSIS_IMAGES, png, ".png")} for name, png in result.images]
    return jobs.record_job_result(factory, job, {"exit_reason": result.exit_reason, "output": result.output,
                                                 "error": result.error, "images": images,
                                                 "images_dropped": result.images_dropped})
