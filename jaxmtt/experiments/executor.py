"""Where trials are computed: in this process, in local worker processes, or as Ray tasks.

The unit of work is a :class:`Chunk`: some trials of one policy. :func:`compute_chunk` turns a
chunk into finished trial arrays, in whichever process runs it; the parent process alone writes
the result files (so a worker never needs the output directory, and a cluster node needs no shared
file system). Every backend runs the very same compiled trial function on the same keys, so the
trial arrays do not depend on the backend, the number of workers or the batch size (tested).

* ``local`` with ``workers == 1``: chunks run one after the other in this process.
* ``local`` with ``workers > 1``: a pool of spawned worker processes. The first chunk of each
  policy runs before the others, so that each policy is compiled once and the other workers load
  it from JAX's persistent compilation cache (:func:`enable_compilation_cache`) instead of
  compiling it again.
* ``ray``: chunks are Ray tasks (``pip install "jaxmtt[ray]"``), on the cluster at ``address``
  or on a local Ray instance started for the run with ``workers`` CPUs. The nodes need jaxmtt
  installed; results travel back to the driver.

Batching (``batch > 1``): a chunk of ``B`` trials runs as one ``vmap``-ed call; with more than one
local JAX device the batch axis is sharded over the devices (``jax.sharding``), so ``B`` must be a
multiple of the device count. On a CPU batching does not pay for the planning policies (measured
in ``docs/design.md``, "Batching is for accelerators": ``vmap`` turns the planner's ``lax.cond``
and ``while_loop`` into computing every branch and iterating to the slowest batch member); it is
meant for accelerators.
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from jaxmtt.config import Scenario
    from jaxmtt.sim.closed_loop import TrialResult

BACKENDS = ("local", "ray")


class TimeLimitExceeded(RuntimeError):
    """A run stopped by its time limit (``jaxmtt run --max-hours``); finished trials are kept."""


@dataclass(frozen=True)
class Chunk:
    """Trials of one policy to compute together (one task).

    Attributes:
        policy: Policy name.
        trials: Trial indices.
    """

    policy: str
    trials: tuple[int, ...]


@dataclass
class ChunkResult:
    """What computing a chunk produced.

    Attributes:
        chunk: The chunk.
        arrays: One dict of named arrays per trial (``result_arrays`` layout), in chunk order.
        trial_s: Compute seconds per trial (a batch's time divided by its size).
        compile_s: Seconds spent compiling in this call (0 when the worker had it compiled).
        pid: Process that computed it.
        cache_loaded: The compiled program came from JAX's persistent compilation cache.
    """

    chunk: Chunk
    arrays: list[dict[str, np.ndarray]]
    trial_s: list[float]
    compile_s: float
    pid: int
    cache_loaded: bool = False


def result_arrays(res: TrialResult) -> dict[str, np.ndarray]:
    """A trial's arrays by their file names (:func:`jaxmtt.sim.closed_loop.result_arrays`)."""
    from jaxmtt.sim.closed_loop import result_arrays as arrays

    return arrays(res)


def estimate_trial_bytes(scenario: Scenario) -> int:
    """About how many bytes one trial's arrays take (in memory; a trial file is at most this).

    Counted from the scenario's sizes, without tracing anything: truth, agent paths and every
    agent's track table at every epoch (the largest part: ``epochs x agents x track slots x``
    about 100 bytes in float32) and, with a ``map.forest``, the trial's circles. Within a few
    percent of :func:`trial_layout` (tested).
    """
    import jax

    f = 8 if jax.config.jax_enable_x64 else 4
    sim, tr = scenario.sim, scenario.tracker
    s = sim.n_steps + 1
    n, k, e, t = scenario.n_agents, scenario.num_targets, sim.epochs, tr.max_tracks
    truth = s * k * (4 * f + 1)
    agents = s * n * 3 * f + e * n * (3 * f + 4) + e * f
    tables = e * n * t * (20 * f + 12 + tr.window)
    forest = scenario.map.forest
    circles = 0 if forest is None else forest.capacity * 3 * f  # the trial's map_circles
    return truth + agents + tables + circles


@functools.lru_cache(maxsize=32)
def trial_layout(scenario: Scenario, policy: str, seed: int) -> dict[str, tuple[tuple, str]]:
    """What a trial file of ``policy`` holds: ``{name: (shape, dtype string)}``.

    Found by ``jax.eval_shape`` of the trial program (traced, not compiled: seconds for the
    planning policies), so it follows the code whatever arrays a trial gains. Used to check
    trial files that the manifest does not record (written by an older jaxmtt, or copied in).
    """
    import jax

    from jaxmtt.sim import closed_loop
    from jaxmtt.sim.closed_loop import trial_key

    shape, numbers = scenario_numbers(scenario)
    truth = trial_truth(scenario, seed, 0)
    shapes = jax.eval_shape(trial_program(shape, policy), trial_key(seed, 0), truth, numbers)
    return {
        k: (tuple(int(d) for d in v.shape), np.dtype(v.dtype).str)
        for k, v in closed_loop.named_arrays(shapes).items()
    }


def layout_problem(
    arrays: dict[str, np.ndarray], layout: dict[str, tuple[tuple, str]]
) -> str | None:
    """Why decoded trial ``arrays`` differ from ``layout`` (:func:`trial_layout`); None if not."""
    missing = sorted(set(layout) - set(arrays))
    extra = sorted(set(arrays) - set(layout))
    if missing or extra:
        parts = ([f"lacks {', '.join(missing)}"] if missing else []) + (
            [f"has unexpected {', '.join(extra)}"] if extra else []
        )
        return "its arrays do not match a trial of this configuration: " + "; ".join(parts)
    for k, (shape, dtype) in layout.items():
        a = arrays[k]
        if tuple(a.shape) != shape or a.dtype.str != dtype:
            return (
                f"array {k} is {a.dtype.str}{list(a.shape)} where a trial of this configuration "
                f"has {dtype}{list(shape)}"
            )
    return None


@functools.lru_cache(maxsize=32)
def scenario_numbers(scenario: Scenario) -> tuple[Scenario, tuple]:
    """The scenario's shape (static) and its numbers as float32 JAX arrays (data).

    See :mod:`jaxmtt.numbers`: two scenarios that differ only in numbers have equal shapes and
    run the same compiled :func:`trial_program`.
    """
    import jax.numpy as jnp

    from jaxmtt.numbers import split

    shape, numbers = split(scenario)
    return shape, tuple(jnp.asarray(a, jnp.float32) for a in numbers)


@functools.lru_cache(maxsize=32)
def _truth_program(
    truth_cfg: Any, map_cfg: Any, n_steps: int, dt: float, replay_sha256: str | None
) -> Callable:
    """The compiled ``key -> Truth`` of a truth configuration (stored like a trial program).

    A replayed truth is the rows its configuration read (a constant of the program), whose
    SHA-256 is an argument so that two files at the same path are two programs (a
    ``TruthConfig`` compares by its path); it is only jitted, not stored.
    """
    import jax

    from jaxmtt.experiments import program_cache
    from jaxmtt.world.truth import generate_truth

    fn = jax.jit(lambda key: generate_truth(key, truth_cfg, map_cfg, n_steps, dt))
    if truth_cfg.kind == "replay":
        return fn
    stored = program_cache.program_key("truth", truth_cfg, map_cfg, n_steps, dt)
    key_aval = jax.eval_shape(lambda: jax.random.PRNGKey(0))
    return _load_or_compile(stored, lambda: fn.lower(key_aval).compile())[0]


def trial_truth(scenario: Scenario, seed: int, trial: int):
    """The ground truth of trial ``trial`` (:func:`jaxmtt.world.truth.trial_truth_key` rule).

    Computed by its own small compiled program (per truth configuration), outside the trial:
    the trial takes the truth as an argument, so the truth's settings never recompile a trial.
    """
    tc, sim = scenario.truth, scenario.sim
    if not tc.per_trial:  # the same targets in every trial: computed once per process
        import jax

        truth = _shared_truth(tc, scenario.map, sim.n_steps, sim.dt, _replay_sha(tc))
        if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(truth)):
            _shared_truth.cache_clear()  # called inside a trace: keep no tracer
        return truth
    return _truth_of(tc, scenario.map, sim.n_steps, sim.dt, seed, trial)


