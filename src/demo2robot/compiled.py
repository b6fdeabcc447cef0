"""numba's kernels compiled ahead of time: extension modules, built once, that a process imports
in a few milliseconds without importing numba.

Importing numba and loading a module's kernels from numba's cache takes 0.6-1.2 s in every new
process on 2 cores, longer than the whole correction of a 10 000-stamp demonstration, or the
grasp search, with them. The same functions, compiled by numba's ahead-of-time compiler
(``numba.pycc``) from the same source, are an extension module that imports as fast as any.
A :class:`KernelSet` names the numba module and the functions (with their signatures) to
export: :data:`CORRECTION` (:mod:`demo2robot.correct.kernels`) and :data:`GRASP`
(:mod:`demo2robot.grasp.kernels`). :func:`load` builds a set's module on first use (10-20 s,
with the C compiler and Python headers setuptools finds) into a cache beside the package
(numba's ``NUMBA_CACHE_DIR`` where set, or ``~/.cache/demo2robot`` where the package's folder
is read-only), under a name that changes with the set's source, this file, numba, numpy and
Python, and imports it from there afterwards (a module left by an earlier version may be
deleted). Processes that need a module at once, as a cluster's first units do, build it once:
the others wait on a lock file beside it, then import it.

A module is built for the processor family (``x86-64``, say), not for the CPU that builds it,
so that a cache on a shared file system serves every machine of a cluster; it computes the
same sums as numba's just-in-time kernels (no fast-math: the same operations in the same order).
Each exported kernel lets go of the interpreter lock while it runs, as numba's ``nogil``
dispatchers do (numba's ahead-of-time wrappers keep it), so that callers run them on threads.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import inspect
import logging
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

log = logging.getLogger(__name__)

#: the package's folder: the kernel sets' sources are named from here
_ROOT = Path(__file__).resolve().parent
#: a compiled module's name starts so (then the set's name and the key of :func:`_key`)
PREFIX = "_compiled_"


@dataclass(frozen=True)
class KernelSet:
    """numba kernels to compile into one extension module.

    Attributes
    ----------
    name : str
        What the kernels are for, in the module's name and in messages.
    module : str
        The numba module that defines them (``cache=True`` functions of plain arrays).
    sources : tuple of str
        The files, relative to the package, whose text the kernels are compiled from: that
        module's, and that of any module whose constants they bake in.
    signatures : mapping of str to str
        The functions to export, each with its numba signature (C-contiguous ``f8`` arrays,
        ``intp`` indices, as the callers pass them).
    """

    name: str
    module: str
    sources: tuple[str, ...]
    signatures: Mapping[str, str]


# the exported signatures: C-contiguous float64 arrays, intp indices, the callers' call sites
_F1, _F2, _F3, _I1 = "f8[::1]", "f8[:, ::1]", "f8[:, :, ::1]", "intp[::1]"

#: the correction solver's kernels (:func:`demo2robot.correct.solver.kernels_for`)
CORRECTION = KernelSet(
    "correction",
    "demo2robot.correct.kernels",
    # arrays.py: the kernels' constants (COST, GRADIENT, NORMAL) are compiled into them
    ("correct/kernels.py", "correct/arrays.py"),
    {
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
    },
)

#: grasp adaption's objective terms (:func:`demo2robot.grasp.quality.pose_kernels`)
GRASP = KernelSet(
    "grasp",
    "demo2robot.grasp.kernels",
    ("grasp/kernels.py",),
    {
        "pose_terms": (
            f"void({_F2}, {_F2}, {_I1}, {_F1}, f8, {_I1}, {_F3}, {_F2}, {_F2}, {_F2}, {_F1}, "
            f"{_F2}, i8, i8)"
        ),
    },
)


def _key(kernels: KernelSet) -> str:
    """What a set's module is built from: its sources, this file, the versions of numba, numpy
    and Python, and the platform."""
    digest = hashlib.sha256()
    for source in (*(_ROOT / name for name in kernels.sources), Path(__file__)):
        digest.update(source.read_bytes())
    import numpy

    versions = (
        importlib.metadata.version("numba"),
        numpy.__version__,
        sys.version,
        platform.system(),
        platform.machine(),
    )
    digest.update(repr((kernels.name, dict(kernels.signatures), versions)).encode())
    return digest.hexdigest()[:20]


def cache_dirs() -> list[Path]:
    """Where the modules are looked for, in order; one is built into the first writable one."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return [Path(os.environ["NUMBA_CACHE_DIR"]) / "demo2robot"]
    folders = [_ROOT / "__pycache__"]
    try:
        user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    except RuntimeError:  # no home folder to be found
        return folders
    return [*folders, user / "demo2robot"]


def _module_name(kernels: KernelSet, key: str) -> str:
    return f"{PREFIX}{kernels.name}_{key}"


def _file_name(kernels: KernelSet, key: str) -> str:
    return _module_name(kernels, key) + importlib.machinery.EXTENSION_SUFFIXES[0]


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


