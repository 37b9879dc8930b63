"""Integrity attacks: nothing a program does changes how it is judged, and no sandbox can touch another.

Each test is a real program (or analysis code) through the worker's real runner under the real jail,
reaching the channel, the C library and the filesystem as arbitrary code can. Each checks that the
outcome is classified as the program's (never as infrastructure, never retried), that what the worker
stores stays bounded and JSON-safe, and that the next episode runs normally.
"""

from __future__ import annotations

import json
import os
import textwrap
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import metaworld
import pytest

from sandbox import uids
from sandbox.launcher import ZygoteClient
from tests.conftest import episode_spec
from tests.test_jail import descendants_of, status_of
from worker import analysis
from worker.episode import EpisodeRunner
from worker.session import TRACE_BYTES

ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="the layer under test needs a root worker")
PRELUDE = """\
import numpy as np
OS = np.lib.npyio.os
C = np.ctypeslib.ctypes
LIBC = C.CDLL(None, use_errno=True)
MSGPACK = C._sys.modules['msgpack']


def raw(api, body):
    OS.write(api._channel._up, len(body).to_bytes(4, 'big') + body)


def run(api):
"""


def program(body: str) -> str:
    return PRELUDE + textwrap.indent(textwrap.dedent(body), "    ") + "\n"


def assert_storable_and_next_runs(runner, result) -> None:
    stored = json.dumps(result.as_dict())  # what record_result writes: it must never raise
    assert len(stored) < TRACE_BYTES + 200_000
    follow_up = runner.run(episode_spec("def run(api):\n    print(api.gripper()['width'] > 0)\n"))
    assert (follow_up.exit_reason, follow_up.output) == ("returned", "True\n")


# --- 1. a program's own failure is never infrastructure ----------------------------------------------
@pytest.mark.parametrize("code", [71, 0, 1, 137])
def test_exiting_with_any_status_is_the_programs_crash(runner, code):
    result = runner.run(episode_spec(program(f"api.eef()\nOS._exit({code})")))  # returns: no JailError
    assert result.exit_reason == "crashed" and result.success is False
    assert f"status {code}" in result.error
    assert_storable_and_next_runs(runner, result)


def test_exit_71_through_the_worker_is_recorded_once_and_not_retried(client, keys, settings, sessions):
    from core import queue
    from tests.conftest import PICK_PLACE_CELL, auth
    from worker.main import WorkerLoop

    source = program("api.move(api.eef()['pos'])\nOS._exit(71)")
    version = client.post(f"/api/v1/cells/{PICK_PLACE_CELL}/versions", json={"source": source},
                          headers=auth(keys["agent"])).json()
    run = client.post(f"/api/v1/versions/{version['id']}/runs", json={"seeds": "51"}, headers=auth(keys["agent"]))
    assert run.status_code in (200, 201, 202), run.text
    worker = WorkerLoop(settings.model_copy(update={"episode_media": False}))
    try:
        job = queue.claim(worker.factory, worker.owner, 30)
        worker.execute(job)
        assert queue.claim(worker.factory, worker.owner, 30) is None  # nothing was requeued
    finally:
        worker.runner.close()
    episode = client.get(f"/api/v1/runs/{run.json()['id']}/episodes/51", headers=auth(keys["admin"])).json()
    assert episode["state"] == "done" and episode["exit_reason"] == "crashed"
    assert episode.get("attempt", 1) == 1 and not episode.get("infra_errors")


@ROOT_ONLY
def test_the_memory_cgroup_killing_a_program_is_its_own_outcome(runner):
    if "cgroup" not in runner.profile:
        pytest.skip("no memory cgroup on this machine")
    result = runner.run(episode_spec(program("x = np.ones(120_000_000)\nprint(x.sum())"), memory_mib=300))
    assert result.exit_reason == "memory_limit", (result.exit_reason, result.error)
    assert "300 MiB" in result.error
    assert_storable_and_next_runs(runner, result)


