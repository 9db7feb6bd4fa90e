"""Batch experiments: identical trials on every backend, kill-and-resume, merge, report, --help."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxmtt.cli import build_parser, main

RUN = ["run", "--scenario", "parking", "--policy", "base", "--epochs", "4", "--quiet"]


def _trial_bytes(root: Path) -> dict[str, bytes]:
    return {
        str(f.relative_to(root)): f.read_bytes() for f in sorted((root / "trials").rglob("*.npz"))
    }


def _env(cache: Path, **extra: str) -> dict[str, str]:
    """This process's environment for a ``jaxmtt`` subprocess; ``XLA_FLAGS`` in ``extra`` are
    added to this process's (conftest's), so that both compile the same programs."""
    flags = " ".join(f for f in (os.environ.get("XLA_FLAGS"), extra.pop("XLA_FLAGS", None)) if f)
    env = dict(os.environ, JAXMTT_CACHE_DIR=str(cache), MPLBACKEND="Agg", **extra)
    env.pop("XLA_FLAGS", None)
    if flags:
        env["XLA_FLAGS"] = flags
    return env


# The runs of this module use the session's ``shared_cache`` (tests/conftest.py), shared by its
# subprocesses and workers and the session's other modules. They use one scenario and policy
# (the seed is a number, not a shape), so most runs load, not compile.


def _wait_for_trials(proc: subprocess.Popen, tdir: Path, n: int) -> None:
    """Wait until a running ``jaxmtt run`` subprocess has written ``n`` trial files."""
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if tdir.is_dir() and len(list(tdir.glob("*.npz"))) >= n:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before it could be stopped"


#: Runs ``jaxmtt`` once per argument (a JSON list of its arguments) in one process and prints
#: a JSON list of ``[exit status, stderr]``: one ``import jax`` for several runs that need the
#: same process-wide XLA flags.
_TWO_RUNS = """
import contextlib, io, json, sys
from jaxmtt.cli import main
rows = []
for argv in sys.argv[1:]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(json.loads(argv))
    rows.append([code, err.getvalue()])
print(json.dumps(rows))
"""


@pytest.mark.jitted
def test_every_backend_gives_identical_trial_files(tmp_path, shared_cache, monkeypatch):
    """Plain, 2 shards merged, vmapped batch, 2 worker processes, local Ray and a batch sharded
    over 2 (forced host) devices all write byte-identical trial files for the same seed."""
    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    args = [*RUN, "--trials", "4", "--seed", "3"]
    assert main([*args, "--workers", "1", "--out", str(tmp_path / "plain")]) == 0
    ref = _trial_bytes(tmp_path / "plain")
    assert len(ref) == 4

    for k in (1, 2):
        out = str(tmp_path / f"shard{k}")
        assert main([*args, "--workers", "1", "--shard", f"{k}/2", "--out", out]) == 0
    assert len(_trial_bytes(tmp_path / "shard1")) == 2
    shards = [str(tmp_path / "shard1"), str(tmp_path / "shard2")]
    assert main(["merge", *shards, "--out", str(tmp_path / "merged")]) == 0
    assert _trial_bytes(tmp_path / "merged") == ref
    merged = json.loads((tmp_path / "merged" / "summary.json").read_text())
    plain = json.loads((tmp_path / "plain" / "summary.json").read_text())
    assert merged["policies"]["base"]["ospa_mean"] == plain["policies"]["base"]["ospa_mean"]
    assert merged["policies"]["base"]["trial_ids"] == [0, 1, 2, 3]

    assert main([*args, "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    assert _trial_bytes(tmp_path / "pool") == ref
    pids = {
        json.loads(line)["pid"]
        for line in (tmp_path / "pool" / "timings" / "base.jsonl").read_text().splitlines()
    }
    assert os.getpid() not in pids  # computed in worker processes

    # a vmapped batch sharded over two local devices (forced host platform); 3 trials in
    # batches of 2, so the last batch is padded and the padding discarded. One process (the
    # device count is fixed when JAX starts) first refuses a batch that is not a multiple of 2
    env = _env(shared_cache, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    cmd = [*RUN, "--seed", "3", "--workers", "1", "--trials", "3"]
    runs = [
        json.dumps([*cmd, "--batch", "3", "--out", str(tmp_path / "dev2b")]),
        json.dumps([*cmd, "--batch", "2", "--out", str(tmp_path / "dev2")]),
    ]
    proc = subprocess.run(
        [sys.executable, "-c", _TWO_RUNS, *runs],
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    (bad, bad_err), (good, good_err) = json.loads(proc.stdout.splitlines()[-1])
    assert bad == 2 and "multiple of 2" in bad_err, bad_err
    assert good == 0, good_err
    assert _trial_bytes(tmp_path / "dev2") == {k: v for k, v in ref.items() if "00003" not in k}
    summary = json.loads((tmp_path / "dev2" / "summary.json").read_text())
    assert len(summary["machine"]["devices"]) == 2

    pytest.importorskip("ray")  # last: without Ray only this part is skipped
    ray_out = str(tmp_path / "ray")
    assert main([*args, "--backend", "ray", "--workers", "2", "--out", ray_out]) == 0
    assert _trial_bytes(tmp_path / "ray") == ref


#: The planners of the paper and its follow-up, in one run (3 epochs: two decisions each).
PLANNERS = "greedy,agent-by-agent,all-at-once,nbo-agent-by-agent"

#: Every route of a planner run, as ``jaxmtt`` argument lists run one after the other in one
#: process (``{out}`` is the test's folder). A resume recomputes a lost trial of shard 1.
_ROUTES = """
import sys
from pathlib import Path
from jaxmtt.cli import main
out = Path(sys.argv[1])
args = ["run", "--scenario", "parking", "--policy", sys.argv[2], "--epochs", "3", "--quiet",
        "--trials", "3", "--seed", "5"]