def _replay_sha(tc) -> str | None:
    """The replayed file's SHA-256, a cache key (a ``TruthConfig`` compares by its path)."""
    return tc.replay_data().sha256 if tc.kind == "replay" else None


def _truth_of(tc, map_cfg, n_steps: int, dt: float, seed: int, trial: int):
    from jaxmtt.world.truth import trial_truth_key

    key = trial_truth_key(seed, trial, tc.truth_seed, tc.per_trial)
    return _truth_program(tc, map_cfg, n_steps, dt, _replay_sha(tc))(key)


@functools.lru_cache(maxsize=8)
def _shared_truth(tc, map_cfg, n_steps: int, dt: float, replay_sha256: str | None):
    del replay_sha256  # in the cache key only
    return _truth_of(tc, map_cfg, n_steps, dt, 0, 0)


@functools.lru_cache(maxsize=32)
def trial_program(shape: Scenario, policy: str) -> Callable:
    """The jitted ``(key, truth, numbers) -> TrialResult`` of one policy on a scenario shape.

    ``shape`` is the static part of a scenario (:func:`scenario_numbers`), ``numbers`` its data
    part: the program is compiled once per ``(shape, policy)`` and reused for any numbers
    (cached here and, across processes, by JAX's persistent compilation cache).
    """
    import jax

    from jaxmtt.numbers import fill
    from jaxmtt.planning.policies import make_policy
    from jaxmtt.sim.closed_loop import simulate, trial_compiler_options

    def run(key, truth, numbers):
        sc = fill(shape, numbers)
        return simulate(key, sc, make_policy(policy, sc), truth=truth)

    return jax.jit(run, compiler_options=trial_compiler_options(policy))