def _lock_intrinsics() -> tuple[Any, Any]:
    """numba intrinsics ``release() -> state`` and ``reacquire(state)``: CPython's
    ``PyEval_SaveThread`` and ``PyEval_RestoreThread``, which let go of the interpreter lock
    and take it back."""
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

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

    return intrinsic(release_typer), intrinsic(reacquire_typer)


def _exports(kernels: KernelSet) -> dict[str, Callable[..., Any]]:
    """A set's kernels as its module exports them: for each, a Python function of the same
    parameters, compiled by ``numba.pycc``, that calls the kernel and lets go of the
    interpreter lock while it runs, as numba's ``nogil`` dispatchers do (the arguments are
    unboxed before, the result boxed after; the kernels raise nothing and touch no Python
    object)."""
    release, reacquire = _lock_intrinsics()
    source = importlib.import_module(kernels.module)
    exported: dict[str, Callable[..., Any]] = {}
    for name, signature in kernels.signatures.items():
        kernel = getattr(source, name)
        params = ", ".join(inspect.signature(kernel.py_func).parameters)
        result = "" if signature.startswith("void(") else "result = "
        text = (
            f"def {name}({params}):\n"
            "    saved = release()\n"
            f"    {result}kernel({params})\n"
            "    reacquire(saved)\n"
            f"    {'return result' if result else 'return'}\n"
        )
        scope: dict[str, Any] = {"release": release, "reacquire": reacquire, "kernel": kernel}
        exec(compile(text, f"<{kernels.name} export {name}>", "exec"), scope)
        exported[name] = scope[name]
    return exported


def _build(kernels: KernelSet, key: str, folder: Path) -> Path:
    """Compile a set's kernels into ``folder`` (through a temporary folder beside it, renamed
    into place: processes building at once each finish with a whole module)."""
    with warnings.catch_warnings():
        # numba has marked pycc "pending deprecation" while it develops a replacement; where a
        # release drops it, this import fails and numba's just-in-time kernels serve (load)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        from numba.pycc import CC

    work = Path(tempfile.mkdtemp(prefix=".build-", dir=folder))
    try:
        cc = CC(_module_name(kernels, key))
        cc.output_dir = str(work)
        cc.verbose = False
        cc.target_cpu = "generic"  # the processor family: see the module's docstring
        for name, python in _exports(kernels).items():
            cc.export(name, kernels.signatures[name])(python)
        cc.compile()
        built = work / _file_name(kernels, key)
        target = folder / built.name
        os.replace(built, target)
        return target
    finally:
        shutil.rmtree(work, ignore_errors=True)


_loaded: dict[str, ModuleType | None] = {}


def load(kernels: KernelSet, build: bool = True) -> ModuleType | None:
    """A set's compiled kernels, imported from the cache, or built into it first (with
    ``build``); None where they are not there and cannot be built (no C compiler, say: said
    once as a warning). Once per process and set."""
    if kernels.name in _loaded:
        return _loaded[kernels.name]
    key = _key(kernels)
    for cached in cache_dirs():
        path = cached / _file_name(kernels, key)
        if path.exists():
            try:
                _loaded[kernels.name] = _import(path)
                return _loaded[kernels.name]
            except ImportError as exc:
                log.warning("ignoring the compiled %s kernels %s: %s", kernels.name, path, exc)
    if not build:
        return None
    module = None
    writable = [f for f in cache_dirs() if _writable(f)]
    if not writable:
        log.warning(
            "the %s kernels could not be compiled ahead of time: none of %s is writable",
            kernels.name,
            ", ".join(map(str, cache_dirs())),
        )
    else:
        folder = writable[0]
        try:
            with _locked(folder, kernels.name):
                path = folder / _file_name(kernels, key)
                if path.exists():  # built by another process while this one waited
                    module = _import(path)
                else:
                    t0 = time.perf_counter()
                    log.info(
                        "compiling the %s kernels into %s, once (10-20 s) ...", kernels.name, folder
                    )
                    module = _import(_build(kernels, key, folder))
                    log.info(
                        "compiled the %s kernels in %.1f s", kernels.name, time.perf_counter() - t0
                    )
        except Exception as exc:  # a missing compiler or headers surface as many kinds
            log.warning("the %s kernels could not be compiled ahead of time: %s", kernels.name, exc)
    _loaded[kernels.name] = module
    return module


@contextlib.contextmanager
def _locked(folder: Path, name: str) -> Iterator[None]:
    """An exclusive lock on set ``name``'s lock file in ``folder`` while inside, so that
    processes that need a set's module at once (a cluster's first units) build it once, the
    others waiting to import it. The OS lets go of the lock when its process ends, however it
    ends. Where the OS has no ``flock`` (Windows), no lock: each of those processes builds the
    module, each whole."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    with open(folder / f".{PREFIX}{name}.lock", "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("waiting for another process to compile the %s kernels into %s", name, folder)
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def built(kernels: ModuleType) -> bool:
    """Whether ``kernels`` is a module :func:`load` builds."""
    return kernels.__name__.startswith(PREFIX)
