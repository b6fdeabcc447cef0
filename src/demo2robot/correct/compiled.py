"""numba's correction kernels compiled ahead of time: an extension module, built once, that a
process imports in a few milliseconds without importing numba.

Importing numba and loading :mod:`demo2robot.correct.kernels` from numba's cache takes
0.6-1.2 s in every new process on 2 cores, longer than the whole correction of a 10 000-stamp
demonstration with them. The same functions, compiled by numba's ahead-of-time compiler
(``numba.pycc``) from the same source, are an extension module that imports as fast as any:
:func:`load` builds it on first use (5-15 s, with the C compiler and Python headers
setuptools finds) into a cache beside the package (numba's ``NUMBA_CACHE_DIR`` where set, or
``~/.cache/demo2robot`` where the package's folder is read-only), under a name that changes with
the kernels' source, this file, numba, numpy and Python, and imports it from there afterwards
(a module left by an earlier version may be deleted).

The module is built for the processor family (``x86-64``, say), not for the CPU that builds it,
so that a cache on a shared file system serves every machine of a cluster; it computes the
same sums as numba's just-in-time kernels (no fast-math: the same operations in the same order).
Each exported kernel lets go of the interpreter lock while it runs, as numba's ``nogil``
dispatchers do (numba's ahead-of-time wrappers keep it), so that the solver runs them on its
threads.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

log = logging.getLogger(__name__)

_HERE = Path(__file__).resolve().parent
#: the module's name starts so (the rest is the key of :func:`_key`)
PREFIX = "_compiled_kernels_"

# the exported signatures: C-contiguous float64 arrays, intp indices, the solver's call sites
_F1, _F2, _F3, _I1 = "f8[::1]", "f8[:, ::1]", "f8[:, :, ::1]", "intp[::1]"
SIGNATURES = {
    "accumulate": (
        f"f8({_F3}, {_F2}, {_F3}, {_F2}, {_I1}, {_F3}, {_F2}, {_F3}, {_I1}, {_F3}, {_F2}, "
        f"{_F3}, {_I1}, {_I1}, {_F3}, i8, {_F2}, {_F2}, {_F2}, {_F3}, {_F3}, i8, i8)"
    ),
    "retract": f"void({_F3}, {_F2}, {_F2}, {_F3}, {_F2})",
    "unary_errors": f"void({_F3}, {_F2}, {_I1}, {_F3}, {_F2}, {_F2})",
    "band_reverse": f"void({_F2})",
    "band_cholesky": f"i8({_F2}, f8, f8)",
    "band_forward": f"i8({_F2}, {_F2}, {_F2}, f8)",
    "band_backward": f"void({_F2}, {_F1})",
}


def _key() -> str:
    """What the module is built from: the kernels' source and that of the constants they
    import, this file, the versions of numba, numpy and Python, and the platform."""
    digest = hashlib.sha256()
    # arrays.py: the kernels' constants (COST, GRADIENT, NORMAL) are compiled into them
    for source in (_HERE / "kernels.py", _HERE / "arrays.py", Path(__file__)):
        digest.update(source.read_bytes())
    import numpy

    versions = (
        importlib.metadata.version("numba"),
        numpy.__version__,
        sys.version,
        platform.system(),
        platform.machine(),
    )
    digest.update(repr(versions).encode())
    return digest.hexdigest()[:20]


def cache_dirs() -> list[Path]:
    """Where the module is looked for, in order; it is built into the first writable one."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [Path(os.environ["NUMBA_CACHE_DIR"]) / "demo2robot"]
    folders = [_HERE / "__pycache__"]
    try:
        user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    except RuntimeError:  # no home folder to be found
        return folders
    return [*folders, user / "demo2robot"]


def _file_name(key: str) -> str:
    return PREFIX + key + importlib.machinery.EXTENSION_SUFFIXES[0]


