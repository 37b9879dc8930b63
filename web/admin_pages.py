"""Admin pages: the workers and the queue (who runs what, leases, infrastructure failures), and the
jail profile of this deployment."""

from __future__ import annotations

import threading
from datetime import datetime, timezone

from fastapi import APIRouter, Request

from sandbox.jail import sealed_verdict
from server.packs import service as packs
from server.runs import monitoring
from server.runs.visibility import released
from web.access import page, signed_in
from web.html import Safe, ago, badge, definition, esc, link, page as html_page, section, table, when

router = APIRouter(include_in_schema=False)
VERDICT_KINDS = {"met": "good", "weaker allowed": "running", "refused": "bad"}


@router.get("/workers")
@page
def workers_page(request: Request):
    with signed_in(request, admin=True) as (session, principal):
        settings = request.app.state.settings
        now = datetime.now(timezone.utc)
        rows = []
        for worker, episode, run in monitoring.workers(session):
            stale = (now - worker.heartbeat_at).total_seconds() > max(settings.lease_seconds, 30)
            doing = Safe('<span class="muted">idle</span>')
            if episode is not None and run is not None:
                doing = Safe(f'{link(f"/runs/{run.id}", f"run {run.id}")} seed {esc(episode.seed)} '
                             f'({esc(run.kind)}{esc(_attempt(episode, run))})')
            elif run is not None:  # an episode of a sealed band: which one is not told
                doing = Safe(f'{link(f"/runs/{run.id}", f"run {run.id}")} (sealed band)')
            rows.append([worker.id, worker.host, worker.pid, when(worker.started_at),
                         Safe(f'{esc(ago(worker.heartbeat_at, now))} {badge("stale", "bad") if stale else ""}'),
                         doing, " + ".join((worker.info or {}).get("jail") or []) or "-"])
        body = section("Workers", table(["worker", "host", "pid", "started", "heartbeat", "running", "jail"], rows),
                       note="As each worker last reported itself; a heartbeat older than a lease is stale.")

        counts = monitoring.queue_counts(session)
        queue_rows = []
        for kind, by_state in sorted(counts.items()):
            if kind == "sealed":
                queue_rows.append([kind, "-", "-", by_state.get("finished", 0), "-"])
                continue
            finished = by_state.get("done", 0) + by_state.get("failed", 0)
            queue_rows.append([kind, by_state.get("queued", 0), by_state.get("leased", 0), finished,
                               by_state.get("failed", 0)])
        body += section("Queue", table(["runs", "queued", "leased", "finished", "failed (infrastructure)"], queue_rows,
                                       cls="compact"),
                        note="Episodes by state. Sealed bands count finished episodes only; their failures are "
                             "released with each band.")

        lease_rows = [[link(f"/runs/{x.run.id}", f"run {x.run.id}"), x.run.kind, link(f"/cells/{x.run.cell_id}", x.run.cell_id),
                       x.episode.seed, x.episode.lease_owner, _attempt(x.episode, x.run).removeprefix(", attempt ") or "-",
                       Safe(f"{when(x.episode.lease_expires_at)} ({esc(ago(x.episode.lease_expires_at, now))})")]
                      for x in monitoring.leased(session)]
        lease_rows += [[link(f"/runs/{run_id}", f"run {run_id}"), "sealed", "-", f"{n} episode(s)", "-", "-", "-"]
                       for run_id, n in monitoring.sealed_leases(session).items()]
        body += section("Leased episodes", table(["run", "kind", "cell", "seed", "owner", "attempt", "lease expires"],
                                                 lease_rows),
                        note="Of a sealed band only how many are leased: which seeds, and when, is released with it.")

        body += _builtin_packs_section(session)

        failure_rows = []
        for x in monitoring.with_infrastructure_errors(session):
            last = x.episode.infra_errors[-1]
            failure_rows.append([
                link(f"/runs/{x.run.id}/episodes/{x.episode.seed}", f"run {x.run.id} seed {x.episode.seed}"),
                x.run.kind, x.episode.state, len(x.episode.infra_errors), last.get("at", ""),
                Safe(f'<details><summary>{esc(str(last.get("error", ""))[:120])}</summary>'
                     f'<pre class="small">{esc(last.get("error", ""))}</pre></details>')])
        body += section("Infrastructure failures",
                        table(["episode", "kind", "state", "failures", "last at", "last error"], failure_rows),
                        note="The worker, not the program, failed: the episode was retried, or failed after "
                             f"{settings.max_attempts} attempts. A sealed band's failures, even how many, are "
                             "released with the band.")
        return html_page("Workers and the queue", body, principal, active="/workers")


