"""`encore doctor`: what this machine offers a worker: jail layers, headless rendering, versions."""

from __future__ import annotations

import os

from sandbox.jail import sealed_verdict
from sandbox.launcher import ZygoteClient
from core.config import Settings


def diagnose(settings: Settings) -> dict:
    zygote = ZygoteClient().start()  # the same probe a worker's zygote makes
    try:
        profile, layers = zygote.profile, zygote.layers
    finally:
        zygote.close()
    analysis = ZygoteClient(role="analysis").start()
    try:
        analysis_readable = analysis.readable
    finally:
        analysis.close()
    rendering, versions = _simulators()
    verdict = sealed_verdict(profile, settings.jail_minimum, settings.jail_allow_weaker)
    return {
        "uid": os.geteuid(),
        "layers": layers,
        "profile": profile,
        "minimum": settings.jail_minimum,
        "missing": list(verdict.missing),
        "allow_weaker": settings.jail_allow_weaker,
        "verdict": verdict.state,  # met | weaker allowed | refused
        "verdict_text": verdict.sentence(),
        "readable": {
            "programs": "nothing: no file may be opened, and (with mountns) the root is empty",
            "analysis": analysis_readable + ["the cell's packs (the working directory)"],
            "hidden": "with mountns nothing else exists in the child's root, not even for stat; "
                      "without it, any path can still be stat'ed",
        },
        "rendering": rendering,
        "versions": versions,
    }


def _simulators() -> tuple[str, dict]:
    from worker.backends import make_backend

    try:
        backend = make_backend("metaworld", "pick-place-v3", 1, horizon=10, cameras=["corner"], scene={})
    except Exception as exc:  # report, do not crash the diagnosis
        return f"Meta-World unavailable: {exc}", {}
    try:
        frame = backend.capture("corner")
        rendering = f"ok ({os.environ.get('MUJOCO_GL')}, {frame['rgb'].shape[1]}x{frame['rgb'].shape[0]} RGB-D)"
    except Exception as exc:
        rendering = f"failed: {exc}"
    finally:
        versions = backend.versions()
        backend.close()
    return rendering, versions