def trial_function(scenario: Scenario, policy: str, seed: int) -> Callable:
    """``(key, trial) -> TrialResult`` of one policy: :func:`trial_truth` + :func:`trial_program`.

    Repeated calls in one process (a notebook, a test) reuse the compiled program, also for a
    scenario that differs only in numbers.
    """
    shape, numbers = scenario_numbers(scenario)
    program = trial_program(shape, policy)

    def run(key, trial):
        return program(key, trial_truth(scenario, seed, int(trial)), numbers)

    return run


def check_batch(batch: int) -> int:
    """Validate ``--batch`` against the local devices (before anything is compiled)."""
    import jax

    if batch < 1:
        raise ValueError(f"--batch must be >= 1, got {batch}")
    ndev = jax.local_device_count()
    if batch > 1 and ndev > 1 and batch % ndev:
        raise ValueError(
            f"--batch {batch}: with {ndev} local devices the batch is sharded over them, so it "
            f"must be a multiple of {ndev}"
        )
    return batch


def _aval(tree: Any) -> Any:
    """Hashable abstract shapes of a pytree of arrays (a cache key)."""
    import jax

    leaves, treedef = jax.tree.flatten(tree)
    return _Avals(treedef, tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in leaves))


@dataclass(frozen=True)
class _Avals:
    treedef: Any
    leaves: tuple

    def tree(self) -> Any:
        import jax

        return jax.tree.unflatten(self.treedef, list(self.leaves))

    def key(self) -> tuple:
        """A deterministic description (for :func:`program_cache.program_key`)."""
        return str(self.treedef), tuple((tuple(a.shape), str(a.dtype)) for a in self.leaves)


