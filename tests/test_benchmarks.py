"""The benchmark scripts start, and their JSON has the documented schema.

Every script starts (``--help``); ``bench_q`` and ``bench_experiment`` run with ``--quick`` and
their JSON is checked; the JSON of ``bench_decision``, ``bench_tracker`` and ``bench_scaling``
is checked on the files the last real runs wrote (``benchmarks/results/``): their ``--quick``
runs took about a third of the suite's time for what is a schema check (the decision, the
tracker and the Q-value themselves are tested in their own modules).

Timings are not asserted (speed is measured in benchmarks/, never in tests).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from jaxmtt.planning.policies import POLICY_NAMES

ROOT = Path(__file__).resolve().parents[1]


SCRIPTS = (
    "bench_q",
    "bench_decision",
    "bench_tracker",
    "bench_scaling",
    "bench_experiment",
    "bench_compile",
    "bench_gradient",
    "profile_swarm",
)


def _recorded(script):
    """The JSON the last real run of ``script`` wrote (committed in benchmarks/results/)."""
    return json.loads((ROOT / "benchmarks" / "results" / f"{script}.json").read_text())


#: Runs each script's ``--help`` as its ``__main__`` (the script's folder first on ``sys.path``,
#: as ``python benchmarks/<script>.py`` has it) in one process, printing a JSON list of
#: ``[script, exit code, stdout, stderr]``: one interpreter and one ``import jax`` for all
#: the scripts, not one each (measured: 10.8 -> 2.9 s).
_START = """
import contextlib, io, json, runpy, sys
folder, scripts = sys.argv[1], sys.argv[2:]
sys.path.insert(0, folder)
rows = []
for script in scripts:
    out, err, code = io.StringIO(), io.StringIO(), 0
    sys.argv = [f"{folder}/{script}.py", "--help"]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            runpy.run_path(sys.argv[0], run_name="__main__")
        except SystemExit as e:
            code = 0 if e.code is None else e.code
        except BaseException as e:
            code, _ = 1, err.write(repr(e))
    rows.append([script, code, out.getvalue(), err.getvalue()])
