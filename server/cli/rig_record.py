"""`python -m server.cli.rig_record`: record demonstrations on the rig by leader-follower teleoperation
(worker/rig/record.py), for a rig task of the catalog; see that module for what a recording holds."""

from __future__ import annotations

import argparse
from pathlib import Path

from server.catalog.builtin import backend_of, task_by_id
from worker.rig import config as rig_config
from worker.rig import record as recording
from worker.rig.leaders import DriverLeaders, scripted


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=recording.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rig-config", required=True, help="the rig's calibration file (as ENCORE_RIG_CONFIG)")
    parser.add_argument("--task", required=True, help="a rig task id, e.g. rig.cube-handover")
    parser.add_argument("--out", required=True, help="the HDF5 file to write")
    parser.add_argument("-n", type=int, default=1, help="how many demonstrations (the scene is reset between them)")
    leader = parser.add_mutually_exclusive_group(required=True)
    leader.add_argument("--leaders", help="the leader arms' controller addresses, comma-separated, robot0's first")
    leader.add_argument("--scripted", action="store_true", help="a scripted leader (the simulated rig)")
    parser.add_argument("--seconds", type=float, default=30.0, help="each demonstration's length (leader arms)")
    parser.add_argument("--segment-s", type=float, default=0.5, help="seconds per waypoint (scripted leader)")
    parser.add_argument("--approach-s", type=float, default=recording.APPROACH_S)
    args = parser.parse_args(argv)
    try:
        task = task_by_id(args.task)
        if backend_of(task) != "rig":
            raise ValueError(f"{args.task} is not a rig task")
        config = rig_config.load(args.rig_config)
        if args.scripted:
            leaders = [scripted(task.env_name, args.segment_s) for _ in range(args.n)]
            between = None
        else:
            ips = [ip.strip() for ip in args.leaders.split(",") if ip.strip()]
            leaders = [DriverLeaders(ips, args.seconds) for _ in range(args.n)]
            between = lambda n: input(f"demonstration {n + 1} of {args.n}: arrange the scene, take the leaders, "  # noqa: E731
                                      "press Enter to start ")
        episodes = recording.record(config, task.env_name, task.intent, leaders, Path(args.out),
                                    approach_s=args.approach_s, between=between)
    except (ValueError, recording.RecordingFailed) as exc:
        raise SystemExit(f"error: {exc}") from None
    print(f"wrote {len(episodes)} demonstrations of {args.task} to {args.out}: "
          + ", ".join(f"{len(e)} steps" for e in episodes) + f"; upload: encore demos add {args.out} --task {args.task}")


if __name__ == "__main__":
    main()
