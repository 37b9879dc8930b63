"""`encore`: run the service (serve, worker, migrate) and talk to it over HTTP (everything else)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from server.client import ApiClient, ApiFailure
from server.cli.output import ProgressBar, emit_json, table
from core.config import Settings


class CliError(Exception):
    """A command's own refusal (a bad argument, an unreadable file), said in one line."""


DEFAULT_URL = "http://127.0.0.1:8000"


def settings_from(args) -> Settings:
    overrides = {name: getattr(args, name) for name in ("data_dir", "database_url", "host", "port", "workers", "cpu",
                                                         "executor", "ray_address")
                 if getattr(args, name, None) is not None}
    return Settings(**overrides)


def client_from(args, timeout: float = 30.0) -> ApiClient:
    return ApiClient(args.url or os.environ.get("ENCORE_URL", DEFAULT_URL), args.key or os.environ.get("ENCORE_KEY"),
                  timeout=timeout)


# --- service commands -----------------------------------------------------------------------------
def cmd_serve(args) -> None:
    from server.cli.serve import serve

    serve(settings_from(args))


def cmd_worker(args) -> None:
    if args.env:  # run in that worker environment's interpreter (worker/environments.py)
        from worker.environments import reexec_worker

        reexec_worker(args.env, sys.argv[1:], settings_from(args))
    from worker.main import main

    main(settings_from(args), args.name, args.supervisor)


def cmd_migrate(args) -> None:
    from core.database import upgrade

    settings = settings_from(args)
    settings.ensure_data_dir()
    upgrade(settings.resolved_database_url())
    print(f"database at head: {settings.resolved_database_url()}")


def cmd_doctor(args) -> None:
    from server.cli.doctor import diagnose

    report = diagnose(settings_from(args))
    if args.json:
        emit_json(report)
        return
    print(f"Jail layers on this machine (the worker runs as uid {report['uid']}):")
    table([{**layer, "available": "yes" if layer["available"] else "no"} for layer in report["layers"]],
          ["name", "available", "detail"])
    print(f"\nprofile:        {'+'.join(report['profile'])}")
    print(f"sealed minimum: {','.join(report['minimum'])}")
    print(f"                {report['verdict_text']}")
    readable = report["readable"]
    print(f"\nreadable by a policy program: {readable['programs']}")
    print("readable by analysis code:    " + "\n                              ".join(readable["analysis"]))
    print(f"everything else:              {readable['hidden']}")
    print(f"\nrendering:      {report['rendering']}")
    print("versions:       " + ", ".join(f"{k} {v}" for k, v in report["versions"].items()))


