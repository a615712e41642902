"""The native stepping loop: ``stepper.c`` compiled once per machine and loaded into the process.

The C source is compiled with the system C compiler (``$CC``, else ``gcc`` or ``cc``) on first use
into ``$XDG_CACHE_HOME/sliding-mode-neuro-fmi`` (default ``~/.cache/...``), keyed by a hash of the
source and the compiler; :func:`native_stepper` gives the loaded function or why there is none.
The ctypes structures here are the plan the master hands the loop (one per component and group).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

from cosim.caches import cache_dir as _cache_dir

_LOG = logging.getLogger(__name__)


STEPPER_SOURCE = Path(__file__).with_name("stepper.c")
#: FMI 3.0 instances behind the loop's FMI 2.0 signatures (:mod:`cosim.master.fmi3`), in the same library
ADAPTER_SOURCE = Path(__file__).with_name("fmi3_adapter.c")
_STEPPER_FLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-std=c99", "-ffp-contract=off", "-fno-fast-math")


class _DiscretePlan(ctypes.Structure):
    """The Integer or the Boolean variables of one component of the native loop (``cosim_discrete``)."""
    _fields_ = [("set", ctypes.c_void_p), ("get", ctypes.c_void_p), ("in_vr", ctypes.c_void_p),
                ("in_val", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("in_map", ctypes.c_void_p),
                ("n_in", ctypes.c_size_t), ("pairs", ctypes.c_void_p), ("map_start", ctypes.c_void_p),
                ("strict", ctypes.c_void_p), ("out_vr", ctypes.c_void_p), ("out_val", ctypes.c_void_p),
                ("out_dst", ctypes.c_void_p), ("n_out", ctypes.c_size_t), ("boolean", ctypes.c_int64)]


class _TextPlan(ctypes.Structure):
    """The String variables of one component of the native loop (``cosim_text``)."""
    _fields_ = [("set", ctypes.c_void_p), ("get", ctypes.c_void_p), ("in_vr", ctypes.c_void_p),
                ("in_val", ctypes.c_void_p), ("in_src", ctypes.c_void_p), ("n_in", ctypes.c_size_t),
                ("out_vr", ctypes.c_void_p), ("out_val", ctypes.c_void_p), ("out_dst", ctypes.c_void_p),
                ("n_out", ctypes.c_size_t), ("strings", ctypes.c_void_p)]


class _Strings(ctypes.Structure):
    """The native loop's table of a run's String values (``cosim_strings``: malloc'ed copies)."""
    _fields_ = [("items", ctypes.POINTER(ctypes.c_char_p)), ("n", ctypes.c_int64), ("cap", ctypes.c_int64)]


class _Plan(ctypes.Structure):
    """One component of the native loop's plan (``cosim_component`` in cosim/master/stepper.c)."""
    _fields_ = [("handle", ctypes.c_void_p), ("set_real", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
                ("get_real", ctypes.c_void_p), ("in_vr", ctypes.c_void_p), ("in_val", ctypes.c_void_p),
                ("in_src", ctypes.c_void_p), ("n_in", ctypes.c_size_t), ("scaled", ctypes.c_void_p),
                ("scale", ctypes.c_void_p), ("n_scaled", ctypes.c_size_t), ("out_vr", ctypes.c_void_p),
                ("out_val", ctypes.c_void_p), ("n_out", ctypes.c_size_t), ("discrete", ctypes.c_int64),
                ("groups", _DiscretePlan * 2), ("texts", ctypes.c_int64), ("text", _TextPlan)]


class _Failure(ctypes.Structure):
    """Where the native loop stopped (``cosim_failure``): plan index, call (an index of :data:`_CALLS`),
    status; for a value a strict map does not hold, the discrete group, the input and the value."""
    _fields_ = [("component", ctypes.c_int64), ("call", ctypes.c_int64), ("status", ctypes.c_int64),
                ("group", ctypes.c_int64), ("input", ctypes.c_int64), ("value", ctypes.c_double)]


_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal", "fmi2SetInteger", "fmi2GetInteger", "fmi2SetBoolean",
          "fmi2GetBoolean", "map", "fmi2SetString", "fmi2GetString", "copying the values of fmi2GetString")
_NATIVE: list = []                      # [(the loaded function or None, why not)] once tried in this process


def _compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set (split as a shell would), else gcc or cc; None if not found."""
    cc = shlex.split(os.environ.get("CC", ""))
    if cc:
        found = shutil.which(cc[0])
        return [found, *cc[1:]] if found else None
    found = shutil.which("gcc") or shutil.which("cc")
    return [found] if found else None


def _compile_stepper(cc: list[str], folder: Path) -> Path:
    """``stepper-HASH.so`` in ``folder``, compiled from :data:`STEPPER_SOURCE` and :data:`ADAPTER_SOURCE`
    by the command ``cc`` unless it is there.

    HASH covers the source, the flags, the machine and the compiler (the command, and the
    resolved executable's path, size and time).
    The library is compiled into a temporary file and renamed into place, so processes
    compiling at once each rename a whole library. RuntimeError if the compiler fails.
    """
    source = STEPPER_SOURCE.read_bytes() + b"\0" + ADAPTER_SOURCE.read_bytes()
    real = os.path.realpath(cc[0])
    st = os.stat(real)
    key = hashlib.sha256(b"\0".join([source, " ".join([*cc, *_STEPPER_FLAGS]).encode(), real.encode(),
                                     f"{st.st_size}:{st.st_mtime_ns}:{os.uname().machine}".encode()])
                         ).hexdigest()[:16]
    target = folder / f"stepper-{key}.so"
    if target.is_file():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".stepper-", suffix=".so", dir=folder)
    os.close(fd)
    try:
        done = subprocess.run([*cc, *_STEPPER_FLAGS, "-o", tmp, str(STEPPER_SOURCE), str(ADAPTER_SOURCE)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"compiling {STEPPER_SOURCE.name} with {shlex.join(cc)} failed: "
                               f"{done.stderr.strip() or f'exit status {done.returncode}'}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _load_stepper():
    """The native loop's C function, compiled if need be; raises OSError or RuntimeError with the reason."""
    cc = _compiler()
    if cc is None:
        wanted = f"$CC = {os.environ['CC']!r} is not found" if shlex.split(os.environ.get("CC", "")) else \
            "no C compiler (gcc or cc) on PATH"
        raise RuntimeError(wanted)
    try:
        path = _compile_stepper(cc, _cache_dir())
    except OSError:                                     # no writable cache: a folder for this process
        folder = Path(tempfile.mkdtemp(prefix="cosim_stepper_"))
        atexit.register(shutil.rmtree, str(folder), True)
        path = _compile_stepper(cc, folder)
    library = ctypes.CDLL(str(path))
    fn = library.cosim_run_rows                         # CDLL: the GIL is released while it runs
    fn.strings_add, fn.strings_free = library.cosim_strings_add, library.cosim_strings_free
    fn.library = library                                # also the FMI 3.0 adapter's functions
    fn.strings_add.argtypes, fn.strings_add.restype = [ctypes.POINTER(_Strings), ctypes.c_char_p], ctypes.c_int64
    fn.strings_free.argtypes, fn.strings_free.restype = [ctypes.POINTER(_Strings)], None
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    fn.argtypes = [ptr, i64, ctypes.c_int, ptr, ctypes.c_double, ctypes.c_double, ctypes.POINTER(i64), i64, i64,
                   i64, i64, ptr, i64, ptr, ptr, i64, ptr, ptr, i64, ptr, ctypes.POINTER(_Failure)]
    fn.restype = i64
    return fn


def native_stepper():
    """The native loop's C function ``cosim_run_rows`` and None, or None and why it is not available.

    Compiled and loaded once per process (see the module docstring).
    """
    if not _NATIVE:
        try:
            _NATIVE.append((_load_stepper(), None))
        except (OSError, RuntimeError, AttributeError) as exc:
            _NATIVE.append((None, str(exc)))
            _LOG.debug("the native stepping loop is not available, stepping in Python: %s", exc)
    return _NATIVE[0]