print(json.dumps(rows))
"""


def test_every_benchmark_script_starts():
    """Every script imports and prints its ``--help`` (with ``--quick`` and ``--out``). Would
    catch: a script whose imports or argument parser broke."""
    proc = subprocess.run(
        [sys.executable, "-c", _START, str(ROOT / "benchmarks"), *SCRIPTS],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(proc.stdout)
    assert [r[0] for r in rows] == list(SCRIPTS)
    for script, code, out, err in rows:
        assert code == 0, (script, err[-2000:])
        assert "--quick" in out and "--out" in out, script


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
    names = ("a_vmapped_jit_population", "b_per_candidate_jit_calls", "c_numpy_vectorised")
    for name in (*names, "d_tracker_fidelity_lbp"):  # (e), exact JPDA, only without --quick
        assert doc["results"][name]["median_s"] > 0
    assert doc["max_rel_diff_numpy_vs_jax"] < 1e-3
    assert doc["tracker_over_information"] > 0
    assert doc["results"]["d_tracker_fidelity_lbp"]["compile_s"] > 0


def _check_timing(row, unit="ms"):
    assert row["repeats"] >= 1
    for k in ("median", "p10", "p90"):
        assert isinstance(row[f"{k}_{unit}"], float) and row[f"{k}_{unit}"] > 0
    assert row[f"p10_{unit}"] <= row[f"median_{unit}"] <= row[f"p90_{unit}"]


def _check_metadata(doc, name, quick=True):
    assert doc["benchmark"] == name and doc["quick"] is quick
    for k in ("device", "device_kind", "platform", "jax_version", "machine", "date_utc"):
        assert isinstance(doc[k], str) and doc[k]
    assert isinstance(doc["config"], dict)


def test_bench_decision_json():
    doc = _recorded("bench_decision")
    _check_metadata(doc, "bench_decision", quick=False)
    names = [r["policy"] for r in doc["results"]]
    # every built-in policy, in the registry's order, then the planners with the tracker fidelity
    planners = ("greedy", "agent-by-agent", "all-at-once", "nbo-agent-by-agent")
    assert names == [*POLICY_NAMES, *(f"{p} (tracker)" for p in planners)]
    for r in doc["results"]:
        assert r["compile_s"] >= 0 and r["median_ms"] > 0 and r["repeats"] >= 1
    ep = doc["epoch"]
    assert ep["epochs"] >= 1 and ep["steps_per_epoch"] >= 1
    assert [r["policy"] for r in ep["results"]] == list(POLICY_NAMES)
    for r in ep["results"]:
        _check_timing(r)
        assert r["compile_s"] > 0 and r["trial_median_s"] > 0
        assert isinstance(r["planning_ms_per_epoch"], float)
    assert ep["results"][0]["policy"] == "base" and ep["results"][0]["planning_ms_per_epoch"] == 0


def test_bench_compile_json():
    doc = _recorded("compile")
    _check_metadata(doc, "bench_compile", quick=False)
    for case in ("default_job", "edited_rerun"):
        row = doc[case]
        assert 0 < row["min_s"] <= row["median_s"] <= row["max_s"] and row["runs"]
    assert set(doc["trial_programs"]) == {"base", "greedy", "agent-by-agent", "all-at-once"}
    for row in doc["trial_programs"].values():
        assert row["trace_s"] > 0 and row["compile_s"] > 0 and row["hlo_ops"] > 0
    # the renamed copy (issue 25): its run loaded the stored program, as the numbers-only edit
    doc = _recorded("compile_renamed")
    _check_metadata(doc, "bench_compile", quick=False)
    for case in ("default_job", "edited_rerun", "renamed_edited_rerun"):
        row = doc[case]
        assert 0 < row["min_s"] <= row["median_s"] <= row["max_s"] and row["runs"]
    assert all(r["loaded_from_cache"] for r in doc["renamed_edited_rerun"]["runs"])
    assert len(doc["renamed_minus_edited_s"]) == len(doc["edited_rerun"]["runs"])


def test_bench_tracker_json():
    doc = _recorded("bench_tracker")
    _check_metadata(doc, "bench_tracker", quick=False)
    check = doc["check"]
    assert check["beta_exact_float64"] < 1e-9 and check["beta_exact_float32"] < 1e-4
    assert check["mean_float64"] < 1e-8 and check["beta_lbp_float32_vs_stonesoup_lbp"] < 1e-2
    variants = {
        "ours_exact_marginals",
        "ours_lbp_marginals",
        "ours_scan_exact",
        "ours_scan_lbp",
        "stonesoup_jpda",
        "stonesoup_lbp",
    }
    sizes = [r["size"] for r in doc["scan"]]
    assert sizes == doc["config"]["sizes"] and len(sizes) >= 2
    for r in doc["scan"]:
        assert set(r["variants"]) == variants
        assert r["gated_pairs"] >= 0 and r["jpda_product_terms"] >= 1
        for name, v in r["variants"].items():
            assert isinstance(v["status"], str)
            if v["status"] == "ok":
                _check_timing(v)
                if name.startswith("ours"):
                    assert v["compile_s"] > 0
        for k, ratio in r["ratio_ours_over_stonesoup"].items():
            assert k in ("exact", "lbp") and (ratio is None or ratio > 0)
    small, large = doc["scan"][0], doc["scan"][-1]
    assert all(v["status"] == "ok" for v in small["variants"].values())
    assert small["ratio_ours_over_stonesoup"]["exact"] > 0
    assert large["size"] > 16  # past EXACT_HARD_LIMIT: marked, not dropped
    assert large["variants"]["ours_exact_marginals"]["status"].startswith("infeasible")
    assert large["variants"]["stonesoup_jpda"]["status"] != "ok"
    step = doc["sensing_step"]
    assert step["agents"] == 3 and step["targets"] == 4
    for r in step["results"].values():
        _check_timing(r)
        assert r["compile_s"] > 0


def test_bench_scaling_json():
    doc = _recorded("bench_scaling")
    _check_metadata(doc, "bench_scaling", quick=False)
    assert (ROOT / "benchmarks" / "results" / "scaling.png").stat().st_size > 0
    axes = {"agents", "targets", "samples", "population", "horizon"}
    assert set(doc["axes"]) == axes
    assert set(doc["config"]["variants"]["agents"]) == {"agent-by-agent", "all-at-once"}
    for axis, res in doc["axes"].items():
        assert len(res["values"]) >= 2
        expected = set(doc["config"]["variants"][axis])
        assert expected <= {"agent-by-agent", "all-at-once"} and "agent-by-agent" in expected
        assert set(res["variants"]) == expected == set(res["slopes"]) == set(res["local_slopes"])
        assert all(isinstance(s, float) for s in res["slopes"].values())
        assert all(len(v) == len(res["values"]) - 1 for v in res["local_slopes"].values())
        assert len(res["points"]) == len(res["values"]) * len(expected)
        for p in res["points"]:
            _check_timing(p)
            assert p["variant"] in expected and p[axis] in res["values"]
            assert p["compile_s"] >= 0 and p["q_evaluations"] > 0
            assert isinstance(p["complete_graph"], bool)


def test_bench_scaling_swarm_json():
    doc = _recorded("bench_scaling_swarm")
    _check_metadata(doc, "bench_scaling", quick=False)
    sw = doc["swarm"]
    assert sw["scenario"] == "swarm" and (sw["agents"], sw["targets"]) == (24, 64)
    assert sw["complete_graph"] is False  # the per-agent path, the expensive one
    assert {p["variant"] for p in sw["points"]} >= {"agent-by-agent", "greedy"}
    for p in sw["points"]:
        _check_timing(p)
        assert p["compile_s"] >= 0 and (p["agents"], p["targets"]) == (24, 64)


@pytest.mark.jitted
def test_bench_experiment_quick(tmp_path):
    doc = _run("bench_experiment", tmp_path)
    _check_metadata(doc, "bench_experiment")
    assert doc["config"]["workers"] >= 1 and doc["config"]["trials"] >= 1
    assert doc["results"]["wall_s"] > 0
    for p, row in doc["results"]["policies"].items():
        assert row["trials"] == doc["config"]["trials"] and row["resumed_trials"] == 0, p
        assert row["compile_s"] > 0 and 0 <= row["ospa_overall_mean"] <= 40
        _check_timing(row["trial"], unit="s")


def test_profile_swarm_json():
    doc = _recorded("profile_swarm")
    _check_metadata(doc, "profile_swarm", quick=False)
    pieces = doc["pieces"]
    for name in ("sensing_step", "consensus (active slots)", "association (LBP, active rows)"):
        assert pieces[name]["median_ms"] > 0 and pieces[name]["calls_per_trial"] == 200
    assert doc["trial"]["median_s"] > 0


def test_bench_gradient_json():
    """The optimiser comparison's recorded JSON: every world, every optimiser, paired gains."""
    doc = _recorded("bench_gradient")
    assert doc["benchmark"] == "bench_gradient" and doc["quick"] is False
    assert set(doc["results"]) == {"parking", "forest", "swarm"}
    assert sum(w["states"] for w in doc["results"].values()) == 200
    for w in doc["results"].values():
        opts = w["optimisers"]
        assert {"de g=10", "gradient s=5", "de+gradient"} <= set(opts)
        for o in opts.values():
            assert o["time"]["median_ms"] > 0 and o["compile_s"] > 0
            assert o["gain_mean"] >= 0  # every optimiser keeps its seed: never below the base
            assert {"mean", "ci95_half"} <= set(o["gain_minus_de_default"])
        assert w["gradient_at_de_default_time"] in opts
        assert set(w["time_to_reach_de_default_median_gain"]) == {"de", "gradient"}