def cmd_demos_record(args) -> None:
    import warnings

    from server.catalog.builtin import backend_of, task_by_id
    from worker.demos.record import record

    warnings.filterwarnings("ignore", module="metaworld")
    try:
        task = task_by_id(args.task)
        episodes = record(task, args.n, Path(args.output), backend=backend_of(task), first_seed=args.first_seed,
                          image_size=args.image_size)
    except (ValueError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    summary = {"file": args.output, "task": args.task, "demos": [{"seed": e.seed, "steps": len(e)} for e in episodes]}
    if args.json:
        emit_json(summary)
    else:
        print(f"wrote {len(episodes)} demonstrations of {args.task} to {args.output}: "
              + ", ".join(f"seed {e.seed} ({len(e)} steps)" for e in episodes))


def cmd_packs_build(args) -> None:
    """Distill demonstration files locally, printing each pack's content hash."""
    from server.catalog.builtin import backend_of, task_by_id
    from worker.distill.pack import build
    from worker.distill.render import StateRenderer, needs_replay
    from worker.ingest import Refused, read_for_task

    try:
        task = task_by_id(args.task)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    axis_envs = sorted({a.env_name for a in task.axes.values() if a.env_name})  # as the upload's job is given them
    renderer, packs = None, []
    try:
        for path in args.files:
            try:  # the upload's own check: recorded for this task's simulator and environment (or an axis's)
                demo_file = read_for_task(Path(path), backend_of(task), task.env_name, axis_envs)
            except Refused as exc:
                raise CliError(f"{path}: {exc}") from None
            for demo in demo_file.demos:
                if needs_replay(demo) and renderer is None:
                    renderer = StateRenderer(backend_of(task), task.env_name)
                pack = build(demo_file, demo, intent=task.intent, variant=args.variant, renderer=renderer)
                if args.out:
                    Path(args.out).mkdir(parents=True, exist_ok=True)
                    (Path(args.out) / f"{pack.sha256}.zip").write_bytes(pack.archive)
                packs.append({"file": path, "demo": demo.key, "variant": pack.variant, "sha256": pack.sha256,
                              "bytes": len(pack.archive), "files": len(pack.files)})
    finally:
        if renderer is not None:
            renderer.close()
    if args.json:
        emit_json(packs)
    else:
        table(packs, ["file", "demo", "variant", "sha256", "bytes"])


def cmd_demos_add(args) -> None:
    path = Path(args.file)
    try:
        handle = path.open("rb")
    except OSError as exc:
        raise CliError(f"cannot read {path}: {exc.strerror}") from None
    client = client_from(args, timeout=600)
    with handle:
        job = client.post(f"/tasks/{args.task}/demonstrations", content=handle,
                          headers={"content-type": "application/x-hdf5"})
    result = wait_for_job(client, job, "distilling")["result"]
    if args.json:
        emit_json(result)
        return
    print(f"{len(result['demonstrations'])} demonstrations of {args.task} (file sha256 {result['file_sha256']})")
    table([{"demo": d["demo_key"], "steps": d["steps"], **d["packs"]} for d in result["demonstrations"]],
          ["demo", "steps", "full", "images", "raw"])
    print(f"cells drawing on them: {', '.join(result['cells']) or 'none'}")


def cmd_packs_list(args) -> None:
    packs = client_from(args).get(f"/cells/{args.cell}/packs")
    emit_json(packs) if args.json else table(packs, ["position", "variant", "steps", "size", "sha256"])


PACKS_WAIT_SECONDS = 10.0


def cmd_packs_download(args) -> None:
    """A cell without packs writes nothing and fails (409 while they are being built); --wait waits for them."""
    client = client_from(args, timeout=600)
    while True:
        try:
            data = client.get_bytes(f"/cells/{args.cell}/packs.zip")
            break
        except ApiFailure as exc:
            if exc.status != 409 or not args.wait:
                raise
            print(f"{exc.message.partition(': ')[2] or exc.message}; waiting", file=sys.stderr)
            time.sleep(PACKS_WAIT_SECONDS)
    Path(args.output).write_bytes(data)
    print(f"wrote {len(data)} bytes to {args.output}", file=sys.stderr)


# --- client commands ------------------------------------------------------------------------------
def cmd_keys_create(args) -> None:
    if args.offline:
        key = _create_key_offline(args)
    else:
        key = client_from(args).post("/keys", json={"role": args.role, "cells": args.cell, "name": args.name})
    if args.json:
        emit_json(key)
    else:
        scope = ", ".join(key["cells"]) or "all cells"
        print(key["key"])
        print(f"({key['role']} key {key['prefix']}, {scope}; the secret is shown only now)", file=sys.stderr)


def _create_key_offline(args) -> dict:
    from server.auth.schemas import KeyOut
    from server.auth.service import create_key
    from server.catalog.service import sync_builtin
    from core.database import make_engine, make_sessionmaker, transaction, upgrade
    from server.errors import DomainError

    settings = settings_from(args)
    settings.ensure_data_dir()
    upgrade(settings.resolved_database_url())
    try:
        with transaction(make_sessionmaker(make_engine(settings.resolved_database_url()))) as session:
            sync_builtin(session)
            key, plaintext = create_key(session, args.role, args.cell, args.name)
            return {**KeyOut.of(key).model_dump(mode="json"), "key": plaintext}
    except DomainError as exc:
        raise CliError(exc.message) from None


def cmd_keys_list(args) -> None:
    keys = client_from(args).get("/keys")
    emit_json(keys) if args.json else table(keys, ["id", "prefix", "role", "name", "cells", "revoked"])


def cmd_tasks(args) -> None:
    tasks = client_from(args).get("/tasks")
    emit_json(tasks) if args.json else table(tasks, ["id", "backend", "horizon", "intent"])


def cmd_cells(args) -> None:
    cells = client_from(args).get("/cells")
    emit_json(cells) if args.json else table(cells, ["id", "task", "axis", "arm", "dev_seeds", "frozen_version"])


def cmd_brief(args) -> None:
    brief = client_from(args).get(f"/cells/{args.cell}/brief")
    emit_json(brief) if args.json else print(brief["text"])


def cmd_submit(args) -> None:
    path = Path(args.file)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CliError(f"cannot read {path}: {exc.strerror}") from None
    version = client_from(args).post(f"/cells/{args.cell}/versions",
                                     files={"file": (path.name, data, "text/x-python")})
    if args.json:
        emit_json(version)
    else:  # the name alone on stdout, for V=$(encore submit ...)
        print(version["ref"])
        print(f"(version {version['number']} of {version['cell']}, id {version['id']}, sha256 {version['sha256']})",
              file=sys.stderr)


def cmd_versions(args) -> None:
    versions = client_from(args).get(f"/cells/{args.cell}/versions")
    emit_json(versions) if args.json else table(versions, ["ref", "id", "number", "sha256", "size", "created_at"])


def cmd_dev_run(args) -> None:
    client = client_from(args)
    run = client.post(f"/versions/{args.version}/runs", json={"seeds": args.seeds})
    if args.wait:
        run = wait_for_run(client, run["id"], args.poll)
    _print_run(run, args.json)


JOB_STAGES = {"queued": 0, "leased": 1, "done": 2, "failed": 2}


def wait_for_job(client: ApiClient, job: dict, doing: str, poll: float = 0.5) -> dict:
    """Wait for a job the server queued for its workers (an upload), showing its stage on stderr."""
    bar = ProgressBar(2, unit="stages")
    notes = {"queued": "(queued for a worker)", "leased": f"({doing} in a worker)", "done": "(done)",
             "failed": "(failed)"}

    def progress(current: dict) -> None:
        bar.update(JOB_STAGES[current["state"]], notes[current["state"]])

    try:
        return client.wait_for_job(job, poll=poll, progress=progress)
    finally:
        bar.close()


def wait_for_run(client: ApiClient, run_id: int, poll: float) -> dict:
    run = client.get(f"/runs/{run_id}")
    bar = ProgressBar(run["total"])
    while True:
        note = f"({run['successes']} successes)" if run["successes"] is not None else ""
        bar.update(run["finished"], note)
        if run["state"] == "done":
            bar.close()
            return run
        time.sleep(poll)
        run = client.get(f"/runs/{run_id}")


def _print_run(run: dict, as_json: bool) -> None:
    if as_json:
        emit_json(run)
        return
    successes = "" if run["successes"] is None else f", {run['successes']} successes"
    sealed = ", outcomes sealed until the band completes" if run["episodes"] is None else ""
    print(f"run {run['id']}: {run['kind']} run of {run['version_ref']}, {run['state']}, "
          f"{run['finished']}/{run['total']} finished{successes}{sealed}")
    if run["episodes"]:
        shown = any(e["success"] is not None for e in run["episodes"])
        table(run["episodes"], ["seed", "state"] + (["success"] if shown else []) + ["exit_reason", "steps", "wall_time"])


def cmd_freeze(args) -> None:
    version = client_from(args).post(f"/versions/{args.version}/freeze")
    if args.json:
        emit_json(version)
    else:
        print(f"cell {version['cell']} frozen at {version['ref']} (id {version['id']}), sha256 {version['sha256']}")


def cmd_seal(args) -> None:
    client = client_from(args)
    run = client.post(f"/cells/{args.cell}/seal")
    if args.wait:
        run = wait_for_run(client, run["id"], args.poll)
    _print_run(run, args.json)


TRIALS_USAGE = ("encore trials CELL | encore trials confirm CELL N | "
                "encore trials judge CELL N --success|--failure [--note TEXT]")


def cmd_trials(args) -> None:
    """A human-judged cell's sealed band (GET /cells/{cell}/trials), confirming a trial's scene (POST
    .../trials/{n}/confirm) and a judge's verdict (POST .../trials/{n}/judgment)."""
    words = args.words
    if len(words) == 1 and words[0] not in ("confirm", "judge"):
        if args.verdict is not None or args.note is not None:
            raise CliError("--success, --failure and --note go with: encore trials judge CELL N")
        band = client_from(args).get(f"/cells/{words[0]}/trials")
    elif len(words) == 3 and words[0] in ("confirm", "judge"):
        action, cell, number = words[0], words[1], _trial_number(words[2])
        if action == "confirm":
            if args.verdict is not None or args.note is not None:
                raise CliError("--success, --failure and --note go with judge, not confirm")
            band = client_from(args).post(f"/cells/{cell}/trials/{number}/confirm")
        else:
            if args.verdict is None:
                raise CliError("a verdict is needed: --success or --failure")
            band = client_from(args).post(f"/cells/{cell}/trials/{number}/judgment",
                                          json={"success": args.verdict, "note": args.note})
        if not args.json:
            print(f"trial {number} of {cell} " + ("confirmed: its episode is queued for the rig" if action == "confirm"
                                                   else f"judged: {'success' if args.verdict else 'failure'}"))
    else:
        raise CliError(f"usage: {TRIALS_USAGE}")
    _print_band(band, args.json)


def _trial_number(word: str) -> int:
    try:
        return int(word)
    except ValueError:
        raise CliError(f"a trial's number is an integer, not {word!r}") from None


def _print_band(band: dict, as_json: bool) -> None:
    if as_json:
        emit_json(band)
        return
    released = "released" if band["released"] else "sealed until every trial is judged"
    print(f"cell {band['cell']}: sealed run {band['run']}, {band['judged']} of {band['size']} judged, {released}")
    if band["under_way"] is not None:
        print(f"trial {band['under_way']} is under way: it runs on the rig, then a judge marks it "
              f"(encore trials judge {band['cell']} {band['under_way']} --success|--failure)")
    elif band["next"] is not None:
        print(f"next: arrange the scene of trial {band['next']}, then: encore trials confirm {band['cell']} {band['next']}")
    rows = [{**t, "initial_state": f"{len(t['initial_state']['frames'])} frames, {len(t['initial_state']['arms'])} arms"
             if t.get("initial_state") else None} for t in band["trials"]]
    table(rows, ["number", "state", "episode_state", "initial_state"] + (["success", "note"] if band["released"] else []))


def cmd_leaderboard(args) -> None:
    client = client_from(args)
    if args.csv:
        print(client.send("GET", "/leaderboard.csv").text, end="")
        return
    board = client.get("/leaderboard")
    if args.json:
        emit_json(board)
        return
    released = [c for c in board["cells"] if c["sealed_state"] == "released"]
    print(f"{len(released)} of {len(board['cells'])} cells released")
    if released:
        table(released, ["cell", "successes", "episodes", "success_rate", "versions", "dev_episodes"])
    if board["table"]:
        print()
        table(board["table"], ["suite", "axis", "arm", "cells", "macro_success", "successes", "episodes"])
    if board["paired"]:
        print()
        table(board["paired"], ["arm", "versus", "cells", "wins", "losses", "ties", "episodes"])


def _limits(pairs: list[str]) -> dict[str, int]:
    limits = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if not value.isdigit():
            raise CliError(f"--limit takes NAME=NUMBER, not {pair!r}")
        limits[name] = int(value)
    return limits


def cmd_develop(args) -> None:
    client = client_from(args)
    agent = client.post(f"/cells/{args.cell}/agent-sessions", json={"model": args.model, "limits": _limits(args.limit)})
    if args.wait:
        agent = wait_for_session(client, agent["id"], args.poll)
    _print_session(agent, args.json)


def wait_for_session(client: ApiClient, session_id: int, poll: float) -> dict:
    last = None
    while True:
        agent = client.get(f"/agent-sessions/{session_id}")
        line = (f"session {agent['id']} {agent['state']}: {agent['turns']} turns, {agent['tool_calls']} tool calls, "
                f"{agent['versions_submitted']} versions, {agent['dev_episodes']} episodes, "
                f"{agent['output_tokens']} output tokens")
        if line != last:
            print(line, file=sys.stderr)
            last = line
        if agent["state"] not in ("queued", "running"):
            return agent
        time.sleep(poll)


def _print_session(agent: dict, as_json: bool) -> None:
    if as_json:
        emit_json({k: v for k, v in agent.items() if k != "transcript"})
        return
    print(f"agent session {agent['id']} on {agent['cell']} ({agent['model']}): {agent['state']}"
          f" ({agent['stop_reason'] or '-'}), frozen version {agent['frozen_version'] or '-'}, "
          f"{agent['input_tokens']} input / {agent['output_tokens']} output tokens, cost {agent['cost_usd']}")
    if agent.get("error"):
        print(agent["error"], file=sys.stderr)


def cmd_sessions(args) -> None:
    sessions = client_from(args).get("/agent-sessions", params={"cell": args.cell} if args.cell else None)
    emit_json(sessions) if args.json else table(
        sessions, ["id", "cell", "model", "state", "stop_reason", "turns", "versions_submitted", "dev_episodes",
                   "output_tokens", "cost_usd"])


def development_settings(args) -> dict:
    """--dev-episodes, --dev-versions, --dev-feedback as the body of PATCH /cells/{cell}/development."""
    settings = {"episodes": args.dev_episodes, "versions": args.dev_versions,
                "feedback": None if args.dev_feedback is None else args.dev_feedback == "on"}
    return {k: v for k, v in settings.items() if v is not None}


def cmd_development(args) -> None:
    client = client_from(args)
    settings = development_settings(args)
    cell = client.patch(f"/cells/{args.cell}/development", json=settings) if settings else client.get(f"/cells/{args.cell}")
    d = cell["development"]
    if args.json:
        emit_json(d)
        return
    print(f"{cell['id']}: {d['episodes']['left']} of {d['episodes']['budget']} development episodes left, "
          f"{d['versions']['left']} of {d['versions']['budget']} versions left, {d['queued']} waiting "
          f"(at most {d['queue_cap']}), success feedback {'on' if d['feedback'] else 'off'}")


def cmd_campaign(args) -> None:
    """Develop many cells with fresh agents (a bounded number at once), seal what froze, print the board."""
    client = client_from(args)
    arms, axes = set(args.arms.split(",")), set(args.axes.split(","))
    suite_of = {t["id"]: t["suite"] for t in client.get("/tasks")}
    tasks = set(args.tasks.split(",")) if args.tasks else None
    cells = [c["id"] for c in client.get("/cells") if suite_of[c["task"]] == args.suite
             and (tasks is None or c["task"] in tasks) and c["arm"] in arms and c["axis"] in axes
             and c["frozen_version"] is None]
    if not cells:
        raise CliError("no unfrozen cells match")
    pending, active, done = list(cells), {}, []
    print(f"developing {len(cells)} cells, {args.concurrency} at a time", file=sys.stderr)
    while pending or active:
        while pending and len(active) < args.concurrency:
            cell = pending.pop(0)
            if settings := development_settings(args):  # this campaign's development budget, per cell
                client.patch(f"/cells/{cell}/development", json=settings)
            active[client.post(f"/cells/{cell}/agent-sessions", json={"model": args.model,
                                                                    "limits": _limits(args.limit)})["id"]] = cell
        time.sleep(args.poll)
        for session_id in list(active):
            agent = client.get(f"/agent-sessions/{session_id}")
            if agent["state"] not in ("queued", "running"):
                print(f"  {active.pop(session_id)}: {agent['state']} ({agent['stop_reason']})", file=sys.stderr)
                done.append(agent)
    if args.seal:
        frozen = [a["cell"] for a in done if a["frozen_version"]]
        runs = [client.post(f"/cells/{cell}/seal")["id"] for cell in frozen]
        print(f"sealing {len(runs)} frozen cells", file=sys.stderr)
        for run_id in runs:
            wait_for_run(client, run_id, args.poll)
    args.csv = False
    cmd_leaderboard(args)


def cmd_mcp(args) -> None:
    from server.agents.mcp_server import build

    url = args.url or os.environ.get("ENCORE_URL", DEFAULT_URL)
    if args.transport == "stdio":
        key = args.key or os.environ.get("ENCORE_KEY")
        if not key:
            raise CliError("give the agent key: --key or ENCORE_KEY")
        build(url, key=key, cell=args.cell).run("stdio")
    else:
        public = f"http://{args.host}:{args.port}"
        build(url, cell=args.cell, http=True, public_url=public).run(
            "streamable-http", host=args.host, port=args.port)


def cmd_show(args) -> None:
    client = client_from(args)
    if args.what == "run":
        _print_run(client.get(f"/runs/{args.id}"), args.json)
    elif args.what == "episode":
        if args.seed is None:
            raise CliError("show episode needs RUN and SEED")
        episode = client.get(f"/runs/{args.id}/episodes/{args.seed}")
        emit_json(episode) if args.json else _print_episode(episode)
    elif args.what == "session":
        agent = client.get(f"/agent-sessions/{args.id}")
        emit_json(agent) if args.json else _print_session(agent, False)
    else:
        version = client.get(f"/versions/{args.id}")
        emit_json(version) if args.json else print(version["source"], end="")


def _print_episode(e: dict) -> None:
    success = "" if e["success"] is None else f"success={e['success']}, "
    print(f"episode seed {e['seed']} of run {e['run']}: {e['state']}, {success}"
          f"exit={e['exit_reason']}, steps={e['steps']}, wall={e['wall_time']}s")
    print(f"calls: {json.dumps((e['calls'] or {}).get('by_call', {}))}")
    for entry in e["trace"] or []:
        outcome = entry.get("error") or entry.get("ended") or json.dumps(entry.get("result"))[:100]
        print(f"  {entry['i']:>3} t={entry['t_sim']:.3f}s {entry['call']}({json.dumps(entry['args'])[:60]}) -> {outcome}")
    if e["output"]:
        print("output:\n" + e["output"])
    if e["error"]:
        print("error:\n" + e["error"])


# --- the parser -----------------------------------------------------------------------------------
def development_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dev-episodes", type=int, metavar="N",
                   help="development episodes per cell in all (0: the verification loop removed)")
    p.add_argument("--dev-versions", type=int, metavar="N", help="program versions per cell in all")
    p.add_argument("--dev-feedback", choices=["on", "off"],
                   help="whether agents see development success (an ablation; off by default)")


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="machine-readable output")
    common.add_argument("--url", help=f"server URL (ENCORE_URL; default {DEFAULT_URL})")
    common.add_argument("--key", help="API key (ENCORE_KEY)")
    local = argparse.ArgumentParser(add_help=False)
    local.add_argument("--data-dir", type=Path, help="data directory (ENCORE_DATA_DIR; default ./.encore)")
    local.add_argument("--database-url", help="SQLAlchemy URL (ENCORE_DATABASE_URL; default SQLite in the data dir)")

    parser = argparse.ArgumentParser(prog="encore", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = commands.add_parser("serve", parents=[local], help="run the server and local workers")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--workers", type=int, help="worker loops (default: the number of cores)")
    p.add_argument("--executor", choices=["local", "ray"], help="where workers run (ENCORE_EXECUTOR; default local)")
    p.add_argument("--ray-address", help="a Ray cluster to run workers on (default: start a local Ray)")
    p.set_defaults(func=cmd_serve)
    p = commands.add_parser("worker", parents=[local], help="run one worker process against the database")
    p.add_argument("--name")
    p.add_argument("--cpu", type=int, help="pin the worker and its programs to this CPU")
    p.add_argument("--env", choices=["main", "libero"],
                   help="the worker environment to run in (libero: .venv-libero, LIBERO-PRO on robosuite 1.4)")
    p.add_argument("--supervisor", type=int, metavar="PID",
                   help="stop when this process is gone (encore serve passes its own pid)")
    p.set_defaults(func=cmd_worker)
    commands.add_parser("migrate", parents=[local], help="upgrade the database to the latest schema").set_defaults(func=cmd_migrate)
    p = commands.add_parser("doctor", help="which jail layers and simulators this machine offers")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_doctor)

    demos = commands.add_parser("demos", help="demonstrations").add_subparsers(dest="demos_command", required=True)
    p = demos.add_parser("record", help="record scripted demonstrations of a built-in task (HDF5, robomimic layout)")
    p.add_argument("task", help="a built-in task id, e.g. mw.pick-place")
    p.add_argument("-n", type=int, default=3, help="how many demonstrations")
    p.add_argument("-o", "--output", required=True, help="the HDF5 file to write")
    p.add_argument("--first-seed", type=int, default=1000, help="demonstrations use seeds from here on")
    p.add_argument("--image-size", type=int, default=128)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_demos_record)
    p = demos.add_parser("add", parents=[common], help="upload a demonstration file for a task (admin)")
    p.add_argument("file")
    p.add_argument("--task", required=True)
    p.set_defaults(func=cmd_demos_add)

    packs = commands.add_parser("packs", help="packs of evidence").add_subparsers(dest="packs_command", required=True)
    p = packs.add_parser("build", help="distill demonstration files locally and print each pack's hash")
    p.add_argument("files", nargs="+")
    p.add_argument("--task", required=True)
    p.add_argument("--variant", choices=["full", "images", "raw"], default="full")
    p.add_argument("--out", help="write each pack's archive into this directory")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_packs_build)
    p = packs.add_parser("list", parents=[common], help="a cell's packs")
    p.add_argument("cell")
    p.set_defaults(func=cmd_packs_list)
    p = packs.add_parser("download", parents=[common], help="download a cell's packs as one archive")
    p.add_argument("cell")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--wait", action="store_true", help="while the cell's packs are being built, wait for them")
    p.set_defaults(func=cmd_packs_download)

    keys = commands.add_parser("keys", help="API keys").add_subparsers(dest="keys_command", required=True)
    p = keys.add_parser("create", parents=[common, local], help="create a key")
    p.add_argument("--role", required=True, choices=["admin", "agent", "judge"])
    p.add_argument("--cell", action="append", default=[],
                   help="a cell an agent (or a judge) key may see (repeatable)")
    p.add_argument("--name", default="")
    p.add_argument("--offline", action="store_true", help="write to the database directly (for the first admin key)")
    p.set_defaults(func=cmd_keys_create)
    keys.add_parser("list", parents=[common], help="list keys").set_defaults(func=cmd_keys_list)

    commands.add_parser("tasks", parents=[common], help="list tasks").set_defaults(func=cmd_tasks)
    commands.add_parser("cells", parents=[common], help="list the cells this key sees").set_defaults(func=cmd_cells)
    p = commands.add_parser("brief", parents=[common], help="print a cell's brief")
    p.add_argument("cell")
    p.set_defaults(func=cmd_brief)
    p = commands.add_parser("submit", parents=[common], help="submit a program version")
    p.add_argument("file")
    p.add_argument("--cell", required=True)
    p.set_defaults(func=cmd_submit)
    p = commands.add_parser("versions", parents=[common], help="list a cell's program versions")
    p.add_argument("cell")
    p.set_defaults(func=cmd_versions)
    p = commands.add_parser("dev-run", parents=[common], help="run a version on development seeds")
    p.add_argument("version", help="CELL@NUMBER, as submit prints it (or the version's id)")
    p.add_argument("--seeds", help="e.g. 51-55,60 (default: the whole development band)")
    p.add_argument("--wait", action="store_true", help="wait for the run, with a progress bar")
    p.add_argument("--poll", type=float, default=0.5, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_dev_run)
    p = commands.add_parser("freeze", parents=[common], help="freeze a version: the one its cell is judged by")
    p.add_argument("version", help="CELL@NUMBER (or the version's id)")
    p.set_defaults(func=cmd_freeze)
    p = commands.add_parser("seal", parents=[common], help="run a frozen cell's sealed evaluation (admin)")
    p.add_argument("cell")
    p.add_argument("--wait", action="store_true", help="wait until the band completes and is released")
    p.add_argument("--poll", type=float, default=1.0, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_seal)
    p = commands.add_parser("trials", parents=[common], usage=TRIALS_USAGE,
                            help="a human-judged cell's sealed band: list, confirm a scene, judge (operator, judge)")
    p.add_argument("words", nargs="+", metavar="[confirm|judge] CELL [N]",
                   help="CELL: list its trials; confirm CELL N: trial N's scene is arranged; judge CELL N: mark it")
    verdict = p.add_mutually_exclusive_group()
    verdict.add_argument("--success", dest="verdict", action="store_const", const=True, help="the trial succeeded")
    verdict.add_argument("--failure", dest="verdict", action="store_const", const=False, help="the trial failed")
    p.add_argument("--note", help="the judge's note (at most 2000 characters)")
    p.set_defaults(func=cmd_trials, verdict=None)
    p = commands.add_parser("leaderboard", parents=[common], help="released sealed results")
    p.add_argument("--csv", action="store_true", help="per-cell rows as CSV")
    p.set_defaults(func=cmd_leaderboard)
    p = commands.add_parser("develop", parents=[common], help="a fresh agent develops a cell (admin)")
    p.add_argument("cell")
    p.add_argument("--model", required=True, help="an Anthropic model name")
    p.add_argument("--limit", action="append", default=[], metavar="NAME=N",
                   help="max_turns, max_output_tokens, max_wall_seconds, max_versions, max_dev_episodes")
    p.add_argument("--wait", action="store_true")
    p.add_argument("--poll", type=float, default=2.0, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_develop)
    p = commands.add_parser("sessions", parents=[common], help="agent sessions")
    p.add_argument("--cell")
    p.set_defaults(func=cmd_sessions)
    p = commands.add_parser("campaign", parents=[common], help="develop many cells, seal them, print the leaderboard")
    p.add_argument("--suite", required=True, help="metaworld or robosuite")
    p.add_argument("--tasks", help="comma-separated task ids (default: every task of the suite)")
    p.add_argument("--axes", default="stock", help="comma-separated: stock,pos,task")
    p.add_argument("--arms", default="k0,k1,k3", help="comma-separated arms")
    p.add_argument("--model", required=True)
    p.add_argument("--concurrency", type=int, default=2)
    p.add_argument("--limit", action="append", default=[], metavar="NAME=N")
    p.add_argument("--no-seal", dest="seal", action="store_false")
    development_flags(p)
    p.add_argument("--poll", type=float, default=2.0, help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_campaign)
    p = commands.add_parser("development", parents=[common],
                            help="a cell's development budget and feedback: show them, or set them (admin)")
    p.add_argument("cell")
    development_flags(p)
    p.set_defaults(func=cmd_development)
    p = commands.add_parser("mcp", help="serve the cell's development tools over MCP (for any coding agent)")
    p.add_argument("--url", help=f"the Encore server (ENCORE_URL; default {DEFAULT_URL})")
    p.add_argument("--key", help="the agent key, for stdio (ENCORE_KEY)")
    p.add_argument("--cell", help="the cell, if the key has several")
    p.add_argument("--transport", choices=["stdio", "streamable-http"], default="stdio")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765)
    p.set_defaults(func=cmd_mcp)
    p = commands.add_parser("show", parents=[common], help="show a run, an episode, a version or an agent session")
    p.add_argument("what", choices=["run", "episode", "version", "session"])
    p.add_argument("id", help="the run's or session's id; a version's CELL@NUMBER or id")
    p.add_argument("seed", type=int, nargs="?")
    p.set_defaults(func=cmd_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CliError, ApiFailure) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
