"""Resource limits a program's process applies to itself before any program byte runs."""

from __future__ import annotations

import resource

MIB = 1 << 20
DEFAULTS = {
    "cpu_seconds": 120,
    "address_space_mib": 2048,  # numpy needs ~192 MiB; threads are pinned to one in the environment
    "open_files": 64,
}


def apply(requested: dict) -> None:
    values = {**DEFAULTS, **requested}
    _set(resource.RLIMIT_CORE, 0)
    _set(resource.RLIMIT_FSIZE, 0)
    _set(resource.RLIMIT_CPU, int(values["cpu_seconds"]), hard_margin=2)  # SIGXCPU first, SIGKILL after
    _set(resource.RLIMIT_AS, int(values["address_space_mib"]) * MIB)
    _set(resource.RLIMIT_NOFILE, int(values["open_files"]))


def _set(which: int, value: int, hard_margin: int = 0) -> None:
    _soft, hard = resource.getrlimit(which)
    ceiling = value + hard_margin
    if hard != resource.RLIM_INFINITY:
        value, ceiling = min(value, hard), min(ceiling, hard)
    resource.setrlimit(which, (value, ceiling))