#: Compile events of :func:`_compiled` in this process (a compile counter for tests and runs):
#: ``(policy, batch, seconds, loaded_from_persistent_cache)``.
COMPILES: list[tuple[str, int, float, bool]] = []

_CACHE_HITS = [0]
_compiled_keys: set = set()


def _count_cache_hit(event: str, **_: Any) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _CACHE_HITS[0] += 1


def _listen_for_cache_hits() -> None:
    import jax.monitoring

    if not getattr(_listen_for_cache_hits, "done", False):
        jax.monitoring.register_event_listener(_count_cache_hit)
        _listen_for_cache_hits.done = True  # type: ignore[attr-defined]


def _load_or_compile(stored: str | None, compile_program: Callable[[], Any]) -> tuple[Any, bool]:
    """The program stored under ``stored`` (:mod:`program_cache`), else ``compile_program()``.

    Returns the compiled program and whether it came from a cache (this one or JAX's). Only a
    program that XLA compiled here is stored: an executable that JAX's cache deserialised does
    not serialise completely again on CPU (its kernels are missing when the copy is run).
    ``stored=None``: neither loaded nor stored.
    """
    from jaxmtt.experiments import program_cache

    if stored is not None:
        compiled = program_cache.load(stored)
        if compiled is not None:
            return compiled, True
    _listen_for_cache_hits()
    hits = _CACHE_HITS[0]
    compiled = compile_program()
    loaded = _CACHE_HITS[0] > hits
    if stored is not None and not loaded:
        program_cache.store(stored, compiled)
    return compiled, loaded


@functools.lru_cache(maxsize=32)
def _compiled(shape: Scenario, policy: str, batch: int, truth_avals: _Avals, number_avals: _Avals):
    """The compiled trial (``batch == 1``) or batch-of-trials program and its compile time."""
    import jax

    from jaxmtt.experiments import program_cache
    from jaxmtt.planning.policies import POLICY_NAMES
    from jaxmtt.sim.closed_loop import trial_compiler_options, trial_key

    options = trial_compiler_options(policy)
    stored = None
    if policy in POLICY_NAMES:  # a custom policy's code is not in the key: not stored
        stored = program_cache.program_key(
            shape, policy, batch, truth_avals.key(), number_avals.key(), options
        )

    def compile_program():
        fn = trial_program(shape, policy)
        truth_aval, numbers_aval = truth_avals.tree(), number_avals.tree()
        if batch == 1:
            return fn.lower(trial_key(0, 0), truth_aval, numbers_aval).compile()
        keys = jax.ShapeDtypeStruct((batch, *trial_key(0, 0).shape), trial_key(0, 0).dtype)
        truths = jax.tree.map(
            lambda a: jax.ShapeDtypeStruct((batch, *a.shape), a.dtype), truth_aval
        )
        devices = jax.local_devices()
        # the program's own function: a nested jit may not carry compiler options
        vmapped = jax.vmap(fn.__wrapped__, in_axes=(0, 0, None))
        if len(devices) > 1:
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            mesh = Mesh(np.array(devices), ("trials",))
            shard = NamedSharding(mesh, PartitionSpec("trials"))
            rep = NamedSharding(mesh, PartitionSpec())
            vfn = jax.jit(vmapped, in_shardings=(shard, shard, rep), out_shardings=shard)
        else:
            vfn = jax.jit(vmapped)
        return vfn.lower(keys, truths, numbers_aval).compile(options)

    t0 = time.perf_counter()
    compiled, loaded = _load_or_compile(stored, compile_program)
    dt = time.perf_counter() - t0
    _compiled_keys.add((shape, policy, batch, truth_avals, number_avals))
    COMPILES.append((policy, batch, dt, loaded))
    return compiled, dt, loaded