# --- 2. nothing the child sends can raise in the worker or bloat what it stores ------------------------
def test_bytes_in_a_log_call_are_refused_and_stored_safely(runner):
    result = runner.run(episode_spec(program("""
        try:
            api._channel.call('log', [b'\\xff\\x00' * 1000])
        except Exception as exc:
            print('refused:', type(exc).__name__)
        api._channel.call('log', ['fine'])
    """)))
    assert result.exit_reason == "returned" and "refused: ApiError" in result.output
    refused = [e for e in result.trace if "error" in e]
    assert refused and refused[0]["args"] == [{"bytes": 2000}]
    assert_storable_and_next_runs(runner, result)


def test_a_request_nested_900_deep_is_the_programs_protocol_error(runner):
    result = runner.run(episode_spec(program("""
        pack = MSGPACK.packb
        body = b'\\x83' + pack('op') + pack('call') + pack('name') + pack('log') + pack('args')
        raw(api, body + b'\\x91' * 900 + b'\\xc0')
        import time
        time.sleep(5)
    """)))
    assert result.exit_reason == "protocol_error" and "nest" in result.error
    assert_storable_and_next_runs(runner, result)


@pytest.mark.parametrize("message", [
    "{'op': 'exit', 'status': 'raised', 'error': {'a': [1, 2]}}",
    "{'op': 'exit', 'status': ['returned']}",
    "{'op': 'call', 'name': ['capture'], 'args': 'corner'}",
    "{'op': 'call', 'name': 'move', 'args': [[1e308, float('nan'), 2 ** 63 - 1]]}",
    "{7: 'x'}",
])
def test_malformed_messages_are_classified_never_raised(runner, message):
    result = runner.run(episode_spec(program(f"""
        raw(api, MSGPACK.packb({message}, use_bin_type=True))
        import time
        time.sleep(0.5)
        api.eef()
    """)))
    assert result.exit_reason in ("protocol_error", "returned", "raised"), (result.exit_reason, result.error)
    assert_storable_and_next_runs(runner, result)


def test_an_exit_sent_behind_a_call_whose_reply_cannot_be_delivered_still_counts(runner):
    # The race in the test above, made certain: the program's end of the reply pipe is closed before
    # the worker answers the call, and its exit message already waits behind the call.
    result = runner.run(episode_spec(program("""
        OS.close(api._channel._down)
        raw(api, MSGPACK.packb({'op': 'call', 'name': 'eef', 'args': []}))
        raw(api, MSGPACK.packb({'op': 'exit', 'status': 'raised', 'error': 'hung up'}))
        import time
        time.sleep(5)
    """)))
    assert (result.exit_reason, result.error) == ("raised", "hung up")
    assert result.wall_time < 4
    assert_storable_and_next_runs(runner, result)


def test_refused_calls_draw_on_a_budget_and_are_stored_truncated(runner):
    result = runner.run(episode_spec(program("""
        junk = [[['x' * 200] * 16] * 16] * 8  # 400 kB a request, within the frame limit
        for i in range(10_000):
            try:
                api._channel.call('no_such_call', junk)
            except Exception:
                pass
    """), wall_seconds=60))
    assert result.exit_reason == "budget:refused"
    assert result.calls["by_family"]["refused"] == result.calls["limits"]["refused"] == 100
    assert len(json.dumps(result.trace)) < 1_000_000  # 101 entries, each a few kB at most
    assert_storable_and_next_runs(runner, result)


def test_the_stored_trace_has_a_byte_cap_and_says_it_was_cut(runner):
    result = runner.run(episode_spec(program("""
        for i in range(1000):
            api.log('y' * 4000)
        print('logged')
    """), wall_seconds=60))
    assert result.exit_reason == "returned" and "logged" in result.output
    assert len(json.dumps(result.trace)) <= TRACE_BYTES
    assert result.calls["trace_truncated"]["dropped_entries"] > 0
    assert_storable_and_next_runs(runner, result)