def _builtin_packs_section(session) -> Safe:
    progress = packs.builtin_progress(session)
    if not progress.jobs:
        return Safe("")
    rows = []
    for job in progress.jobs:
        state = {"leased": f"recording on {job.lease_owner}", "queued": f"waiting for a {job.requires} worker"}
        error = Safe(f'<details><summary>{esc((job.error or "")[:120])}</summary><pre class="small">'
                     f'{esc(job.error or "")}</pre></details>') if job.error else "-"
        rows.append([link(f"/tasks/{job.task_id}", job.task_id), job.id, state.get(job.state, job.state),
                     job.attempt, when(job.started_at) if job.started_at else "-",
                     when(job.finished_at) if job.finished_at else "-", error])
    return section("Built-in packs", table(["task", "job", "state", "attempt", "started", "finished", "error"], rows),
                   note=progress.line() + ". A fresh deployment records each built-in task's scripted "
                        "demonstrations and distils them (record jobs); its k1/k3 cells' development waits for them.")


def _attempt(episode, run) -> str:
    """', attempt N', except within a sealed band before release (a retry would tell of a failure)."""
    return f", attempt {episode.attempt}" if released(run) else ""


_jail_lock = threading.Lock()
_jail_report: dict | None = None


def jail_report() -> dict:
    """What a worker's zygote reports on this machine (probed once: it takes about a second)."""
    global _jail_report
    with _jail_lock:
        if _jail_report is None:
            from sandbox.launcher import ZygoteClient

            zygote = ZygoteClient().start()
            try:
                _jail_report = {"profile": list(zygote.profile), "layers": list(zygote.layers),
                                "probed_at": datetime.now(timezone.utc)}
            finally:
                zygote.close()
        return _jail_report


@router.get("/jail")
@page
def jail_page(request: Request):
    with signed_in(request, admin=True) as (session, principal):
        settings = request.app.state.settings
        report = jail_report()
        minimum = list(settings.jail_minimum)
        verdict = sealed_verdict(report["profile"], minimum, settings.jail_allow_weaker)
        body = definition([
            ("profile", " + ".join(report["profile"])),
            ("sealed minimum", ", ".join(minimum) + " (ENCORE_JAIL_MINIMUM)"),
            ("weaker allowed", "yes" if settings.jail_allow_weaker else "no (ENCORE_JAIL_ALLOW_WEAKER)"),
            ("verdict", badge(verdict.sentence(), VERDICT_KINDS[verdict.state])),
            ("probed", when(report["probed_at"])),
        ])
        rows = [[layer.get("name"), badge("yes", "good") if layer.get("available") else badge("no", "bad"),
                 "required" if layer.get("name") in minimum else "", layer.get("detail", "")]
                for layer in report["layers"]]
        body += section("Layers", table(["layer", "available", "sealed minimum", "detail"], rows),
                        note="Applied in a freshly forked child before any program byte runs, in this order.")
        worker_rows = [[w.id, " + ".join((w.info or {}).get("jail") or []) or "-",
                        sealed_verdict((w.info or {}).get("jail") or [], minimum, settings.jail_allow_weaker).sentence()]
                       for w, _, _ in monitoring.workers(session)]
        body += section("What each worker reported", table(["worker", "profile", "sealed evaluation"], worker_rows))
        return html_page("Jail profile", body, principal, active="/jail")