def _import(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


def _exports() -> dict[str, Callable[..., Any]]:
    """The kernels as the module exports them: Python functions, compiled by ``numba.pycc``,
    that call the kernels and let go of the interpreter lock while they run, as numba's
    ``nogil`` dispatchers do (the arguments are unboxed before, the result boxed after; the
    kernels raise nothing and touch no Python object)."""
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    from demo2robot.correct import kernels

    state = ir.IntType(8).as_pointer()

    def release_typer(typingctx):
        def codegen(context, builder, signature, args):
            save = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(state, []), "PyEval_SaveThread"
            )
            return builder.call(save, [])

        return types.voidptr(), codegen

    def reacquire_typer(typingctx, saved):
        def codegen(context, builder, signature, args):
            restore = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [state]), "PyEval_RestoreThread"
            )
            builder.call(restore, [args[0]])
            return context.get_dummy_value()

        return types.void(saved), codegen

    release: Any = intrinsic(release_typer)
    reacquire: Any = intrinsic(reacquire_typer)

    accumulate_ = kernels.accumulate
    retract_, reverse_, errors_ = kernels.retract, kernels.band_reverse, kernels.unary_errors
    cholesky_, forward_, backward_ = (
        kernels.band_cholesky,
        kernels.band_forward,
        kernels.band_backward,
    )

    def accumulate(
        XR, Xt, GR, Gt, uv, uR, ut, uL, bv, bR, bt, bL, gf, gs, gL, mode, g, gg, band, B, C, lo, hi
    ):
        saved = release()
        cost = accumulate_(
            XR,
            Xt,
            GR,
            Gt,
            uv,
            uR,
            ut,
            uL,
            bv,
            bR,
            bt,
            bL,
            gf,
            gs,
            gL,
            mode,
            g,
            gg,
            band,
            B,
            C,
            lo,
            hi,
        )
        reacquire(saved)
        return cost

    def retract(R, t, delta, R_out, t_out):
        saved = release()
        retract_(R, t, delta, R_out, t_out)
        reacquire(saved)

    def unary_errors(XR, Xt, u_vertex, u_R, u_t, out):
        saved = release()
        errors_(XR, Xt, u_vertex, u_R, u_t, out)
        reacquire(saved)

    def band_reverse(band):
        saved = release()
        reverse_(band)
        reacquire(saved)

    def band_cholesky(band, lam, floor):
        saved = release()
        info = cholesky_(band, lam, floor)
        reacquire(saved)
        return info

    def band_forward(L, b, out, tolerance):
        saved = release()
        rows = forward_(L, b, out, tolerance)
        reacquire(saved)
        return rows

    def band_backward(L, y):
        saved = release()
        backward_(L, y)
        reacquire(saved)

    exported: dict[str, Callable[..., Any]] = {
        "accumulate": accumulate,
        "retract": retract,
        "unary_errors": unary_errors,
        "band_reverse": band_reverse,
        "band_cholesky": band_cholesky,
        "band_forward": band_forward,
        "band_backward": band_backward,
    }
    return exported


def _build(key: str, folder: Path) -> Path:
    """Compile the kernels into ``folder`` (through a temporary folder beside it, renamed into
    place: processes building at once each finish with a whole module)."""
    with warnings.catch_warnings():
        # numba has marked pycc "pending deprecation" while it develops a replacement; where a
        # release drops it, this import fails and numba's just-in-time kernels serve (load)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        from numba.pycc import CC

    name = PREFIX + key
    work = Path(tempfile.mkdtemp(prefix=".build-", dir=folder))
    try:
        cc = CC(name)
        cc.output_dir = str(work)
        cc.verbose = False
        cc.target_cpu = "generic"  # the processor family: see the module's docstring
        for function, python in _exports().items():
            cc.export(function, SIGNATURES[function])(python)
        cc.compile()
        built = work / _file_name(key)
        target = folder / built.name
        os.replace(built, target)
        return target
    finally:
        shutil.rmtree(work, ignore_errors=True)


_loaded: dict[str, ModuleType | None] = {}


def load(build: bool = True) -> ModuleType | None:
    """The compiled kernels, imported from the cache, or built into it first (with ``build``);
    None where they are not there and cannot be built (no C compiler, say: said once as a
    warning). Once per process."""
    if "module" in _loaded:
        return _loaded["module"]
    key = _key()
    for cached in cache_dirs():
        path = cached / _file_name(key)
        if path.exists():
            try:
                _loaded["module"] = _import(path)
                return _loaded["module"]
            except ImportError as exc:
                log.warning("ignoring the compiled correction kernels %s: %s", path, exc)
    if not build:
        return None
    module = None
    writable = [f for f in cache_dirs() if _writable(f)]
    if not writable:
        log.warning(
            "the correction kernels could not be compiled ahead of time: none of %s is writable",
            ", ".join(map(str, cache_dirs())),
        )
    else:
        t0 = time.perf_counter()
        log.info("compiling the correction kernels into %s, once (5-15 s) ...", writable[0])
        try:
            module = _import(_build(key, writable[0]))
            log.info("compiled the correction kernels in %.1f s", time.perf_counter() - t0)
        except Exception as exc:  # a missing compiler or headers surface as many kinds
            log.warning("the correction kernels could not be compiled ahead of time: %s", exc)
    _loaded["module"] = module
    return module


def built(kernels: ModuleType) -> bool:
    """Whether ``kernels`` is the module :func:`load` builds."""
    return kernels.__name__.startswith(PREFIX)
