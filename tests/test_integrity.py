"""Results you can trust byte for byte (issue 15).

The trial files of a results directory are checked against its manifest by `report`, `plot`,
`merge` and `verify`, and recomputed by `run`; damaged inputs never give a traceback; every JSON
written is standard JSON; a run prints its size and time estimates and honours `--max-hours`.

One small results directory (parking, base policy, 4 epochs, 3 trials, seed 3: the settings of
`test_experiments.py`, so a worker that ran those reuses the compiled trial) is made once per
module; every test damages its own copy. Reruns go through `main()` in this process with one
worker, so they reuse the compiled trial function instead of compiling again.
"""

from __future__ import annotations

import json
import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from jaxmtt.cli import main
from jaxmtt.experiments.manifest import MANIFEST_NAME, Manifest
from jaxmtt.experiments.storage import dumps_json, json_safe, npz_bytes

RUN = ["run", "--scenario", "parking", "--policy", "base", "--epochs", "4", "--seed", "3"]
RUN += ["--workers", "1", "--quiet"]


def _strict(text: str):
    """``json.loads`` that refuses NaN / Infinity (what jq and JavaScript do)."""

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def _trials(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / "trials" / "base").glob("*.npz"))}


@pytest.fixture(scope="module")
def template(tmp_path_factory, shared_cache):
    out = tmp_path_factory.mktemp("integrity") / "template"
    with pytest.MonkeyPatch.context() as mp:
        # test_experiments runs this program too (RUN: same shape)
        mp.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
        assert main([*RUN, "--trials", "3", "--out", str(out)]) == 0
    return out


