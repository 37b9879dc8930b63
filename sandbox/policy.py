"""What a program may import. The zygote imports all of it before forking, because once the jail is
on a program cannot open files: an import is then only a lookup in `sys.modules`."""

from __future__ import annotations

import importlib

ALLOWED_IMPORTS = frozenset({
    "__future__", "abc", "bisect", "cmath", "collections", "collections.abc", "copy", "dataclasses", "decimal", "enum",
    "fractions", "functools", "heapq", "itertools", "json", "math", "numbers", "operator", "random", "re",
    "statistics", "string", "threading", "time", "typing",
    "numpy", "numpy.fft", "numpy.linalg", "numpy.polynomial", "numpy.random",
    "scipy", "scipy.ndimage", "scipy.spatial", "scipy.spatial.transform",
    "cv2",
})

# Numerical libraries compute on one thread: a program, like the worker serving it, owns one CPU (a
# thread pool would run on the others). Set in the environment before they are imported.
ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")}

# Imported too, so that the runtime and ordinary library calls never need a file once jailed.
RUNTIME_MODULES = ("encodings.ascii", "encodings.latin_1", "encodings.utf_8", "encodings.idna", "inspect",
                   "linecache", "traceback", "importlib", "sandbox.child")

OPTIONAL = frozenset({"scipy", "scipy.ndimage", "scipy.spatial", "scipy.spatial.transform", "cv2",
                      "matplotlib", "matplotlib.pyplot"})
# Analysis code (an agent studying its pack) may also plot; policy programs may not import these.
ANALYSIS_MODULES = ("matplotlib", "matplotlib.pyplot", "io", "sandbox.analysis")


def preload(analysis: bool = False) -> list[str]:
    """Import every allowed module that is installed (and, for an analysis zygote, the plotting ones);
    returns the ones that are. A program zygote stays lean: forking it costs less."""
    loaded = []
    for name in sorted(ALLOWED_IMPORTS) + list(RUNTIME_MODULES) + list(ANALYSIS_MODULES if analysis else ()):
        try:
            importlib.import_module(name)
        except ImportError:
            if name not in OPTIONAL:
                raise
            continue
        loaded.append(name)
    if analysis and "matplotlib.pyplot" in loaded:
        _draw_once()
    return loaded


def _draw_once() -> None:
    """Plot and save a figure, so that what matplotlib imports only when it first draws (Pillow's
    plugins, font handling) is imported before the jail, where those packages cannot be read."""
    import io

    pyplot = importlib.import_module("matplotlib.pyplot")  # preloaded: this only looks it up
    figure = pyplot.figure()
    pyplot.plot([0, 1], [0, 1])
    pyplot.title("warm-up")
    figure.savefig(io.BytesIO(), format="png", dpi=20)
    pyplot.close("all")


def package_dirs(modules: list[str]) -> list[str]:
    """The directories holding the loaded top-level packages (what Landlock may let a program read)."""
    import os
    import sys

    dirs = set()
    for name in {m.split(".")[0] for m in modules}:
        module = sys.modules.get(name)
        origin = getattr(module, "__file__", None)
        if origin and os.path.basename(origin) == "__init__.py":
            package = os.path.dirname(origin)
            dirs.add(package)
            libs = f"{package}.libs"  # wheels vendor their shared libraries next to the package
            if os.path.isdir(libs):
                dirs.add(libs)
    return sorted(dirs)
