"""The notebooks run top to bottom on small settings (so they never rot)."""

from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _execute(name: str, tmp_path: Path) -> list:
    book = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        book,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    return book.cells


def _outputs(cells) -> list:
    return [o for c in cells if c.cell_type == "code" for o in c.get("outputs", [])]


@pytest.fixture
def small(monkeypatch, tmp_path, shared_cache):
    (tmp_path / "tmp").mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))  # the kernel's temporary directory
    # the notebooks compile the same functions (and test_experiments's programs)
    monkeypatch.setenv("JAXMTT_CACHE_DIR", str(shared_cache))
    monkeypatch.setenv("JAXMTT_NB_EPOCHS", "4")
    monkeypatch.setenv("JAXMTT_NB_POLICIES", "base,greedy")  # two policies: a comparison
    monkeypatch.setenv("JAXMTT_NB_TRIALS", "2")
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    return tmp_path


def test_quickstart_notebook_runs_and_draws(small, monkeypatch):
    monkeypatch.setenv("JAXMTT_NB_OUT", str(small / "quick"))
    outs = _outputs(_execute("quickstart.ipynb", small))
    assert not [o for o in outs if o.output_type == "error"]
    images = [o for o in outs if "image/png" in o.get("data", {})]
    assert len(images) == 1 + 2 + 1  # scenario, one trial per policy, OSPA
    assert sorted(p.name for p in (small / "quick" / "trials").iterdir()) == ["base", "greedy"]
    text = "".join(o.get("text", "") for o in outs)
    assert "mean fleet OSPA" in text
    assert not list((small / "tmp").glob("jaxmtt-*"))  # the notebook removed its folder


def test_paper_experiment_notebook_runs_small_experiment(small, monkeypatch):
    monkeypatch.setenv("JAXMTT_NB_RESULTS", str(small / "paper"))
    outs = _outputs(_execute("paper_experiment.ipynb", small))
    assert not [o for o in outs if o.output_type == "error"]
    assert len([o for o in outs if "image/png" in o.get("data", {})]) == 2
    md = [o["data"]["text/markdown"] for o in outs if "text/markdown" in o.get("data", {})]
    assert md and "| base | 2 |" in md[0] and "| greedy | 2 |" in md[0]
    assert len(list((small / "paper" / "trials" / "greedy").glob("*.npz"))) == 2


def test_build_your_own_policy_notebook_runs_the_extending_page(small):
    outs = _outputs(_execute("build_your_own_policy.ipynb", small))
    errors = [o for o in outs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue") if errors else None  # its asserts held
    text = "".join(o.get("text", "") for o in outs)
    assert "centroid: mean fleet OSPA" in text and "| centroid | 2 |" in text
    for line in ("UAV velocities:", "Q of base, hover, centroid:", "reference path:", "GOSPA"):
        assert line in text
    assert [o for o in outs if "image/png" in o.get("data", {})]  # the trial figure
    assert not list((small / "tmp").glob("jaxmtt-*"))  # the notebook removed its folder


@pytest.mark.parametrize("name", ["quickstart", "paper_experiment", "build_your_own_policy"])
def test_stored_notebooks_show_their_outputs(name):
    path = NOTEBOOKS / f"{name}.ipynb"
    book = nbformat.read(path, as_version=4)
    outs = _outputs(book.cells)
    assert [o for o in outs if "image/png" in o.get("data", {})], "no stored figure"
    assert not [o for o in outs if o.output_type == "error"]
    assert all(c.get("execution_count") for c in book.cells if c.cell_type == "code")
    assert path.stat().st_size < 1_000_000
    text = path.read_text()
    assert "/work/" not in text and "/home/" not in text and "/tmp/" not in text  # no machine paths
