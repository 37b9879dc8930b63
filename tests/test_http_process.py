"""An HTTP process of `encore serve` (server/app.py app_from_environment) freezes its startup heap out of
the garbage collector's sight, so that a full collection, which stops every request in the process,
scans only what came after (milliseconds instead of a tenth of a second or more)."""

import json
import os
import subprocess
import sys
from pathlib import Path

from core.config import Settings
from server.app import SERVER_PID_ENV, SETTINGS_ENV

ROOT = Path(__file__).resolve().parent.parent
HTTP_PROCESS = """
import gc, json
from server.app import app_from_environment
app = app_from_environment()
print(json.dumps({"frozen": gc.get_freeze_count(), "collected_over": len(gc.get_objects())}))
"""


def test_an_http_process_freezes_its_startup_heap(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", database_url=f"sqlite:///{tmp_path}/encore.db")
    env = {**os.environ, SETTINGS_ENV: settings.model_dump_json(), SERVER_PID_ENV: str(os.getpid())}
    done = subprocess.run([sys.executable, "-c", HTTP_PROCESS], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    counts = json.loads(done.stdout.splitlines()[-1])
    assert counts["frozen"] > 100_000, counts  # the app, its modules and the ORM's mappers
    assert counts["collected_over"] < counts["frozen"] / 10, counts