def compiled_in_process(scenario: Scenario, policy: str, seed: int, batch: int = 1) -> bool:
    """Whether this process holds the compiled trial program of ``policy`` for ``scenario``."""
    shape, numbers = scenario_numbers(scenario)
    truth = trial_truth(scenario, seed, 0)
    key = (shape, policy, batch, _aval(truth), _aval(numbers))
    return key in _compiled_keys


def compute_chunk(scenario: Scenario, seed: int, chunk: Chunk, batch: int = 1) -> ChunkResult:
    """Compute the trials of ``chunk`` (in this process); ``batch`` trials per compiled call.

    The last batch of a chunk is padded by repeating its last trial; the padding is discarded.
    """
    import jax
    import jax.numpy as jnp

    from jaxmtt.sim.closed_loop import trial_key

    shape, numbers = scenario_numbers(scenario)
    truths = {k: trial_truth(scenario, seed, k) for k in chunk.trials}
    avals = (_aval(truths[chunk.trials[0]]), _aval(numbers))
    misses = _compiled.cache_info().misses
    compiled, compile_s, loaded = _compiled(shape, chunk.policy, batch, *avals)
    if _compiled.cache_info().misses == misses:  # it was compiled by an earlier call
        compile_s, loaded = 0.0, False
    arrays, trial_s = [], []
    trials = list(chunk.trials)
    for start in range(0, len(trials), batch):
        group = trials[start : start + batch]
        t0 = time.perf_counter()
        if batch == 1:
            k = group[0]
            res = jax.block_until_ready(compiled(trial_key(seed, k), truths[k], numbers))
            outs = [result_arrays(res)]
        else:
            padded = group + [group[-1]] * (batch - len(group))
            keys = jnp.stack([trial_key(seed, k) for k in padded])
            truth = jax.tree.map(lambda *a: jnp.stack(a), *(truths[k] for k in padded))
            res = jax.block_until_ready(compiled(keys, truth, numbers))
            flat = result_arrays(res)
            outs = [{n: a[i] for n, a in flat.items()} for i in range(len(group))]
        dt = (time.perf_counter() - t0) / len(group)
        arrays.extend(outs)
        trial_s.extend([dt] * len(group))
    return ChunkResult(chunk, arrays, trial_s, compile_s, os.getpid(), loaded)


def enable_compilation_cache() -> str | None:
    """Use JAX's persistent compilation cache (``JAXMTT_CACHE_DIR``, default ``~/.cache/jaxmtt``).

    Set ``JAXMTT_CACHE_DIR=off`` to disable it. Returns the directory used, or None.
    """
    import jax

    where = os.environ.get("JAXMTT_CACHE_DIR", os.path.join("~", ".cache", "jaxmtt", "xla"))
    if where.lower() in ("off", "none", "0", ""):
        return None
    where = os.path.expanduser(where)
    os.makedirs(where, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return where


def _worker_init(parent: int) -> None:
    import signal

    # Ctrl-C reaches the whole process group; the parent alone handles it (and terminates the
    # workers), so a worker neither prints a traceback nor dies half-way through a reply.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent)
    enable_compilation_cache()


def _die_with_parent(parent: int) -> None:
    """Make this worker exit when its parent dies (even by SIGKILL), instead of idling forever.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGTERM)``. Elsewhere a daemon thread polls the parent.
    ``parent`` is the parent's pid as the parent saw it, so a parent that died while this
    worker was still starting is noticed too.
    """
    import signal
    import sys
    import threading

    if os.getppid() != parent:
        os._exit(1)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(1, signal.SIGTERM, 0, 0, 0) == 0:  # PR_SET_PDEATHSIG = 1
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="jaxmtt-parent-watch", daemon=True).start()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT in this process for the duration (main thread only; no-op elsewhere).

    The pool spawns worker processes while tasks are submitted; a process started while SIGINT is
    ignored ignores it from its first instruction, so Ctrl-C during a worker's start-up cannot
    kill its interpreter half-way (the parent handles Ctrl-C and terminates the workers).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _first_per_policy(chunks: Sequence[Chunk]) -> tuple[list[Chunk], list[Chunk]]:
    """Split chunks into the first chunk of each policy and the rest (order kept)."""
    seen: set[str] = set()
    first, rest = [], []
    for c in chunks:
        (rest if c.policy in seen else first).append(c)
        seen.add(c.policy)
    return first, rest


