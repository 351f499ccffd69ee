"""CasADi functions compiled to machine code once, and cached on disk.

The fast planner evaluates a handful of small functions (the arm's inverse dynamics and the ball's
kinematics, with their Jacobians) at about 160 points per iteration. CasADi's virtual machine does
that in a few milliseconds; the same function generated as C and compiled with the machine's
``gcc`` does it in tens of microseconds.

**What it costs.** The first use of a function on a machine writes its C source (a few hundred
kB), compiles it with ``gcc -O2`` (a few seconds on a 2-core machine; measured by
``throwopt bench plan`` as ``compile_s``) and keeps the shared library in the cache directory,
keyed by the SHA-256 of the generated source and the flags: a changed model or formulation gets a
new entry, an unchanged one is loaded in milliseconds. Nothing is compiled per plan.

**For this CPU.** :func:`compile_function` builds with ``-march=native`` (the instructions of the
machine it runs on: FMA and AVX2 on an x86-64 server; the planner's point function runs about
1.5x faster than the generic build). Such a library must never be loaded on another CPU, so its
key also holds :func:`cpu_identity` (a digest of ``/proc/cpuinfo``'s model and instruction-set
lines): a cache directory shared between machines (a network home, a copied container) holds one
library per CPU. Where that identity cannot be read (no ``/proc/cpuinfo``), or the compiler
rejects ``-march=native``, the function is built generically. The results agree with the generic
build to rounding (fused multiply-adds round once where the generic code rounds twice).

**Where.** ``$THROWOPT_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/throwopt`` or
``~/.cache/throwopt``, subdirectory ``codegen/``. Processes racing to compile the same function
write to a private temporary name and rename atomically, so a half-written library is never
loaded.

**Without a compiler** (no ``gcc`` on the path, or it fails) the function is used in CasADi's
virtual machine, with a warning: correct, only slower.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "BufferedFunction",
    "CompiledFunction",
    "cache_dir",
    "compile_function",
    "compile_library",
    "cpu_identity",
    "load_library",
]

NATIVE_FLAG = "-march=native"
_CPU_KEYS = ("model name", "flags", "features", "cpu implementer", "cpu part", "isa", "vendor_id")
_IDENTITY: list[str | None] = []
_ACCEPTS_NATIVE: dict[str, bool] = {}


def cache_dir() -> Path:
    """The directory compiled functions are kept in (see the module's documentation)."""
    explicit = os.environ.get("THROWOPT_CACHE_DIR")
    if explicit:
        return Path(explicit) / "codegen"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "throwopt" / "codegen"


def cpu_identity(cpuinfo: Path = Path("/proc/cpuinfo")) -> str | None:
    """A digest of the CPU's model and instruction-set lines in ``cpuinfo`` (every distinct
    ``model name``, ``flags``/``Features``, ``CPU implementer``/``CPU part``, ``isa``,
    ``vendor_id`` line), or ``None`` when it cannot be read or holds none of them. Read once per
    process for the default path."""
    default = cpuinfo == Path("/proc/cpuinfo")
    if default and _IDENTITY:
        return _IDENTITY[0]
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        text = ""
    lines = set()
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip().lower() in _CPU_KEYS:
            lines.add(f"{key.strip().lower()}:{' '.join(value.split())}")
    identity = hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest() if lines else None
    if default:
        _IDENTITY.append(identity)
    return identity


@dataclass(frozen=True, slots=True)
class CompiledFunction:
    """A function ready to call, and how it came to be.

    Attributes:
        function: The callable CasADi function (compiled external, or the original).
        compiled: Whether it runs as machine code.
        library: The shared library's path when compiled.
        compile_s: Seconds spent compiling in this process (0 when loaded from the cache).
    """

    function: ca.Function
    compiled: bool
    library: Path | None
    compile_s: float


def compile_library(
    name: str,
    source: bytes,
    *,
    directory: Path | None = None,
    compiler: str = "gcc",
    flags: tuple[str, ...] = ("-O2", "-fPIC", "-shared"),
    libraries: tuple[str, ...] = (),
    timeout_s: float = 600.0,
    fallback: str = "it runs uncompiled",
    native: bool = False,
) -> tuple[Path | None, float]:
    """C ``source`` as a shared library in the cache: ``(path, seconds spent compiling)``.

        The library is keyed by the SHA-256 of the source and the flags; an unchanged one is reused
        (0 s). With ``native``, it is built with ``-march=native`` and keyed by :func:`cpu_identity`
        too; without an identity, or when that build fails, generically (a failed native build leaves
    a ``.failed`` mark beside where its library would be, and is not tried again). Without the compiler, or
        when it fails, ``(None, 0.0)`` with a warning that ends in ``fallback`` (what the caller does
        instead). Processes racing to compile the same source write to a private name and rename
        atomically.
    """
    directory = directory or cache_dir()
    identity = cpu_identity() if native and shutil.which(compiler) is not None else None
    if identity is not None:
        native_source = source + f"\n/* cpu {identity} */\n".encode()
        native_flags = (*flags, NATIVE_FLAG)
        native_library = _library_path(directory, name, native_source, native_flags)
        # a native build that failed once on this machine is not tried again by each process
        failed = native_library.with_suffix(".failed")
        built = native_library.exists()
        if built or (not failed.exists() and _accepts_native(compiler)):
            library, compile_s = _compile(
                name,
                native_source,
                directory=directory,
                compiler=compiler,
                flags=native_flags,
                libraries=libraries,
                timeout_s=timeout_s,
                fallback="it is built generically",
            )
            if library is not None:
                return library, compile_s
            try:
                failed.touch()
            except OSError:
                pass  # a read-only cache: the next process tries again
    return _compile(
        name,
        source,
        directory=directory,
        compiler=compiler,
        flags=flags,
        libraries=libraries,
        timeout_s=timeout_s,
        fallback=fallback,
    )


def load_library(
    name: str,
    source: bytes,
    *,
    fallback: str = "it runs uncompiled",
    **options: Any,
) -> tuple[ctypes.CDLL | None, Path | None, float]:
    """:func:`compile_library` (``options`` as its), then the library loaded with ``ctypes``:
    ``(library, its path, seconds spent compiling)``; the library and path are ``None``, with a
    warning that ends in ``fallback``, when it cannot be built or loaded."""
    path, compile_s = compile_library(name, source, fallback=fallback, **options)
    if path is None:
        return None, None, compile_s
    try:
        return ctypes.CDLL(str(path)), path, compile_s
    except OSError as exc:
        logger.warning("loading %s failed (%s): %s", path, exc, fallback)
        return None, None, compile_s


def _library_path(directory: Path, name: str, source: bytes, flags: tuple[str, ...]) -> Path:
    digest = hashlib.sha256(source + " ".join(flags).encode()).hexdigest()[:16]
    return directory / f"{name}_{digest}.so"


def _accepts_native(compiler: str) -> bool:
    """Whether ``compiler`` takes ``-march=native`` (asked once per process and compiler: a
    compiler that rejects it would otherwise fail one full compile per library and process)."""
    if compiler not in _ACCEPTS_NATIVE:
        try:
            subprocess.run(
                [compiler, NATIVE_FLAG, "-E", "-x", "c", os.devnull, "-o", os.devnull],
                check=True,
                capture_output=True,
                timeout=60.0,
            )
            _ACCEPTS_NATIVE[compiler] = True
        except (OSError, subprocess.SubprocessError) as exc:
            logger.info("%s does not take %s (%s): generic builds", compiler, NATIVE_FLAG, exc)
            _ACCEPTS_NATIVE[compiler] = False
    return _ACCEPTS_NATIVE[compiler]


def _compile(
    name: str,
    source: bytes,
    *,
    directory: Path,
    compiler: str,
    flags: tuple[str, ...],
    libraries: tuple[str, ...],
    timeout_s: float,
    fallback: str,
) -> tuple[Path | None, float]:
    library = _library_path(directory, name, source, flags)
    digest = library.stem.rsplit("_", 1)[1]
    if library.exists():
        return library, 0.0
    if shutil.which(compiler) is None:
        logger.warning("no %s on the path: %s", compiler, fallback)
        return None, 0.0
    directory.mkdir(parents=True, exist_ok=True)
    partial = directory / f".{name}_{digest}.{os.getpid()}.so"
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="throwopt-cc-") as tmp:
        path = Path(tmp) / f"{name}.c"
        path.write_bytes(source)
        try:
            subprocess.run(
                [compiler, *flags, str(path), "-o", str(partial), *libraries],
                check=True,
                capture_output=True,
                timeout=timeout_s,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            detail = getattr(exc, "stderr", b"") or b""
            logger.warning(
                "compiling %s failed (%s%s): %s",
                name,
                exc,
                (": " + detail.decode(errors="replace")[-500:]) if detail else "",
                fallback,
            )
            partial.unlink(missing_ok=True)
            return None, 0.0
    os.replace(partial, library)
    compile_s = time.perf_counter() - started
    logger.info("compiled %s in %.2f s: %s", name, compile_s, library)
    return library, compile_s


def compile_function(
    function: ca.Function,
    *,
    directory: Path | None = None,
    compiler: str = "gcc",
    flags: tuple[str, ...] = ("-O2", "-fPIC", "-shared"),
    native: bool = True,
) -> CompiledFunction:
    """Compile ``function`` to a shared library (or reuse the cached one) and load it; with
    ``native``, for this CPU (:func:`compile_library`).

    Falls back to ``function`` itself, with a warning, when no compiler is available.
    """
    name = function.name()
    with tempfile.TemporaryDirectory(prefix="throwopt-cg-") as tmp:
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        generator.generate(tmp + os.sep)
        text = (Path(tmp) / f"{name}.c").read_bytes()
    library, compile_s = compile_library(
        name,
        text,
        directory=directory,
        compiler=compiler,
        flags=flags,
        fallback=f"{name} runs in CasADi's virtual machine",
        native=native,
    )
    if library is None:
        return CompiledFunction(function, False, None, 0.0)
    return CompiledFunction(_load(name, library), True, library, compile_s)


def _load(name: str, library: Path) -> ca.Function:
    return ca.external(name, str(library))


class BufferedFunction:
    """A CasADi function called through its zero-copy buffer API on numpy arrays (the plain
    call converts every argument to a ``DM`` and back, which costs more than the evaluation)."""

    def __init__(self, function: ca.Function):
        self.function = function
        self._buf, self._eval = function.buffer()
        self._args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self._res = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        self._dense: list[tuple[tuple[int, int], np.ndarray | None, np.ndarray | None]] = []
        for i, res in enumerate(self._res):
            self._buf.set_res(i, memoryview(res))  # type: ignore[call-arg, arg-type]
            sp = function.sparsity_out(i)
            if sp.is_dense():
                self._dense.append((sp.shape, None, None))
            else:
                rows, cols = sp.get_triplet()
                self._dense.append((sp.shape, np.asarray(rows), np.asarray(cols)))
        for i, arg in enumerate(self._args):
            self._buf.set_arg(i, memoryview(arg))  # type: ignore[call-arg, arg-type]

    def raw(self, *args: np.ndarray) -> list[np.ndarray]:
        """Like :meth:`__call__`, but each result as a copy of its flat column-major data
        (``res.reshape(cols, rows)`` is its transpose), without reordering it."""
        for target, value in zip(self._args, args, strict=True):
            target[:] = np.ravel(value)
        self._eval()
        return [res.copy() for res in self._res]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        """Arguments as dense arrays in the function's shapes' *transposes* (row-major of the
        column-major data); results as dense ``(rows, cols)`` arrays."""
        for target, value in zip(self._args, args, strict=True):
            target[:] = np.ravel(value)
        self._eval()
        out = []
        for res, (shape, rows, cols) in zip(self._res, self._dense, strict=True):
            if rows is None:
                out.append(res.reshape(shape[1], shape[0]).T.copy())  # column-major data
            else:
                full = np.zeros(shape)
                full[rows, cols] = res
                out.append(full)
        return out
