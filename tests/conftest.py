"""Test configuration.

Numerical tests run under ``jax.disable_jit()`` (pure Python/numpy-speed execution of every
primitive, so that failures point at the line that computed them). Tests marked
``@pytest.mark.jitted`` run the compiled entry point instead and compare it with the unjitted
result. The ``x64`` fixture switches on double precision for the duration of one test.

The suite compiles with XLA's CPU backend optimisation level 0 (``XLA_FLAGS`` below, set before
JAX starts its backend, inherited by every subprocess a test starts): compiling is most of the
suite's time, and level 0 skips LLVM's optimisation passes of the generated code, the bulk of a
CPU compile (measured: the whole suite 548 -> 397 s on the 2-core CPU). XLA's own HLO passes
(fusion, simplification) run as at the default level, so the programs compute the same thing; the
last bits of float32 results may differ from a default build, which is why no test compares its
numbers with files written outside the suite. ``jaxmtt run`` and ``benchmarks/`` use XLA's
defaults. To run the suite at the default level: ``XLA_FLAGS=--xla_backend_optimization_level=2
python -m pytest`` (an ``XLA_FLAGS`` that sets the level is left alone).

The suite also compiles every program with XLA CPU's elemental emitters
(``--xla_cpu_use_fusion_emitters=false``), the option that ``jaxmtt run`` already gives its trial
programs (``jaxmtt.sim.closed_loop.CPU_COMPILER_OPTIONS``), now for the tests' own jits and the
per-primitive programs of the unjitted tests too. Measured on the 2-core CPU, alternated in one
sitting: ``tests/test_policies.py`` and ``tests/test_qvalue.py`` 109 -> 70 s, ``test_jpda``,
``test_imagined`` and ``test_search`` 112 -> 69 s. ``XLA_FLAGS`` that name the option keep theirs.
"""

from __future__ import annotations

import os

#: ``XLA_FLAGS`` as the suite found it, before its own flags: what ``jaxmtt run`` gets here.
_RUN_XLA_FLAGS = os.environ.get("XLA_FLAGS", "")
#: The suite's XLA flags, each added unless ``XLA_FLAGS`` already sets it.
_SUITE_FLAGS = {
    "xla_backend_optimization_level": "0",
    "xla_cpu_use_fusion_emitters": "false",
}
for _flag, _value in _SUITE_FLAGS.items():
    if _flag not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = " ".join(
            f for f in (os.environ.get("XLA_FLAGS"), f"--{_flag}={_value}") if f
        )

import jax  # noqa: E402 - after XLA_FLAGS
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def run_xla_flags() -> str:
    """``XLA_FLAGS`` without the suite's own (``_SUITE_FLAGS``): those of ``jaxmtt run`` started
    from the shell that started the suite, for a subprocess that must compile as users do."""
    return _RUN_XLA_FLAGS


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory):
    """One compilation cache (``JAXMTT_CACHE_DIR``) for the whole session: both xdist workers
    and every subprocess a test starts, so a trial program compiled by one module (the
    parking lot's base policy at 4 epochs: test_experiments, test_integrity, the notebooks) is
    loaded by the others, not compiled again. Programs are stored under keys that hold the
    shape, the source, the XLA flags and the JAX settings (``jaxmtt.experiments.program_cache``),
    and written atomically, so sharing changes no result."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent  # .../pytest-N, above the workers' popen-gwK folders
    where = base / "xla_cache_shared"
    where.mkdir(exist_ok=True)
    return where


@pytest.fixture(scope="session", autouse=True)
def _no_cache_in_home(shared_cache):
    """Compiled programs a test stores without naming a cache go to the session's shared cache,
    never to the user's ``~/.cache/jaxmtt`` (a test that sets ``JAXMTT_CACHE_DIR`` overrides
    this)."""
    if "JAXMTT_CACHE_DIR" in os.environ:
        yield
        return
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
        yield


@pytest.fixture(autouse=True)
def _jit_mode(request):
    if request.node.get_closest_marker("jitted") is not None:
        yield
    else:
        with jax.disable_jit():
            yield


@pytest.fixture
def x64():
    """Run the test body with float64 enabled (restored afterwards)."""
    with jax.enable_x64(True):
        yield


#: Modules whose tests are long (subprocesses, many compilations). They are collected first, so
#: that with ``pytest -n 2`` both workers start on them and the short tests fill in at the end,
#: instead of one worker idling while the other finishes a long test.
_LONG_FIRST = ("test_experiments.py", "test_benchmarks.py", "test_notebooks.py", "test_cli_run.py")


#: Modules whose module-scoped fixture compiles a trial program: their tests run in one xdist
#: worker (``--dist loadgroup`` in pyproject's addopts), so the fixture is computed once, not
#: once per worker.
_ONE_WORKER = (
    "test_plots.py",
    "test_closed_loop.py",
    "test_policies.py",
    "test_integrity.py",
    "test_forest.py",
    "test_comms.py",
    # eager modules whose first tests pay each primitive's first-shape compile: in one worker
    # they pay it once (measured 2026-12-24, these three with test_jpda, test_search and
    # test_scale, -n 2, alternated: 273 / 270 s split, 239 / 179 s grouped)
    "test_qvalue.py",
    "test_consensus.py",
    "test_imagined.py",
)

#: Modules that share another module's worker: ``test_comms.py`` compares its closed loop with
#: the fault-free trial program that ``test_closed_loop.py`` compiles (same shape, one compile).
_SHARED_WORKER = {"test_comms.py": "test_closed_loop"}


def pytest_collection_modifyitems(config, items):
    """Order the collected tests: long modules first, then the :data:`_ONE_WORKER` modules
    (each one unit of work: scheduled late, one of them kept the other worker idle), otherwise
    unchanged (a stable sort); keep the tests of the :data:`_ONE_WORKER` modules together."""
    rank = {name: i for i, name in enumerate(_LONG_FIRST + _ONE_WORKER)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
    for item in items:
        if item.path.name in _ONE_WORKER:
            group = _SHARED_WORKER.get(item.path.name, item.path.stem)
            item.add_marker(pytest.mark.xdist_group(group))
