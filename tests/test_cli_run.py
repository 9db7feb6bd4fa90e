"""`jaxmtt run`: output layout, summary contents and bit-identical reruns."""

import json

import numpy as np
import pytest

from jaxmtt.cli import main


@pytest.mark.jitted
def test_run_twice_gives_bit_identical_files(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JAXMTT_CACHE_DIR", "off")
    args = ["run", "--scenario", "parking", "--policy", "base", "--trials", "2", "--epochs", "3"]
    assert main([*args, "--seed", "4", "--out", str(tmp_path / "a"), "--quiet"]) == 0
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
    assert (
        pol["compile_s"] > 0 and summary["config_hash"] and summary["config"]["sim"]["epochs"] == 3
    )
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