# --- 3. a child can name no process but itself ----------------------------------------------------------
def _program_pid(zygote_pid: int, timeout: float = 10.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in descendants_of(zygote_pid):
            try:
                if status_of(pid).get("Seccomp") == "2":
                    return pid
            except OSError:
                continue
        time.sleep(0.02)
    raise AssertionError("the victim's program never started")


def _cpu_limit(pid: int) -> str:
    return next(line for line in Path(f"/proc/{pid}/limits").read_text().splitlines() if "cpu time" in line)


ATTACK = """\
limit = (C.c_ulong * 2)(1, 1)
print('prlimit', LIBC.prlimit({pid}, 0, limit, None), C.get_errno())
mask = (C.c_ulong * 16)()
seen = [p for p in range(1, 4096) if LIBC.sched_getaffinity(p, C.sizeof(mask), mask) == 0]
print('affinity', seen)
print('robust', LIBC.syscall(274, {pid}, C.byref(C.c_void_p()), C.byref(C.c_size_t())), C.get_errno())
print('setown', LIBC.fcntl(1, 8, {pid}), C.get_errno())
print('setsig', LIBC.fcntl(1, 10, 9), C.get_errno())
print('self', LIBC.prlimit(0, 0, None, limit), limit[0] > 1)
"""


@contextmanager
def victim_episode():
    """Another worker's episode, running while the test attacks it: yields (its program's pid, a dict
    that holds its result once the block is left, and a reading of its CPU limit before the attack)."""
    victim_runner = EpisodeRunner()
    victim_zygote = victim_runner.zygote.ensure_running().process.pid  # started here, not in the thread
    outcome = {}
    try:
        victim = threading.Thread(target=lambda: outcome.update(result=victim_runner.run(
            episode_spec("import time\n\ndef run(api):\n    time.sleep(4)\n    print('victim done')\n"))))
        victim.start()
        pid = _program_pid(victim_zygote)
        outcome["limit_before"] = _cpu_limit(pid)
        yield pid, outcome
        outcome["limit_after"] = _cpu_limit(pid)
        victim.join()
    finally:
        victim_runner.close()
    assert outcome["limit_before"] == outcome["limit_after"]
    assert outcome["result"].exit_reason == "returned" and outcome["result"].output == "victim done\n"


def test_a_program_cannot_reach_another_running_program(runner):
    with victim_episode() as (pid, _):
        attack = runner.run(episode_spec(program(ATTACK.format(pid=pid))))
    assert attack.exit_reason == "returned", (attack.error, attack.output)
    lines = dict(line.split(" ", 1) for line in attack.output.splitlines())
    assert lines["prlimit"] == "-1 1" and lines["robust"] == "-1 1"  # EPERM: not the caller itself
    assert lines["setown"] == "-1 1" and lines["setsig"] == "-1 1"
    assert lines["self"] == "0 True"  # its own limits stay readable
    own = {1} if "pidns" in runner.profile else set()
    assert set(json.loads(lines["affinity"])) <= own  # no other process can be enumerated
    assert_storable_and_next_runs(runner, attack)


@ROOT_ONLY
def test_concurrent_children_run_under_distinct_uids(runner):
    if "uid_pool" not in runner.profile:
        pytest.skip("no uid pool on this machine")
    others = [EpisodeRunner() for _ in range(2)]
    zygotes = [other.zygote.ensure_running().process.pid for other in others]
    seen = []
    try:
        threads = [threading.Thread(target=other.run, args=(episode_spec(
            "import time\n\ndef run(api):\n    time.sleep(2.5)\n"),)) for other in others]
        for thread in threads:
            thread.start()
        for zygote in zygotes:
            pid = _program_pid(zygote)
            seen.append(int(status_of(pid)["Uid"].split()[0]))
        for thread in threads:
            thread.join()
    finally:
        for other in others:
            other.close()
    assert len(set(seen)) == 2 and all(uid >= uids.FIRST_UID for uid in seen)


# --- 4. the child's filesystem: nothing but what it may read -------------------------------------------
def test_a_program_cannot_even_stat_host_files(runner, tmp_path):
    if "mountns" not in runner.profile:
        pytest.skip("no mount namespace here: stat is not confined (encore doctor says so)")
    secret = tmp_path / "admin.key"
    secret.write_text("enc_secret")
    result = runner.run(episode_spec(program(f"""
        for path in ('{secret}', '/etc/passwd', '{metaworld.__file__}', '/proc/self/status', '/'):
            try:
                print(path, OS.stat(path).st_size)
            except OSError as exc:
                print(path, 'hidden', exc.errno)
        print('entries', OS.scandir.__name__)
    """)))
    assert result.exit_reason == "returned", (result.error, result.output)
    lines = result.output.splitlines()
    for path in (str(secret), "/etc/passwd", metaworld.__file__, "/proc/self/status"):
        assert f"{path} hidden 2" in lines  # ENOENT: the child's root does not hold it
    assert_storable_and_next_runs(runner, result)


@pytest.fixture(scope="module")
def analysis_zygote():
    zygote = ZygoteClient(role="analysis").start()
    yield zygote
    zygote.close()


@pytest.fixture
def workspace(tmp_path):
    directory = tmp_path / "packs"
    (directory / "pack_1").mkdir(parents=True)
    (directory / "pack_1" / "events.json").write_text('{"events": [1, 2, 3]}')
    for path in [directory, *directory.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    return directory


def test_analysis_code_reads_its_packs_and_nothing_of_the_simulators_or_the_project(analysis_zygote, workspace):
    repo = str(Path(__file__).resolve().parent.parent)
    targets = [Path(metaworld.__file__).parent / "assets" / "sawyer_xyz" / "sawyer_pick_place_v3.xml",
               Path(metaworld.__file__), Path(repo) / "server" / "config.py", Path("/etc/passwd")]
    code = textwrap.dedent(f"""
        import json, os, sys
        print('pack', json.load(open('pack_1/events.json'))['events'])
        for path in {[str(t) for t in targets]!r}:
            try:
                os.stat(path)
                print('visible', path)
            except OSError:
                pass
            try:
                open(path).read(10)
                print('read', path)
            except OSError:
                pass
        print('repo on path', {repo!r} in sys.path)
        try:
            print('root', sorted(os.listdir('/')))
        except OSError:
            print('root []')  # Landlock does not let it list the root at all
    """)
    result = analysis.run(analysis_zygote, code, workspace, wall_seconds=30)
    assert result.exit_reason == "returned", (result.error, result.output)
    assert "pack [1, 2, 3]" in result.output
    assert "read " not in result.output and "repo on path False" in result.output
    if "mountns" in analysis_zygote.profile:
        assert "visible" not in result.output
        root = json.loads(result.output.split("root ", 1)[1].splitlines()[0].replace("'", '"'))
        assert "etc" not in root and "proc" not in root and "sys" not in root


def test_analysis_images_are_limited_by_the_trusted_side(analysis_zygote, workspace):
    """The child's own limit is bypassed by writing image frames to the channel directly."""
    code = textwrap.dedent("""
        import sys
        protocol = sys.modules['sandbox.protocol']
        png = b'\\x89PNG\\r\\n\\x1a\\n' + b'\\0' * 100_000
        for i in range(24):
            protocol.send(show.__self__._up, {'op': 'image', 'name': f'raw {i}', 'png': png})
    """)
    result = analysis.run(analysis_zygote, code, workspace, wall_seconds=30)
    assert result.exit_reason == "returned", (result.error, result.output)
    assert len(result.images) == analysis.MAX_IMAGES and result.images_dropped == 24 - analysis.MAX_IMAGES
    assert "16 images dropped" in result.output


def test_analysis_code_cannot_reach_a_running_program(analysis_zygote, workspace):
    """An agent's analysis run aims the same calls at another cell's running episode."""
    with victim_episode() as (pid, _):
        code = "import ctypes as C\nLIBC = C.CDLL(None, use_errno=True)\n" + ATTACK.format(pid=pid)
        attack = analysis.run(analysis_zygote, code, workspace, wall_seconds=30)
    assert attack.exit_reason == "returned", (attack.error, attack.output)
    lines = dict(line.split(" ", 1) for line in attack.output.splitlines())
    assert lines["prlimit"] == "-1 1" and lines["setown"] == "-1 1"