@pytest.fixture
def results(template, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXMTT_CACHE_DIR", "off")
    out = tmp_path / "r"
    shutil.copytree(template, out)
    return out


def _flip_middle_of(path: Path, member: str) -> None:
    """XOR one byte in the middle of ``member``'s compressed data inside the zip ``path``."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    name_len, extra_len = struct.unpack(
        "<HH", data[info.header_offset + 26 : info.header_offset + 30]
    )
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


# ---------------------------------------------------------------------------------------------
# the manifest
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_manifest_records_every_trial_file(template):
    ident = _strict((template / "config.json").read_text())
    lines = (template / MANIFEST_NAME).read_text().splitlines()
    entries = [_strict(ln) for ln in lines]
    assert [e["file"] for e in entries] == [f"trials/base/{k:05d}.npz" for k in range(3)]
    import hashlib

    for e in entries:
        data = (template / e["file"]).read_bytes()
        assert e["sha256"] == hashlib.sha256(data).hexdigest() and e["size"] == len(data)
        assert e["config_hash"] == ident["config_hash"]
    assert main(["verify", str(template)]) == 0


def test_manifest_log_tolerates_kills_and_other_configurations(tmp_path):
    m = Manifest(tmp_path, "a" * 64)
    m.record("trials/base/00000.npz", b"one")
    with open(tmp_path / MANIFEST_NAME, "a") as f:  # a killed writer's partial line
        f.write('{"config_hash": "' + "a" * 64 + '", "file": "trials/base/0000')
    m2 = Manifest(tmp_path, "a" * 64)
    assert m2.ignored_lines == 1 and list(m2.entries) == ["trials/base/00000.npz"]
    m2.record("trials/base/00001.npz", b"two")  # starts on a new line
    m3 = Manifest(tmp_path, "a" * 64)
    assert sorted(m3.entries) == ["trials/base/00000.npz", "trials/base/00001.npz"]
    assert m3.check("trials/base/00001.npz", b"two") is None
    assert "differs" in m3.check("trials/base/00001.npz", b"tw0")
    assert "bytes where" in m3.check("trials/base/00001.npz", b"three")
    assert m3.check("trials/base/00002.npz", b"x").startswith("not recorded")
    assert Manifest(tmp_path, "b" * 64).entries == {}  # lines of another configuration


# ---------------------------------------------------------------------------------------------
# damaged trial files
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_flipped_byte_is_named_by_report_plot_merge_verify_and_recomputed_by_run(
    results, tmp_path, capsys
):
    good = _trials(results)
    path = results / "trials" / "base" / "00001.npz"
    _flip_middle_of(path, "agent_pos.npy")  # not ospa_fleet: the array report reads
    capsys.readouterr()
    for cmd in (
        ["report", str(results)],
        ["plot", str(results), "--no-gif", "--formats", "png"],
        ["verify", str(results)],
        ["merge", str(results), "--out", str(tmp_path / "m")],
    ):
        assert main(cmd) == 2, cmd
        err = capsys.readouterr().err
        assert f"{path}: SHA-256" in err and "damaged" in err and "Traceback" not in err, cmd
    assert not (tmp_path / "m").exists()  # merge wrote nothing
    assert not (results / "figures").exists() and not (results / "report.md").exists()
    assert main([*RUN, "--trials", "3", "--out", str(results)]) == 0
    err = capsys.readouterr().err
    assert f"warning: {path}: SHA-256" in err and "recomputing" in err
    assert _trials(results) == good  # recomputed, byte for byte
    moved = results / "damaged" / "trials" / "base" / "00001.npz"
    assert moved.is_file() and moved.read_bytes() != good["00001.npz"]  # kept for inspection
    summary = _strict((results / "summary.json").read_text())
    assert summary["policies"]["base"]["resumed_trials"] == 2
    assert main(["report", str(results)]) == 0


@pytest.mark.jitted
def test_wrong_shapes_and_folders_at_trial_or_temporary_names_are_recomputed(results, capsys):
    from jaxmtt.experiments.results import read_npz

    good = _trials(results)
    tdir = results / "trials" / "base"
    # an older jaxmtt wrote no manifest: files are checked in full, then kept or recomputed
    (results / MANIFEST_NAME).unlink()
    arrays = read_npz(tdir / "00000.npz")
    arrays["agent_pos"] = arrays["agent_pos"][:-1]  # wrong shape, otherwise a valid npz
    (tdir / "00000.npz").write_bytes(npz_bytes(arrays))
    (tdir / "00002.npz").unlink()
    (tdir / "00002.npz").mkdir()  # a folder at a trial's name ([Errno 21] before)
    (tdir / ".00001.npz.x1y2.tmp").mkdir()  # a folder at a temporary name
    (tdir / ".00002.npz.abcd.tmp").write_bytes(b"partial")  # a killed write
    capsys.readouterr()
    assert main(["report", str(results)]) == 2
    err = capsys.readouterr().err
    assert f"{tdir / '00002.npz'}: not a regular file" in err
    assert f"{tdir / '00001.npz'}: not recorded" in err
    assert main([*RUN, "--trials", "3", "--out", str(results)]) == 0
    err = capsys.readouterr().err
    assert "array agent_pos is <f4[20, 3, 2] where a trial of this configuration has <f4[21" in err
    assert f"{tdir / '00001.npz'}: not recorded in the manifest; every array decodes" in err
    assert "not a file, at a temporary name" in err and "Traceback" not in err
    assert _trials(results) == good
    assert sorted(p.name for p in tdir.iterdir()) == ["00000.npz", "00001.npz", "00002.npz"]
    damaged = results / "damaged" / "trials" / "base"
    assert (damaged / "00002.npz").is_dir() and (damaged / ".00001.npz.x1y2.tmp").is_dir()
    assert main(["verify", str(results)]) == 0  # everything recorded again


@pytest.mark.jitted
def test_verify_record_adopts_files_of_an_older_jaxmtt(results, capsys):
    (results / MANIFEST_NAME).unlink()
    assert main(["verify", str(results)]) == 2
    assert "not recorded (the directory has no manifest.jsonl)" in capsys.readouterr().err
    assert main(["verify", "--record", str(results)]) == 0
    assert "3 trial files match" in capsys.readouterr().out
    assert main(["report", str(results)]) == 0


@pytest.mark.jitted
def test_failing_merge_leaves_no_out(template, results, tmp_path, capsys, monkeypatch):
    # a truncated input: refused, the source named, nothing written
    src = results / "trials" / "base" / "00002.npz"
    src.write_bytes(src.read_bytes()[:-100])
    capsys.readouterr()
    assert main(["merge", str(results), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert f"{src}: " in err and "truncated" in err
    assert not (tmp_path / "m").exists()
    # a failure while writing (here: the disk fills up after one trial) removes the new --out
    from jaxmtt.experiments import merge

    real, calls = merge.write_bytes, []

    def failing(path, data):
        calls.append(path)
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        real(path, data)

    monkeypatch.setattr(merge, "write_bytes", failing)
    assert main(["merge", str(template), "--out", str(tmp_path / "m2")]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert len(calls) == 2 and not (tmp_path / "m2").exists()


# ---------------------------------------------------------------------------------------------
# no traceback on any input: named errors, exit status 2
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--trials", str(2**70)], f"--trials {2**70}: allowed an integer in [1, 1000000]"),
        (["--seed", str(2**70)], f"--seed {2**70}: allowed an integer in [0, 4294967295]"),
        (["--seed", "-1"], "--seed -1: allowed an integer in [0, 4294967295] (trial keys"),
        (["--epochs", str(10**20)], "--epochs 100000000000000000000: sim.epochs = "),
        (["--workers", str(10**9)], "--workers 1000000000: allowed an integer in [1, 1024]"),
        (["--batch", str(10**9)], "--batch 1000000000: allowed an integer in [1, 4096]"),
        (["--max-hours", "nan"], "--max-hours nan: allowed a number in (0, 8784]"),
        (["--max-hours", "0"], "--max-hours 0.0: allowed a number in (0, 8784]"),
    ],
)
def test_run_options_out_of_range_are_named_errors(extra, needle, tmp_path, capsys):
    args = ["run", "--policy", "base", "--trials", "1", "--quiet", "--out", str(tmp_path / "o")]
    assert main([*args, *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and needle in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()  # refused before anything is written or compiled


@pytest.mark.parametrize(
    ("sim", "needle"),
    [
        ("dt = 1e308", "sim.dt = 1e+308 is out of range: allowed (0.0, 3600.0]"),
        (
            "steps_per_epoch = 10000\nepochs = 1000000",
            "sim.epochs = 1000000 times steps_per_epoch = 10000 is 10000000000 sensing steps",
        ),
    ],
)
def test_overflowing_scenarios_are_named_errors_before_compiling(sim, needle, tmp_path, capsys):
    f = tmp_path / "big.toml"
    f.write_text(f'name = "big"\nbase = "parking"\n[sim]\n{sim}\n')
    for cmd in (["scenario", "check", str(f)], ["run", "--scenario", str(f), "--trials", "1"]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {f}: ") and needle in err and "Traceback" not in err


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("line", "needle"),
    [
        ('{"trial": 1, "seconds": null}', "line 2: seconds = (none): expected a finite number"),
        ('{"trial": 1, "seconds": "abc"}', 'line 2: seconds = "abc": expected a finite number'),
        ('{"trial": -1, "seconds": 0.1}', "line 2: trial = -1: expected a trial index"),
        ('{"compile_s": true}', "line 2: compile_s = true: expected a finite number"),
    ],
)
def test_bad_timing_lines_are_named_errors(results, line, needle, capsys):
    log = results / "timings" / "base.jsonl"
    lines = log.read_text().splitlines()
    log.write_text("\n".join([lines[0], line, *lines[1:]]) + "\n")
    capsys.readouterr()
    for cmd in (["report", str(results)], [*RUN, "--trials", "3", "--out", str(results)]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert f"error: {log} {needle}" in err and "delete the line" in err, err
    # a killed writer's unterminated line is not an error, and the next append starts a new line
    log.write_text("\n".join(lines) + '\n{"trial": 2, "sec')
    assert main([*RUN, "--trials", "4", "--out", str(results)]) == 0
    assert main(["report", str(results)]) == 0
    assert log.read_text().splitlines()[len(lines)] == '{"trial": 2, "sec'


@pytest.mark.jitted
def test_garbage_config_json_is_named(results, capsys):
    (results / "config.json").write_text("{not json")
    capsys.readouterr()
    assert main([*RUN, "--trials", "3", "--out", str(results)]) == 2
    err = capsys.readouterr().err
    assert "a config.json that is not valid JSON" in err and "(None" not in err
    for cmd in (["report", str(results)], ["verify", str(results)]):
        assert main(cmd) == 2
        assert "config.json: is not valid JSON" in capsys.readouterr().err
    (results / "config.json").write_text('{"config_hash": 5, "seed": 3, "config": {}}')
    assert main(["report", str(results)]) == 2
    assert "config_hash = 5 is not a SHA-256 hex digest" in capsys.readouterr().err


@pytest.mark.jitted
def test_garbage_summary_is_named_and_a_hand_edited_one_still_reports(results, capsys):
    summary = results / "summary.json"
    doc = _strict(summary.read_text())
    summary.write_text("[1, 2]")
    assert main(["report", str(results)]) == 2
    assert f"{summary}: holds a JSON list, not an object; delete it" in capsys.readouterr().err
    summary.write_text(json.dumps({**doc, "machine": "x", "wall_s": "y", "execution": 3}))
    assert main(["report", str(results)]) == 0
    assert "Total wall time: unknown" in capsys.readouterr().out


# ---------------------------------------------------------------------------------------------
# standard JSON
# ---------------------------------------------------------------------------------------------


def test_json_safe_writes_null_for_undefined_values():
    doc = {"a": float("nan"), "b": [1.0, float("inf")], "c": np.float32(2.5), "d": np.array([1])}
    assert _strict(dumps_json(doc)) == {"a": None, "b": [1.0, None], "c": 2.5, "d": [1]}
    assert json_safe((1, float("-inf"))) == [1, None]


@pytest.mark.jitted
def test_every_json_written_is_standard_even_for_one_trial(template, tmp_path, capsys):
    out = tmp_path / "one"
    assert main([*RUN, "--trials", "1", "--out", str(out)]) == 0
    summary = _strict((out / "summary.json").read_text())
    pol = summary["policies"]["base"]
    assert pol["trials"] == 1 and pol["ospa_ci95"] == [None] * 4  # undefined for one trial
    assert main(["merge", str(out), str(template), "--out", str(tmp_path / "m")]) == 0
    capsys.readouterr()
    assert main(["scenario", "check", "parking", "--format", "json"]) == 0
    docs = [capsys.readouterr().out]
    for root in (out, tmp_path / "m"):
        docs += [(root / n).read_text() for n in ("summary.json", "config.json")]
        docs += (root / MANIFEST_NAME).read_text().splitlines()
        docs += (root / "timings" / "base.jsonl").read_text().splitlines()
    for d in docs:
        _strict(d)
    from jaxmtt.experiments.report import report_markdown
    from jaxmtt.experiments.results import load_results

    assert "n/a" not in report_markdown(load_results(out)).split("| base |")[1].split("|")[1]


# ---------------------------------------------------------------------------------------------
# size, time estimates, --max-hours
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_run_prints_its_size_and_estimates_and_stops_at_max_hours(template, tmp_path, capsys):
    out = tmp_path / "est"
    args = [a for a in RUN if a != "--quiet"]
    assert main([*args, "--trials", "3", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert (
        "run: 1 policy x 3 trials x 4 epochs of 5 sensing steps = 3 trials (3 to compute); "
        "3 agents, 4 targets, 8 track slots; about" in err
    )
    assert "base: first trial" in err and "per file, 2 more of 3 in about" in err
    # 5000 trials of ~5-10 ms (4 epochs) against a limit of 2 s: the estimate after the first
    # trial exceeds it, so the run stops at once (exit 3), its trials saved
    out2 = tmp_path / "limited"
    limit = ["--max-hours", str(2 / 3600)]
    assert main([*RUN, "--trials", "5000", *limit, "--out", str(out2)]) == 3
    err = capsys.readouterr().err
    assert "stopped: --max-hours 0.000555556: the run would take about" in err
    assert "Finished trials are saved" in err
    saved = _trials(out2)
    assert 1 <= len(saved) < 5 and all(
        saved[n] == _trials(template)[n] for n in saved if n in _trials(template)
    )
    assert main([*RUN, "--trials", "5", "--out", str(out2)]) == 0  # resumes
    assert len(_trials(out2)) == 5
    assert _strict((out2 / "summary.json").read_text())["policies"]["base"]["resumed_trials"] >= 1


@pytest.mark.jitted
def test_trial_size_estimate_matches_the_layout():
    import dataclasses

    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.experiments.executor import estimate_trial_bytes, trial_layout

    sc = builtin("parking")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=4))
    layout = trial_layout(sc, "base", 3)
    exact = sum(int(np.prod(s)) * np.dtype(d).itemsize for s, d in layout.values())
    assert abs(estimate_trial_bytes(sc) - exact) <= 0.05 * exact


# ---------------------------------------------------------------------------------------------
# the tracker fidelity is accepted where a run starts; only its unsupported combination is refused
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_tracker_fidelity_is_accepted_by_check_and_run(tmp_path, capsys):
    """``planner.fidelity = "tracker"`` passes ``scenario check --strict`` and ``jaxmtt run``
    plans with it; central fusion with it is refused by name before anything compiles. Would
    catch: a refusal left in a loader or in ``make_policy``, a run path that drops the scan
    keys."""
    f = tmp_path / "tr.toml"
    body = 'name = "tr"\nbase = "parking"\n[planner]\nfidelity = "tracker"\nsamples = 4\n'
    f.write_text(body + "horizon = 2\npopulation = 4\ngenerations = 2\n")
    assert main(["scenario", "check", "--strict", str(f)]) == 0
    out = tmp_path / "o"
    args = ["run", "--scenario", str(f), "--policy", "greedy", "--trials", "1", "--epochs", "3"]
    assert main([*args, "--quiet", "--out", str(out)]) == 0
    res = np.load(out / "trials" / "greedy" / "00000.npz")
    assert np.all(np.isfinite(res["control"])) and np.any(res["control"][-1] != 0)
    capsys.readouterr()
    bad = tmp_path / "central.toml"
    bad.write_text(body + 'rollout_fusion = "central"\n')
    assert main(["scenario", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "planner.rollout_fusion = 'central' needs fidelity = 'information'" in err


def test_enormous_trials_are_warned_about(monkeypatch):
    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.experiments import run

    assert run._memory_warning(builtin("parking"), 2) is None
    monkeypatch.setattr(run, "estimate_trial_bytes", lambda sc: 10**15)
    msg = run._memory_warning(builtin("parking"), 2)
    assert msg.startswith("each trial's results take about 1e+06 GB in memory (2 at a time)")
    assert "fewer sim.epochs" in msg
