"""Compiled trial programs kept on disk and found without tracing (the warm start of a run).

JAX's persistent compilation cache (:func:`jaxmtt.experiments.executor.enable_compilation_cache`)
skips XLA's compile, but its key is a hash of the lowered program: every run still traces and
lowers the trial program first, about 2 s for the base policy and more for the planners, which is
most of a warm rerun. This cache keys the *compiled executable* by what determines the program
instead, so a rerun loads it in a fraction of a second without tracing:

* the scenario's shape (:func:`jaxmtt.numbers.split`: structure and sizes, never its numbers),
  the policy name, the batch size, the shapes and dtypes of the program's inputs;
* the source of every module of the installed ``jaxmtt`` package that can shape a program (any
  edit of that code makes new keys; the command line, reports and plots are left out), the
  versions of ``jax`` and ``jaxlib``, the backend and its devices, ``XLA_FLAGS`` and the JAX
  settings that change what a program computes (x64, PRNG implementation, matmul precision),
  and the compiler options.

The small program that computes a trial's ground truth is kept the same way (keyed by the truth
and map settings), except a replayed truth, whose file is read while tracing. Only built-in
policies are cached: a custom policy's code lives outside the package, so its edits could not
invalidate an entry (custom policies still use JAX's persistent cache). The files
live in ``jaxmtt-programs/`` inside the XLA cache directory (``JAXMTT_CACHE_DIR``; ``off``
disables both caches); at most :data:`MAX_ENTRIES` are kept, the least recently used go first.
A file that cannot be read back (damaged, or from an incompatible build) is deleted and the
program compiled again. Only a program that XLA compiled in this process is written: one that
JAX's cache supplied cannot be serialised again completely on CPU (its kernels are missing when
the copy runs), so it is stored the next time it is compiled. Programs with custom calls other than
LAPACK's and XLA's own ``TopK`` (host callbacks, say) are not kept.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

#: Most program files kept (the least recently used are deleted beyond it).
MAX_ENTRIES = 64

_SUFFIX = ".program"
#: Custom calls that XLA's CPU runtime itself implements (safe in a process that lowered nothing).
_BUILT_IN_CALLS = frozenset({"TopK"})
_DIRNAME = "jaxmtt-programs"
#: JAX settings folded into the key: they change what a traced program computes.
_JAX_SETTINGS = (
    "jax_enable_x64",
    "jax_default_prng_impl",
    "jax_default_matmul_precision",
    "jax_threefry_partitionable",
)


def _program_sources(root: Path) -> list[Path]:
    """The package's modules that can shape a trial program (not the CLI, reports or plots).

    Left out: ``__main__.py``, the command line (every module of ``cli/``), the plots
    (``plots/``) and the experiment bookkeeping (``experiments/`` other than ``executor.py``).
    """
    out = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        if rel == "__main__.py" or rel.startswith(("cli/", "plots/")):
            continue
        if rel.startswith("experiments/") and rel != "experiments/executor.py":
            continue
        out.append(path)
    return out


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """SHA-256 (hex) of the sources of every module that can shape a trial program.

    Every module of the package except the command line (``__main__.py``, ``cli/``), the
    experiment bookkeeping (``experiments/`` other than ``executor.py``) and the plots
    (:func:`_program_sources`).
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in _program_sources(root):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _environment() -> tuple:
    import jax
    import jaxlib

    devices = jax.local_devices()
    settings = tuple((name, str(getattr(jax.config, name, None))) for name in _JAX_SETTINGS)
    return (
        jax.__version__,
        jaxlib.__version__,
        jax.default_backend(),
        tuple(d.device_kind for d in devices),
        os.environ.get("XLA_FLAGS", ""),
        settings,
    )


def program_key(*parts: Any) -> str:
    """The cache key (hex) of a program described by ``parts`` (reprs must be deterministic)."""
    h = hashlib.sha256()
    for part in (source_fingerprint(), _environment(), *parts):
        h.update(repr(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:40]


def directory() -> Path | None:
    """Where program files live, or None when the compilation cache is off."""
    import jax

    xla = jax.config.jax_compilation_cache_dir
    if not xla:
        return None
    return Path(xla) / _DIRNAME


def load(key: str):
    """The compiled program stored under ``key``, or None (absent, unreadable or incompatible)."""
    where = directory()
    if where is None:
        return None
    path = where / (key + _SUFFIX)
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    try:
        from jax.experimental.serialize_executable import deserialize_and_load

        _prepare_custom_calls()
        compiled = deserialize_and_load(*pickle.loads(blob))
    except Exception:  # damaged or from another build: deleted, the program compiled again
        with contextlib.suppress(OSError):
            path.unlink()
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used
    return compiled


@functools.lru_cache(maxsize=1)
def _prepare_custom_calls() -> None:
    """Make the LAPACK kernels that a stored program may call ready in this process.

    jaxlib sets LAPACK's function table up when it first *lowers* a linear-algebra operation; a
    program loaded without lowering anything would call through an empty table (and crash).
    jaxlib's own initialiser does it at once; if it has moved, lowering a 2 x 2 Cholesky (not
    compiling it) does the same through the public API, in about 0.5 s.
    """
    import jax
    import jax.numpy as jnp

    if jax.default_backend() != "cpu":
        return
    try:
        from jax._src.lax.linalg import initialize_lapack

        initialize_lapack()
    except Exception:  # a JAX without it: the public route
        jax.jit(jnp.linalg.cholesky).lower(jnp.eye(2, dtype=jnp.float32))


def _custom_calls(compiled) -> set[str]:
    import re

    return set(re.findall(r'custom_call_target="([^"]+)"', compiled.as_text() or ""))


def store(key: str, compiled) -> None:
    """Write ``compiled`` under ``key`` (atomically); a cache that cannot be written is skipped."""
    where = directory()
    if where is None:
        return
    if not all(t.startswith("lapack_") or t in _BUILT_IN_CALLS for t in _custom_calls(compiled)):
        return  # host callbacks or kernels a loading process might lack: not kept
    try:
        from jax.experimental.serialize_executable import serialize

        blob = pickle.dumps(serialize(compiled), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # a backend or program that cannot be serialised: nothing to keep
        return
    with contextlib.suppress(OSError):
        where.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=where, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, where / (key + _SUFFIX))
        _evict(where)


def _evict(where: Path) -> None:
    files = sorted(where.glob("*" + _SUFFIX), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in files[MAX_ENTRIES:]:
        with contextlib.suppress(OSError):
            old.unlink()
