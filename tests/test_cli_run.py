"""`jaxmtt run`: output layout, summary contents and bit-identical reruns."""

import json

import numpy as np
import pytest

from jaxmtt.cli import build_parser, main
from jaxmtt.cli.common import EXIT_INVALID
from jaxmtt.config.builtin_scenarios import builtin


@pytest.mark.jitted
def test_run_twice_gives_bit_identical_files(tmp_path, monkeypatch, capsys):
    from jaxmtt.experiments import executor

    monkeypatch.setenv("JAXMTT_CACHE_DIR", "off")
    # in this process (--workers 1): the second run reuses the compiled program, as a notebook
    args = ["run", "--scenario", "parking", "--policy", "base", "--trials", "2", "--epochs", "3"]
    args += ["--workers", "1"]
    compiles = len(executor.COMPILES)
    assert main([*args, "--seed", "4", "--out", str(tmp_path / "a"), "--quiet"]) == 0
    compiled_here = len(executor.COMPILES) > compiles  # not if an earlier test compiled it
    assert main([*args, "--seed", "4", "--out", str(tmp_path / "b"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "base: 2 trials" in out
    files_a = sorted((tmp_path / "a" / "trials" / "base").glob("*.npz"))
    assert [f.name for f in files_a] == ["00000.npz", "00001.npz"]
    for fa in files_a:
        fb = tmp_path / "b" / "trials" / "base" / fa.name
        assert fa.read_bytes() == fb.read_bytes()
    with np.load(files_a[0]) as z:
        assert z["ospa_fleet"].shape == (3,)
        assert z["ospa"].shape == (3, 3)
        assert z["agent_pos"].shape == (3 * 5 + 1, 3, 2)
        assert z["tracks_mean"].shape[:2] == (3, 3)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    pol = summary["policies"]["base"]
    assert pol["trials"] == 2 and len(pol["ospa_mean"]) == 3 and len(pol["ospa_ci95"]) == 3
    assert (pol["compile_s"] > 0) == compiled_here
    assert summary["config_hash"] and summary["config"]["sim"]["epochs"] == 3
    # no temporary files left behind
    assert not list((tmp_path / "a").rglob("*.tmp"))


def test_run_rejects_bad_arguments(tmp_path, capsys):
    assert main(["run", "--policy", "nope", "--trials", "1"]) == 2
    assert "policy" in capsys.readouterr().err
    assert main(["run", "--trials", "0"]) == 2
    assert "--trials" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nbase = "parking"\n[sim]\nepochs = 0\n')
    assert main(["run", "--scenario", str(bad), "--trials", "1"]) == 2
    assert "sim.epochs" in capsys.readouterr().err


def test_empty_out_and_a_repeated_policy_are_refused_before_anything_runs(
    tmp_path, monkeypatch, capsys
):
    """``--out ''`` (or blank) of every command and a policy given twice to ``run`` exit with
    status 2 and a message naming the option and the value, before any trace or compile and
    without writing into the current directory."""
    from jaxmtt.experiments import executor
    from jaxmtt.experiments.run import run_experiment

    def refuse(*a, **k):
        raise AssertionError("a program was traced or compiled")

    monkeypatch.setattr(executor, "trial_program", refuse)
    monkeypatch.setattr(executor, "_compiled", refuse)
    monkeypatch.chdir(tmp_path)
    for out in ("", "  "):
        for argv in (
            ["run", "--trials", "1", "--quiet"],
            ["merge", "a", "b"],
            ["report", "a"],
            ["plot", "a"],
            ["export", "a"],
        ):
            with pytest.raises(SystemExit) as exc:  # argparse refuses it and exits 2 itself
                build_parser().parse_args([*argv, "--out", out])
            assert exc.value.code == EXIT_INVALID, argv
            assert main([*argv, "--out", out]) == EXIT_INVALID, argv
            err = capsys.readouterr().err
            assert f"argument --out: {out!r} is {'blank' if out else 'empty'}" in err, err
    for policy, twice in [
        ("base,base", "base"),
        ("base, greedy ,base", "base"),
        ("greedy,greedy", "greedy"),
    ]:
        assert main(["run", "--policy", policy, "--trials", "1", "--quiet"]) == EXIT_INVALID
        err = capsys.readouterr().err
        assert f"--policy {policy!r}: policy {twice!r} is given twice" in err, err
    with pytest.raises(ValueError, match="policy 'base' is given twice"):  # the library too
        run_experiment(builtin("parking"), ["base", "base"], trials=1, seed=0, out=None)
    assert not list(tmp_path.iterdir())  # nothing written here


@pytest.mark.jitted
def test_rerun_resumes_and_other_config_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JAXMTT_CACHE_DIR", "off")
    out = tmp_path / "r"
    base = ["run", "--policy", "base", "--epochs", "3", "--out", str(out), "--quiet"]
    base += ["--workers", "1"]
    assert main([*base, "--trials", "2", "--seed", "4"]) == 0
    first = {f.name: f.stat().st_mtime_ns for f in (out / "trials" / "base").glob("*.npz")}
    assert sorted(first) == ["00000.npz", "00001.npz"]
    # the same command with more trials only computes the new one
    assert main([*base, "--trials", "3", "--seed", "4"]) == 0
    files = {f.name: f.stat().st_mtime_ns for f in (out / "trials" / "base").glob("*.npz")}
    assert sorted(files) == ["00000.npz", "00001.npz", "00002.npz"]
    assert all(files[k] == v for k, v in first.items())  # untouched
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policies"]["base"]["resumed_trials"] == 2
    assert summary["policies"]["base"]["trials"] == 3
    # a different configuration (seed) into the same directory is refused ...
    capsys.readouterr()
    assert main([*base, "--trials", "1", "--seed", "5"]) == 2
    assert "different configuration" in capsys.readouterr().err
    # ... unless --force, which replaces the old trials
    assert main([*base, "--trials", "1", "--seed", "5", "--force"]) == 0
    assert sorted(f.name for f in (out / "trials" / "base").glob("*.npz")) == ["00000.npz"]