def run(name, *extra):
    assert main([*args, *extra, "--out", str(out / name)]) == 0, name
run("plain", "--workers", "1")
run("pool", "--workers", "2")
run("batch", "--workers", "1", "--batch", "2")
run("shard1", "--workers", "1", "--shard", "1/2")
run("shard2", "--workers", "1", "--shard", "2/2")
assert main(["merge", str(out / "shard1"), str(out / "shard2"), "--out", str(out / "merged")]) == 0
(out / "shard1" / "trials" / "agent-by-agent" / "00000.npz").unlink()
run("shard1", "--workers", "1", "--shard", "1/2")
try:
    import ray  # noqa: F401
except ImportError:
    sys.exit(0)
run("ray", "--backend", "ray", "--workers", "2")
"""


@pytest.mark.jitted
def test_planners_give_identical_trial_files_on_every_route(tmp_path, shared_cache, run_xla_flags):
    """The planners (whose DE argmax a last-bit difference would change, docs/comms.md) write
    the same bytes in-process, in 2 worker processes, in vmapped batches of 2 (the last one
    padded), as 2 shards merged, on local Ray and after a resume that recomputes a lost trial.
    Would catch: a route that compiles a planner differently (batching, a worker's flags), a
    merge or resume that rewrites a planner's file, draws that depend on the route.

    The runs use the XLA flags of ``jaxmtt run`` (the default optimisation level, not the suite's
    level 0 and elemental emitters of tests/conftest.py): at level 0 the batched program rounds
    one control of these 12 files 1 ulp apart (docs/experiments.md, "Bit-identical routes")."""
    env = _env(shared_cache)
    env["XLA_FLAGS"] = " ".join(
        f for f in (run_xla_flags, "--xla_backend_optimization_level=2") if f
    )
    proc = subprocess.run(
        [sys.executable, "-c", _ROUTES, str(tmp_path), PLANNERS],
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ref = _trial_bytes(tmp_path / "plain")
    assert len(ref) == 12
    # the planners decided: each flew its own velocities (not one shared fallback)
    last = {
        p: tuple(
            np.round(
                np.load(tmp_path / "plain" / "trials" / p / "00000.npz")["control"][-1], 4
            ).ravel()
        )
        for p in PLANNERS.split(",")
    }
    assert len(set(last.values())) == 4
    for route in ("pool", "batch", "merged", "ray"):
        if route == "ray" and not (tmp_path / "ray").exists():
            continue  # Ray is not installed: only this route is skipped
        assert _trial_bytes(tmp_path / route) == ref, route
    # the resumed shard recomputed trial 0 of agent-by-agent and kept the rest
    assert _trial_bytes(tmp_path / "shard1") == {
        k: v for k, v in ref.items() if k.endswith(("00000.npz", "00002.npz"))
    }


@pytest.mark.jitted
def test_sigkill_midway_then_rerun_equals_uninterrupted_run(tmp_path, shared_cache, monkeypatch):
    n = 60
    args = [*RUN, "--trials", str(n), "--seed", "3", "--workers", "1"]
    out = tmp_path / "killed"
    env = _env(shared_cache)
    cmd = [sys.executable, "-m", "jaxmtt", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    tdir = out / "trials" / "base"
    _wait_for_trials(proc, tdir, 3)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = sorted(tdir.glob("*.npz"))
    assert 3 <= len(done) < n
    kept = {f.name: f.stat().st_mtime_ns for f in done}
    # a leftover temporary file and a corrupt result under a final name are not results
    (tdir / f".{n - 1:05d}.npz.abc.tmp").write_bytes(b"partial")
    last = f"{len(done):05d}.npz"
    (tdir / last).write_bytes(b"PK\x03\x04 truncated")

    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    assert main([*args, "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policies"]["base"]["resumed_trials"] == len(done)
    for f in done:
        assert f.stat().st_mtime_ns == kept[f.name]  # finished trials were not recomputed
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    assert _trial_bytes(out) == _trial_bytes(tmp_path / "whole")


@pytest.mark.jitted
def test_merge_refuses_mixed_configurations_and_report_writes_table(
    tmp_path, shared_cache, capsys, monkeypatch
):
    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    assert main([*RUN, "--trials", "2", "--seed", "3", "--workers", "1", "--out", a]) == 0
    assert main([*RUN, "--trials", "1", "--seed", "9", "--workers", "1", "--out", b]) == 0
    capsys.readouterr()
    assert main(["merge", a, b, "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "different configurations" in err and "seed 9" in err
    assert not (tmp_path / "m").exists()  # refused before anything is written
    assert main(["merge", str(tmp_path / "nothing"), "--out", str(tmp_path / "m")]) == 2
    assert "not a jaxmtt results directory" in capsys.readouterr().err

    assert main(["report", a]) == 0
    text = (tmp_path / "a" / "report.md").read_text()
    assert text == capsys.readouterr().out.split("\nwrote ")[0]
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    row = next(ln for ln in text.splitlines() if ln.startswith("| base |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "2"
    mean_all = float(cells[2].split("±")[0])
    assert mean_all == pytest.approx(summary["policies"]["base"]["ospa_overall_mean"], abs=0.006)
    assert "Machine:" in text and "JAX " in text and "Total wall time" in text
    # a 4-epoch run ends before the parking hand-off window: no window column by default
    assert "t = 15" not in text
    assert cells[3] == "n/a"  # "all held, t > 20 s" of a 4-epoch run
    # "all held" after t = 2 s, against a loop over the trial files
    from jaxmtt.experiments.report import held_fractions
    from jaxmtt.experiments.results import load_results

    res = load_results(a)
    got = held_fractions(res, "base", after=2.0)
    want = []
    for k in res.trial_ids("base"):
        d = res.trial("base", k)
        fr = []
        for e in (2, 3):  # epochs ending at t = 3 s and 4 s
            s_end = (e + 1) * res.scenario.sim.steps_per_epoch
            ok = True
            for j in range(d["truth_pos"].shape[1]):
                if not d["truth_exists"][s_end, j]:
                    continue
                near = any(
                    d["tracks_status"][e, i, t] == 2
                    and np.hypot(*(d["tracks_mean"][e, i, t, :2] - d["truth_pos"][s_end, j])) <= 10
                    for i in range(d["tracks_status"].shape[1])
                    for t in range(d["tracks_status"].shape[2])
                )
                ok = ok and near
            fr.append(ok)
        want.append(np.mean(fr))
    np.testing.assert_allclose(got, want)


def test_run_rejects_bad_execution_options(tmp_path, capsys):
    for extra, needle in [
        (["--shard", "0/2"], "--shard"),
        (["--shard", "3/2"], "--shard"),
        (["--shard", "x"], "--shard"),
        (["--batch", "0"], "--batch"),
        (["--workers", "0"], "--workers"),
        (["--ray-address", "auto"], "--backend ray"),
        (["--trials", "3", "--shard", "5/10"], "holds no trial"),
    ]:
        assert main([*RUN, "--trials", "1", *extra]) == 2, extra
        assert needle in capsys.readouterr().err, extra
    assert main([*RUN, "--backend", "nope"]) == 2
    assert main(["report", str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err


def test_every_command_and_option_is_documented(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert {"scenario", "run", "merge", "report", "plot"} <= set(sub.choices)
    todo = list(sub.choices.items())
    while todo:
        name, p = todo.pop()
        assert p.description, name
        for action in p._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                todo += [(f"{name} {k}", v) for k, v in action.choices.items()]
            elif action.dest != "help":
                assert action.help and len(action.help) > 10, (name, action.dest)
        assert main([*name.split(), "--help"]) == 0
        out = capsys.readouterr().out
        assert "usage:" in out
        # every command ends with examples, one command line each, kept unwrapped
        examples = out.split("\nexamples:\n", 1)[1].splitlines()
        assert examples and all(e.startswith("  ") for e in examples), name
        assert any(e.strip().startswith("jaxmtt ") for e in examples), name
    assert main(["--help"]) == 0 and "\nexamples:\n" in capsys.readouterr().out
    # run --help names the built-in policies and the import-path form
    assert main(["run", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "base, greedy, agent-by-agent, all-at-once" in out and "package.module:function" in out


@pytest.mark.jitted
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # preexec_fn forks; the child execs
def test_ctrl_c_stops_workers_at_once_and_rerun_resumes(tmp_path, shared_cache, monkeypatch):
    out = tmp_path / "int"
    n = 40  # 4-epoch trials of the base policy take ~0.05 s: about 1 s in 2 workers, while
    # the Ctrl-C comes within 10 ms of the second file (the rerun computes the rest: ~n trials)
    args = [*RUN, "--trials", str(n), "--seed", "3"]
    args += ["--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxmtt", *args],
        env=_env(shared_cache),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, like a terminal's foreground job
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    tdir = out / "trials" / "base"
    _wait_for_trials(proc, tdir, 2)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the parent and its workers
    t0 = time.monotonic()
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, err
    assert time.monotonic() - t0 < 10  # running trials are abandoned, not awaited
    assert "rerun the same command to resume" in err and "Traceback" not in err
    n_done = len(list(tdir.glob("*.npz")))
    assert 2 <= n_done < n
    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policies"]["base"]["resumed_trials"] >= n_done
    assert summary["policies"]["base"]["trials"] == n


@pytest.mark.jitted
def test_merge_checks_everything_before_writing_and_force_clears(
    tmp_path, shared_cache, monkeypatch, capsys
):
    import numpy as np

    from jaxmtt.experiments.manifest import Manifest
    from jaxmtt.experiments.storage import save_npz

    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    x, y = tmp_path / "x", tmp_path / "y"
    assert main([*RUN, "--trials", "2", "--seed", "3", "--workers", "1", "--out", str(x)]) == 0
    assert main([*RUN, "--trials", "2", "--seed", "3", "--workers", "1", "--out", str(y)]) == 0
    # the same directory twice, and merging into an input, count each trial and shard once
    assert main(["merge", str(x), str(x), str(y), "--out", str(x)]) == 0
    summary = json.loads((x / "summary.json").read_text())
    assert summary["policies"]["base"]["trial_ids"] == [0, 1]
    assert len(summary["execution"]["merged_from"]) == 2
    # a conflicting trial is found before anything is written
    with np.load(y / "trials" / "base" / "00001.npz") as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["ospa_fleet"][0] += 1.0
    save_npz(y / "trials" / "base" / "00001.npz", arrays)
    ident = json.loads((y / "config.json").read_text())
    Manifest(y, ident["config_hash"]).record(  # a valid file of y, only a different trial
        "trials/base/00001.npz", (y / "trials" / "base" / "00001.npz").read_bytes()
    )
    capsys.readouterr()
    assert main(["merge", str(x), str(y), "--out", str(tmp_path / "m")]) == 2
    assert "trial 1 of 'base' differs between" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
    # a damaged compressed payload is an error for report, and recomputed by run
    path = x / "trials" / "base" / "00000.npz"
    data = bytearray(path.read_bytes())
    at = data.index(b"ospa_fleet.npy") + len(b"ospa_fleet.npy") + 8  # inside its deflate stream
    data[at : at + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    assert main(["report", str(x)]) == 2
    assert f"{path}: SHA-256" in capsys.readouterr().err
    assert main([*RUN, "--trials", "2", "--seed", "3", "--workers", "1", "--out", str(x)]) == 0
    assert path.read_bytes() == (tmp_path / "y" / "trials" / "base" / "00000.npz").read_bytes()
    # --force into a directory of another seed removes trials, timings, summary and report
    assert main(["report", str(x)]) == 0
    assert main([*RUN, "--trials", "1", "--seed", "9", "--workers", "1", "--out", str(x)]) == 2
    assert (
        main([*RUN, "--trials", "1", "--seed", "9", "--workers", "1", "--force", "--out", str(x)])
        == 0
    )
    assert not (x / "report.md").exists()
    assert [f.name for f in (x / "trials" / "base").glob("*.npz")] == ["00000.npz"]
    logged = [json.loads(ln) for ln in (x / "timings" / "base.jsonl").read_text().splitlines()]
    assert [e["trial"] for e in logged if "trial" in e] == [0]  # the old log is gone
    # trial files without a config.json are of unknown configuration: refused
    (x / "config.json").unlink()
    assert main([*RUN, "--trials", "1", "--seed", "9", "--workers", "1", "--out", str(x)]) == 2
    assert "no config.json" in capsys.readouterr().err


@pytest.mark.jitted
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_the_parent_is_killed(tmp_path, shared_cache):
    out = tmp_path / "orphans"
    args = [*RUN, "--trials", "150", "--seed", "3", "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxmtt", *args],
        env=_env(shared_cache),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    tdir = out / "trials" / "base"
    _wait_for_trials(proc, tdir, 2)

    def children() -> list[int]:
        kids = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == proc.pid:
                kids.append(int(stat.parent.name))
        return kids

    workers = children()
    assert workers, "no worker processes found"
    proc.kill()
    proc.wait(timeout=30)
    alive = list(workers)
    deadline = time.monotonic() + 20
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [p for p in alive if Path(f"/proc/{p}").exists() and "Z" not in _state(p)]
    assert not alive, f"workers {alive} outlived their killed parent"


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


@pytest.mark.jitted
def test_sweep_points_run_one_program_and_equal_single_runs(
    tmp_path, shared_cache, monkeypatch, capsys
):
    """A numbers-only sweep compiles the trial program once (compile counter, in-process) and
    writes per point the trial files of a plain run of that point, byte for byte; a plain run
    of a point, and of any other numbers-only edit, does not compile again, also under another
    name (a label is not a shape), and its summary keeps that name; the report of the sweep
    has one row per point."""
    from jaxmtt.config.toml_io import load_scenario, scenario_to_toml
    from jaxmtt.experiments import executor

    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    args = [*RUN, "--trials", "2", "--seed", "5", "--workers", "1"]
    before = len(executor.COMPILES)
    out = tmp_path / "sweep"
    assert main([*args, "--sweep", "agents[*].alpha=0.05,0.3", "--out", str(out)]) == 0
    assert len(executor.COMPILES) - before <= 1  # 0 if this worker compiled the shape before
    doc = json.loads((out / "sweep.json").read_text())
    names = [p["dir"] for p in doc["points"]]
    assert names == ["agents[*].alpha=0.05", "agents[*].alpha=0.3"]
    swept = {n: _trial_bytes(out / n) for n in names}
    assert swept[names[0]] != swept[names[1]]  # alpha changes the noise: other results
    compiled = len(executor.COMPILES)
    sc = load_scenario("parking")
    for name, alpha in zip(names, (0.05, 0.3), strict=True):
        agents = tuple(
            dataclasses.replace(a, sensor=dataclasses.replace(a.sensor, alpha=alpha))
            for a in sc.agents
        )
        f = tmp_path / f"{alpha}.toml"
        renamed = dataclasses.replace(sc, agents=agents, name=f"renamed-{alpha}")
        f.write_text(scenario_to_toml(renamed))
        single = tmp_path / f"single{alpha}"
        assert main([*args, "--scenario", str(f), "--out", str(single)]) == 0
        assert _trial_bytes(single) == swept[name]
        assert json.loads((single / "summary.json").read_text())["scenario"] == renamed.name
    assert len(executor.COMPILES) == compiled  # numbers-only edits reuse the program
    assert main(["report", str(out), "--window", "1,4"]) == 0
    report = (out / "report.md").read_text()
    assert "| 0.05 | base | 2 |" in report and "| 0.3 | base | 2 |" in report
    assert "t = 1–4 s" in report
    assert main(["plot", str(out), "--formats", "png"]) == 0
    assert (out / "figures" / "sweep.png").stat().st_size > 1000
    capsys.readouterr()
    assert main([*args, "--sweep", "agents[*].alpha=0.1"]) == 2
    assert "--sweep needs --out" in capsys.readouterr().err


def test_program_key_follows_the_shape_not_the_numbers():
    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.experiments import program_cache
    from jaxmtt.numbers import split

    sc = builtin("parking")
    alpha = dataclasses.replace(sc.agents[0].sensor, alpha=0.2)
    edited = dataclasses.replace(
        sc, agents=(dataclasses.replace(sc.agents[0], sensor=alpha), *sc.agents[1:])
    )
    longer = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=sc.sim.epochs + 1))
    key = program_cache.program_key
    base = key(split(sc)[0], "base", 1)
    assert key(split(edited)[0], "base", 1) == base  # a number: the same program
    renamed = dataclasses.replace(edited, name="my-lot")
    assert key(split(renamed)[0], "base", 1) == base  # a label too: the stored program loads
    assert key(split(longer)[0], "base", 1) != base  # a size
    assert key(split(sc)[0], "greedy", 1) != base
    assert key(split(sc)[0], "base", 2) != base
    root = program_cache.Path(program_cache.__file__).parents[1]
    names = {p.relative_to(root).as_posix() for p in program_cache._program_sources(root)}
    assert "consensus/fusion.py" in names and "experiments/executor.py" in names
    assert "experiments/report.py" not in names and "__main__.py" not in names
    assert (root / "cli" / "run.py").is_file()  # every command line module is left out
    assert not {n for n in names if n.startswith(("cli/", "plots/"))}


_NO_TRACING_RUN = """
import sys
from jaxmtt.experiments import executor
def refuse(*a, **k):
    raise AssertionError("a program was traced")
executor.trial_program = refuse
import jaxmtt.world.truth
jaxmtt.world.truth.generate_truth = refuse
from jaxmtt.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.jitted
def test_a_warm_run_loads_the_stored_program_without_tracing(tmp_path, monkeypatch):
    """A fresh compile is stored; a new process runs it without tracing, to the same bytes, also
    for a renamed copy of the scenario (the name is a label, not part of the program's key), and
    the copy's summary and report carry its own name."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(cache))
    from jaxmtt.experiments import executor

    executor._compiled.cache_clear()  # this process compiles (and stores) the programs
    executor._truth_program.cache_clear()
    executor._shared_truth.cache_clear()
    args = [*RUN[:-2], "3", "--quiet", "--trials", "2", "--seed", "5", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "first")]) == 0
    assert len(list((cache / "jaxmtt-programs").glob("*.program"))) == 2  # trial and truth
    # a renamed copy of the scenario: a label, not a shape, so it loads the same programs
    from jaxmtt.config.toml_io import load_scenario, scenario_to_toml

    renamed = tmp_path / "renamed.toml"
    renamed.write_text(scenario_to_toml(dataclasses.replace(load_scenario("parking"), name="lot")))
    second = tmp_path / "second"
    proc = subprocess.run(
        [sys.executable, "-c", _NO_TRACING_RUN, *args, "--scenario", str(renamed)]
        + ["--out", str(second)],
        env=_env(cache),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert _trial_bytes(second) == _trial_bytes(tmp_path / "first")
    assert json.loads((second / "summary.json").read_text())["scenario"] == "lot"
    assert main(["report", str(second)]) == 0  # the report names the scenario as it was run
    assert "Scenario `lot`" in (second / "report.md").read_text()


def test_a_damaged_program_file_is_deleted_and_not_loaded(tmp_path, monkeypatch):
    from jaxmtt.experiments import program_cache

    monkeypatch.setattr(program_cache, "directory", lambda: tmp_path / "jaxmtt-programs")
    path = tmp_path / "jaxmtt-programs" / "abc.program"
    path.parent.mkdir()
    path.write_bytes(b"not a program")
    assert program_cache.load("abc") is None
    assert not path.exists()
    assert program_cache.load("absent") is None


@pytest.mark.jitted
def test_a_worker_error_reaches_the_parent_with_the_workers_traceback():
    from jaxmtt.config.toml_io import load_scenario
    from jaxmtt.experiments.executor import Chunk, execute

    chunks = [Chunk("no-such-policy", (0,)), Chunk("no-such-policy", (1,))]
    with pytest.raises(ValueError, match="no-such-policy") as info:
        list(execute(load_scenario("parking"), 3, chunks, workers=2))
    notes = "".join(getattr(info.value, "__notes__", []))
    assert "raised in worker process" in notes and "Traceback" in notes