def default_workers() -> int:
    """One worker per core available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def execute(
    scenario: Scenario,
    seed: int,
    chunks: Sequence[Chunk],
    *,
    batch: int = 1,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    deadline: float | None = None,
) -> Iterator[ChunkResult]:
    """Compute ``chunks`` with the chosen backend; yield each result as it finishes.

    Args:
        scenario: The scenario.
        seed: Experiment seed (trial ``k`` uses ``trial_key(seed, k)``).
        chunks: The work.
        batch: Trials per compiled call (``vmap``).
        workers: Worker processes (``local``) or CPUs of a local Ray instance (``ray``).
        backend: ``"local"`` or ``"ray"``.
        ray_address: Address of a running Ray cluster (``ray`` only; default: start a local one).
        deadline: ``time.perf_counter()`` value after which :class:`TimeLimitExceeded` is
            raised: at once while waiting on workers or Ray, between chunks in this process (a
            compiled call cannot be interrupted).
    """
    if backend not in BACKENDS:
        raise ValueError(f"--backend {backend!r}: choose one of {list(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if backend == "ray":
        yield from _execute_ray(scenario, seed, chunks, batch, workers, ray_address, deadline)
    elif workers == 1 or len(chunks) <= 1:
        for c in chunks:
            _check_deadline(deadline)
            yield compute_chunk(scenario, seed, c, batch)
    else:
        yield from _execute_pool(scenario, seed, chunks, batch, workers, deadline)


def _check_deadline(deadline: float | None) -> None:
    if deadline is not None and time.perf_counter() > deadline:
        raise TimeLimitExceeded("the time limit was reached")


def _wait_s(deadline: float | None) -> float | None:
    return None if deadline is None else max(0.0, deadline - time.perf_counter())


def _pool_worker(conn, parent: int, scenario, seed: int, batch: int) -> None:
    """A local worker: compute the chunks the parent sends, one at a time, until told to stop.

    Replies ``("ok", ChunkResult)`` or ``("error", exception, traceback text)``; ``None`` from
    the parent (or its end of the pipe closing) ends the loop.
    """
    import pickle
    import traceback

    _worker_init(parent)
    while True:
        try:
            chunk = conn.recv()
        except (EOFError, OSError):
            return
        if chunk is None:
            return
        try:
            reply = ("ok", compute_chunk(scenario, seed, chunk, batch))
        except Exception as exc:  # noqa: BLE001 - every error goes back to the parent
            text = traceback.format_exc()
            try:  # an exception that does not survive pickling (both ways) goes as text
                pickle.loads(pickle.dumps(exc))
            except Exception:  # noqa: BLE001
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
            reply = ("error", exc, text)
        conn.send(reply)


def _execute_pool(scenario, seed, chunks, batch, workers, deadline=None) -> Iterator[ChunkResult]:
    """Spawned worker processes, each with its own pipe; the parent hands out one chunk at a time.

    Ours rather than ``concurrent.futures.ProcessPoolExecutor``: that pool's queue feeder and
    manager threads can block for ever once a worker is terminated half-way through a message
    (seen as a run that printed "interrupted" and did not exit). Here the parent owns every pipe
    and process, no thread is involved, and stopping is terminate, join, kill.
    """
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")  # never fork a process that has started XLA threads
    procs: list[Any] = []
    conns: list[Any] = []
    busy: dict[Any, tuple[Any, Chunk]] = {}  # parent end of a pipe -> (process, its chunk)
    try:
        with _sigint_ignored():  # a worker started now ignores Ctrl-C from its first instruction
            for _ in range(min(workers, len(chunks))):
                mine, theirs = ctx.Pipe()
                conns.append(mine)
                proc = ctx.Process(
                    target=_pool_worker,
                    args=(theirs, os.getpid(), scenario, seed, batch),
                    name="jaxmtt-worker",
                    daemon=True,
                )
                try:
                    proc.start()
                finally:
                    theirs.close()
                procs.append(proc)
        idle = deque(zip(conns, procs, strict=True))

        def dispatch(todo: deque) -> None:  # a chunk to every idle worker, while there are any
            while todo and idle:
                conn, proc = idle.popleft()
                chunk = todo.popleft()
                _pool_send(conn, proc, chunk)
                busy[conn] = (proc, chunk)

        for phase in _first_per_policy(chunks):
            todo = deque(phase)
            while todo or busy:
                dispatch(todo)
                ready = wait(
                    [*busy, *(p.sentinel for p, _ in busy.values())], timeout=_wait_s(deadline)
                )
                if not ready:
                    _check_deadline(deadline)
                for conn in [c for c in busy if c in ready or busy[c][0].sentinel in ready]:
                    proc, chunk = busy.pop(conn)
                    reply = _pool_reply(conn, proc, chunk)
                    idle.append((conn, proc))
                    dispatch(todo)  # keep the workers busy while the consumer writes
                    yield reply
        for conn in conns:
            with contextlib.suppress(OSError):
                conn.send(None)
        for proc in procs:
            proc.join(timeout=5.0)
    finally:  # Ctrl-C, an error, or the consumer stopped: stop the workers now
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=2.0)
        for conn in conns:
            conn.close()


def _worker_died(proc, chunk: Chunk, doing: str) -> RuntimeError:
    proc.join(timeout=2.0)
    return RuntimeError(
        f"a worker process (pid {proc.pid}) died with exit code {proc.exitcode} while {doing} "
        f"policy {chunk.policy!r}, trials {list(chunk.trials)}; rerun with --workers 1 to see "
        "the error in this process"
    )


def _pool_send(conn, proc, chunk: Chunk) -> None:
    """Hand ``chunk`` to an idle worker (an error that says so if the worker has died)."""
    try:
        conn.send(chunk)
    except OSError:
        raise _worker_died(proc, chunk, "being sent") from None


def _pool_reply(conn, proc, chunk: Chunk) -> ChunkResult:
    """The result a worker sent for ``chunk``; its error raised here, or an error if it died."""
    try:
        kind, *rest = conn.recv()
    except (EOFError, OSError):
        raise _worker_died(proc, chunk, "computing") from None
    if kind == "ok":
        return rest[0]
    exc, text = rest
    exc.add_note(f"raised in worker process {proc.pid}:\n{text}")
    raise exc


def _execute_ray(
    scenario, seed, chunks, batch, workers, address, deadline=None
) -> Iterator[ChunkResult]:
    try:
        import ray
    except ImportError as exc:
        raise ValueError(
            '--backend ray needs Ray: pip install "jaxmtt[ray]" (or pip install ray)'
        ) from exc

    import warnings

    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if not address:
            kw["num_cpus"] = workers
        with warnings.catch_warnings():  # Ray's fork+exec of its daemons is safe here
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            ray.init(address=address, **kw)
    try:
        task = ray.remote(num_cpus=1)(_ray_compute)
        first, rest = _first_per_policy(chunks)
        for phase in (first, rest):
            pending = [task.remote(scenario, seed, c, batch) for c in phase]
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=_wait_s(deadline))
                if not done:
                    _check_deadline(deadline)
                    continue
                yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


def _ray_compute(scenario, seed, chunk, batch):
    enable_compilation_cache()
    return compute_chunk(scenario, seed, chunk, batch)
