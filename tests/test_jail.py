"""The jail's layers: what the probe finds here, what a running child is under, the non-root path
(a zygote that dropped its privileges), and failing closed when a layer cannot be applied."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from sandbox import jail, policy, protocol, uids
from sandbox.launcher import JailUnavailable, ZygoteClient
from sandbox.zygote import Zygote
from tests.conftest import episode_spec
from tests.test_escapes import children_of
from worker.episode import EpisodeRunner

ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="needs root to compare with the dropped path")


@contextmanager
def forked_zygote(as_nobody: bool = False, tamper=None):
    """A zygote forked from this (already loaded) process, optionally as uid nobody."""
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    pid = os.fork()
    if pid == 0:
        try:
            ours.close()
            policy.preload()  # while the interpreter's files are still readable (/root is 0700 here)
            if as_nobody:
                os.setgroups([])
                os.setresgid(jail.NOBODY, jail.NOBODY, jail.NOBODY)
                os.setresuid(jail.NOBODY, jail.NOBODY, jail.NOBODY)
            plan = jail.probe()
            if tamper:
                tamper(plan)
            Zygote(theirs, plan).serve()
        except BaseException:
            import traceback

            traceback.print_exc()
        finally:
            os._exit(0)
    theirs.close()
    client = ZygoteClient().attach(ours)
    try:
        yield EpisodeRunner(client)
    finally:
        client.close()
        os.waitpid(pid, 0)


def status_of(pid: int) -> dict[str, str]:
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    return dict(line.split(":\t", 1) for line in lines if ":\t" in line)


@ROOT_ONLY
def test_as_root_every_layer_is_used(runner):
    assert set(runner.profile) == set(jail.LAYERS) - {"userns"}


def descendants_of(pid: int) -> list[int]:
    found, frontier = [], [pid]
    while frontier:
        children = [c for parent in frontier for c in children_of(parent)]
        found += children
        frontier = children
    return found


def test_a_running_child_is_confined(runner):
    """Read the child's own /proc entry while it runs: seccomp, no new privileges, its own uid, session,
    PID namespace (where it is pid 1) and mount namespace."""
    seen = {}
    zygote = runner.zygote.ensure_running().process.pid

    def watch():
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and seen.get("Seccomp") != "2":
            for pid in descendants_of(zygote):
                status = status_of(pid)
                if status.get("Seccomp") == "2":
                    seen.update(status, pid=pid, sid=os.getsid(pid), pgid=os.getpgid(pid),
                                netns=os.readlink(f"/proc/{pid}/ns/net"), mntns=os.readlink(f"/proc/{pid}/ns/mnt"),
                                root=os.readlink(f"/proc/{pid}/root"))
            time.sleep(0.02)

    watcher = threading.Thread(target=watch)
    watcher.start()
    result = runner.run(episode_spec("import time\n\ndef run(api):\n    time.sleep(1.5)\n"))
    watcher.join()
    assert result.exit_reason == "returned"
    assert seen["Seccomp"] == "2" and seen["NoNewPrivs"] == "1"
    assert seen["sid"] == seen["pgid"] == seen["pid"]
    assert seen["netns"] != os.readlink("/proc/self/ns/net")
    if "pidns" in runner.profile:
        assert seen["NSpid"].split() == [str(seen["pid"]), "1"]
    if "mountns" in runner.profile:
        assert seen["mntns"] != os.readlink("/proc/self/ns/mnt") and seen["root"] != "/"
    if "uid_pool" in runner.profile:
        assert int(seen["Uid"].split()[0]) >= uids.FIRST_UID
    elif os.geteuid() == 0:
        assert seen["Uid"].split()[0] == str(jail.NOBODY)


@pytest.mark.skipif(os.geteuid() != 0, reason="PID namespaces need root")
def test_children_alive_at_once_are_each_pid_1_of_a_namespace_of_their_own(runner):
    """The zygote makes a namespace per child and goes back to its own between them (no keeper): every
    child, the second and third included, is pid 1 of its own namespace, and the zygote's stays its own.
    A child killed by a signal is reported with that signal."""
    zygote = runner.zygote.ensure_running()
    assert "pidns" in zygote.profile
    children = [zygote.spawn(jail.Limits()) for _ in range(3)]
    try:
        for child in children:
            protocol.recv(child.up_fd, max_bytes=64, arrays=False, deadline=time.monotonic() + 10)  # its hello
        namespaces = {os.readlink(f"/proc/{child.pid}/ns/pid") for child in children}
        assert [status_of(child.pid)["NSpid"].split() for child in children] == [[str(c.pid), "1"] for c in children]
        assert len(namespaces) == 3 and os.readlink(f"/proc/{zygote.process.pid}/ns/pid") not in namespaces
        assert os.readlink(f"/proc/{zygote.process.pid}/ns/pid") == os.readlink("/proc/self/ns/pid")
    finally:
        statuses = [child.kill() for child in children]
    assert statuses == [-9, -9, -9]


NON_ROOT_ATTEMPTS = {
    "read-passwd": ("np.lib.npyio.os.open('/etc/passwd', 0)", "jail_violation"),
    "socket": ("np.ctypeslib.ctypes.CDLL(None).socket(2, 1, 0)", "jail_violation"),
    "fork": ("np.lib.npyio.os.fork()", "jail_violation"),
    "memory": ("np.ones(1 << 31)", "raised"),
    "ordinary": ("print(np.linalg.norm(api.eef()['pos']) > 0)", "returned"),
}


@pytest.fixture(scope="module")
def nobody_runner():
    with forked_zygote(as_nobody=True) as dropped:
        yield dropped


def test_the_non_root_path_keeps_landlock_seccomp_and_namespaces(nobody_runner):
    profile = set(nobody_runner.profile)
    assert {"session", "rlimits", "fds", "no_new_privs", "landlock", "seccomp"} <= profile
    assert "uid" not in profile and "cgroup" not in profile
    assert {"userns", "netns"} <= profile  # unprivileged user namespaces are on here
    assert jail.missing_from(list(profile), jail.DEFAULT_MINIMUM) == []


@pytest.mark.parametrize("name", NON_ROOT_ATTEMPTS)
def test_the_non_root_path_contains_escapes(nobody_runner, name):
    body, expected = NON_ROOT_ATTEMPTS[name]
    result = nobody_runner.run(episode_spec(f"import numpy as np\n\ndef run(api):\n    {body}\n"))
    assert result.exit_reason == expected, (result.error, result.output)
    if name == "ordinary":
        assert result.output == "True\n"


def test_a_layer_that_fails_in_the_child_stops_the_program_before_it_runs():
    def break_landlock(plan):
        plan.layers["landlock"] = jail.Layer("landlock", True)
        plan.landlock_abi = -1  # no rights table: applying it raises in the child

    with forked_zygote(tamper=break_landlock) as broken:
        with pytest.raises(jail.JailError):
            broken.run(episode_spec("def run(api):\n    print('ran')\n"))


@pytest.mark.skipif(os.geteuid() != 0, reason="cgroups are only used as root")
def test_a_layer_the_zygote_cannot_prepare_is_reported():
    def break_cgroups(plan):
        plan.cgroup_root = {"pids": Path("/nonexistent/pids"), "memory": Path("/nonexistent/memory")}

    with forked_zygote(tamper=break_cgroups) as broken:
        with pytest.raises(JailUnavailable, match="could not start a jailed child"):
            broken.run(episode_spec("def run(api):\n    pass\n"))


def test_a_killed_zygote_is_replaced(runner):
    first = runner.zygote.process.pid
    os.kill(first, 9)
    runner.zygote.process.wait()
    result = runner.run(episode_spec("def run(api):\n    print('again')\n"))
    assert result.output == "again\n" and runner.zygote.process.pid != first


def test_minimum_profiles_and_the_one_sealed_verdict():
    assert jail.missing_from(["seccomp", "landlock"], ["seccomp", "cgroup"]) == ["cgroup"]
    assert jail.missing_from(list(jail.LAYERS), jail.DEFAULT_MINIMUM) == []
    assert jail.sealed_verdict(list(jail.LAYERS), jail.DEFAULT_MINIMUM, False).state == "met"
    weaker = jail.sealed_verdict(["seccomp"], ["seccomp", "cgroup"], True)
    assert weaker.state == "weaker allowed" and weaker.runs_sealed and "cgroup" in weaker.sentence()
    refused = jail.sealed_verdict(["seccomp"], ["seccomp", "cgroup"], False)
    assert refused.state == "refused" and not refused.runs_sealed and "refused" in refused.sentence()


def test_doctor_reports_layers_and_the_sealed_minimum():
    env = {**os.environ, "ENCORE_JAIL_MINIMUM": "seccomp,landlock,no-such-layer"}
    result = subprocess.run([sys.executable, "-m", "server.cli.main", "doctor", "--json"], env=env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert {layer["name"] for layer in report["layers"]} == set(jail.LAYERS)
    assert "seccomp" in report["profile"] and report["missing"] == ["no-such-layer"] and report["verdict"] == "refused"
    assert report["rendering"].startswith("ok") and report["versions"]["mujoco"] == "3.3.0"
    human = subprocess.run([sys.executable, "-m", "server.cli.main", "doctor"], capture_output=True, text=True,
                           timeout=120).stdout
    assert "landlock" in human and "met: sealed evaluation runs here" in human


def test_a_readable_directory_reached_through_a_link_is_readable_by_its_real_name_too(tmp_path):
    """A virtual environment behind a symlink: its libraries may resolve their own paths (matplotlib's font
    cache does), and the analysis jail's view must hold them there too."""
    real = tmp_path / "real" / "site-packages"
    real.mkdir(parents=True)
    (tmp_path / "linked").symlink_to(tmp_path / "real")
    paths = jail.readable_paths([str(tmp_path / "linked" / "site-packages")])
    assert str(tmp_path / "linked" / "site-packages") in paths and str(real) in paths
