"""Each benchmark script runs with --quick and writes JSON of the documented schema.

Timings are not asserted (speed is measured in benchmarks/, never in tests).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script, tmp_path):
    out = tmp_path / f"{script}.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text())


@pytest.mark.jitted
def test_bench_q_quick(tmp_path):
    doc = _run("bench_q", tmp_path)
    assert doc["benchmark"] == "bench_q" and doc["quick"] is True
    assert {"device", "jax_version", "config", "results", "q_evals_per_s"} <= set(doc)
    for name in ("a_vmapped_jit_population", "b_per_candidate_jit_calls", "c_numpy_vectorised"):
        assert doc["results"][name]["median_s"] > 0
    assert doc["max_rel_diff_numpy_vs_jax"] < 1e-3


@pytest.mark.jitted
def test_bench_decision_quick(tmp_path):
    doc = _run("bench_decision", tmp_path)
    assert doc["benchmark"] == "bench_decision" and doc["quick"] is True
    names = {r["policy"] for r in doc["results"]}
    assert names == {"base", "greedy", "agent-by-agent", "all-at-once"}
    for r in doc["results"]:
        assert r["compile_s"] >= 0 and r["median_ms"] > 0 and r["repeats"] >= 1
