"""The start_frames job: a task's start frame per axis (the scene camera's view of each axis's first
development seed), rendered here for the dashboard, which queued the job and serves the cached PNGs
(web/startframes.py). The server never builds a simulator; a worker with the task's backend does."""

from __future__ import annotations

import os
import tempfile

from sqlalchemy.orm import Session, sessionmaker

from core import jobs
from core.blobs import start_frame_path
from worker.video import start_frame


def run_job(factory: sessionmaker[Session], data_dir, job: jobs.Claimed) -> bool:
    """Render every frame the job asks for ({name, backend, env_name, seed, scene, cameras, horizon}) and
    record which; False if the lease was lost meanwhile."""
    rendered = []
    for item in job.payload["frames"]:
        target = start_frame_path(data_dir, item["name"])
        png = start_frame(item["backend"], item["env_name"], int(item["seed"]), scene=item.get("scene") or {},
                          cameras=list(item["cameras"]), horizon=int(item["horizon"]))
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=target.parent, delete=False, suffix=".tmp") as tmp:
            tmp.write(png)
        os.replace(tmp.name, target)  # atomic: the dashboard never serves half a PNG
        rendered.append(item["name"])
    return jobs.record_job_result(factory, job, {"rendered": rendered})
