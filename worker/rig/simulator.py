"""Simulated WidowX AI controllers (trossen-arm-sim: MuJoCo behind the controller's own wire protocol, so
the unmodified driver connects to it as to hardware), one server per arm on its own loopback address.

    python -m worker.rig.simulator --host 127.0.0.2     # one arm's controller, until SIGTERM
    python -m worker.rig.simulator --rig DIR            # both arms, and DIR/rig.json for ENCORE_RIG_CONFIG

SIGUSR1 puts a server's controller into an error state (joint_overheated), as a hardware fault would:
the tests use it for the driver's error path. `SimulatedRig` starts the servers as subprocesses (of
this interpreter, or `python` where trossen-arm-sim lives in another environment) and writes a rig config
that points at them with the simulated camera source.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

HOSTS = ("127.0.0.2", "127.0.0.3")
READY = "encore-rig-sim ready"
START_SECONDS = 20.0
TCP_PORT = 50001

# Two arms side by side, 0.6 m apart, facing +x over a table; four cameras as on the paper's rig: one
# over the table, one facing the arms, one to each side.
SIM_RIG = {
    "name": "simulated-rig",
    "camera_source": "simulated",
    "arms": [{"name": "robot0", "ip": HOSTS[0]},
             {"name": "robot1", "ip": HOSTS[1], "base": {"xyz": [0.0, -0.6, 0.0], "rpy": [0, 0, 0]}}],
    "cameras": [
        {"name": "cam_high", "T_base_cam": {"xyz": [0.3, -0.3, 0.9], "rpy": [3.14159265, 0, -1.5707963]}},
        {"name": "cam_front", "T_base_cam": {"xyz": [0.9, -0.3, 0.35], "rpy": [-2.0, 0, 1.5707963]}},
        {"name": "cam_left", "T_base_cam": {"xyz": [0.3, 0.35, 0.4], "rpy": [-2.2, 0, 3.14159265]}},
        {"name": "cam_right", "T_base_cam": {"xyz": [0.3, -0.95, 0.4], "rpy": [-2.2, 0, 0]}},
    ],
    "scene": {"size": 256, "fovy_deg": 58.0,
              "objects": [{"name": "cube", "type": "box", "pos": [0.3, -0.1, 0.02], "size": [0.02, 0.02, 0.02],
                           "rgba": [0.85, 0.1, 0.1, 1]},
                          {"name": "cup", "type": "cylinder", "pos": [0.35, -0.6, 0.045], "size": [0.035, 0.045],
                           "rgba": [0.1, 0.3, 0.85, 1]}]},
}


class SimulatorUnavailable(RuntimeError):
    """The simulated controllers could not be started here (the tests skip, saying why)."""


def serve(host: str, scene: str | None) -> None:
    from trossen_arm_sim.protocol import ErrorState
    from trossen_arm_sim.server import TrossenArmSimServer
    from trossen_arm_sim.sim import DEFAULT_SCENE, WidowXSim

    sim = WidowXSim(scene or DEFAULT_SCENE)
    sim.start()
    server = TrossenArmSimServer(sim, host=host)
    server.start()
    signal.signal(signal.SIGUSR1, lambda *_: server.fault(ErrorState.JOINT_OVERHEATED,
                                                          "simulated fault: joint 2 overheated"))
    stopping = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM, signal.SIGUSR1})  # a parent may have blocked them
    print(READY, flush=True)
    try:
        while not stopping:
            time.sleep(0.2)
    finally:
        server.stop()
        sim.stop()


class SimulatedRig:
    """Both arms' simulated controllers as subprocesses, and a rig config for them (`config_path`)."""

    def __init__(self, directory: str | os.PathLike, python: str | None = None, hosts=HOSTS):
        self.directory, self.python, self.hosts = Path(directory), python or sys.executable, hosts
        self.processes: list[subprocess.Popen] = []
        self.config_path = self.directory / "rig.json"

    def start(self) -> "SimulatedRig":
        self.directory.mkdir(parents=True, exist_ok=True)
        for host in self.hosts:
            if _port_open(host):
                self.stop()
                raise SimulatorUnavailable(f"{host}:{TCP_PORT} is taken already (another simulated rig running?)")
            self.processes.append(subprocess.Popen(
                [self.python, "-m", "worker.rig.simulator", "--host", host], stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL, text=True, cwd=Path(__file__).resolve().parents[2]))
        for process, host in zip(self.processes, self.hosts):
            self._wait_ready(process, host)
        config = json.loads(json.dumps(SIM_RIG))
        for arm, host in zip(config["arms"], self.hosts):
            arm["ip"] = host
        config["lock_dir"] = str(self.directory)
        self.config_path.write_text(json.dumps(config, indent=1))
        return self

    def _wait_ready(self, process: subprocess.Popen, host: str) -> None:
        deadline = time.monotonic() + START_SECONDS
        line = ""
        while time.monotonic() < deadline and process.poll() is None:
            line = process.stdout.readline()
            if READY in line:
                return
        self.stop()
        raise SimulatorUnavailable(f"the simulated controller at {host} did not start "
                                   f"(exit status {process.poll()}, last output {line.strip()!r})")

    def fault(self, index: int) -> None:
        """Put arm `index`'s controller into an error state."""
        self.processes[index].send_signal(signal.SIGUSR1)

    def stop(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                process.terminate()
        for process in self.processes:
            try:
                process.wait(5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        self.processes.clear()

    def __enter__(self) -> "SimulatedRig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _port_open(host: str) -> bool:
    with socket.socket() as probe:
        probe.settimeout(0.2)
        return probe.connect_ex((host, TCP_PORT)) == 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--host", help="serve one arm's controller on this address")
    parser.add_argument("--scene", help="MJCF scene for trossen-arm-sim (default: its own)")
    parser.add_argument("--rig", help="start both arms and write DIR/rig.json")
    args = parser.parse_args()
    if args.host:
        serve(args.host, args.scene)
        return
    if not args.rig:
        parser.error("give --host or --rig")
    stopping = {signal.SIGINT, signal.SIGTERM}
    rig = SimulatedRig(args.rig).start()
    signal.pthread_sigmask(signal.SIG_BLOCK, stopping)  # taken by sigwait below, so the servers are stopped too
    print(f"simulated rig up; export ENCORE_RIG_CONFIG={rig.config_path}", flush=True)
    try:
        signal.sigwait(stopping)
    finally:
        rig.stop()


if __name__ == "__main__":
    main()
