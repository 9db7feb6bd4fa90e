"""Extension points (docs/extending.md): custom policies by name or import path, the notebook
that executes the page, and the helpers that need no compile.

The page's code runs in `notebooks/build_your_own_policy.ipynb` (executed by
`tests/test_notebooks.py`); a custom policy runs through `jaxmtt run/report/plot/merge/verify`
in `tests/test_plots.py`.
"""

import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.planning import policies
from jaxmtt.planning.policies import make_policy, register_policy, resolve_policy
from jaxmtt.sim.replay import pad_scans, state_at

ROOT = Path(__file__).resolve().parents[1]


def test_the_notebook_is_the_extending_page():
    nbformat = pytest.importorskip("nbformat")
    page = (ROOT / "docs" / "extending.md").read_text()
    blocks = [b.rstrip("\n") for b in re.findall(r"```python\n(.*?)```", page, re.S)]
    book = nbformat.read(ROOT / "notebooks" / "build_your_own_policy.ipynb", as_version=4)
    code = [c.source.rstrip("\n") for c in book.cells if c.cell_type == "code"]
    assert code[0] == "%matplotlib inline"  # the notebook's only addition: figures inline
    code = code[1:]
    assert code == blocks and len(blocks) >= 8
    # every section of the page is in the notebook
    headings = re.findall(r"^## .*$", page, re.M)
    text = "\n".join(c.source for c in book.cells if c.cell_type == "markdown")
    assert headings and all(h in text for h in headings)


def test_help_lists_the_builtin_policies():
    from jaxmtt.cli.common import POLICY_NAMES_HELP

    assert POLICY_NAMES_HELP == policies.POLICY_NAMES


def _decide(key, state, params):
    return jnp.zeros_like(state.agents.pos)


def _factory(scenario):
    n = len(scenario.agents)
    return lambda key, state, params: jnp.ones((n, 2))


def test_custom_policies_by_registered_name_and_import_path(monkeypatch, tmp_path):
    sc = builtin("parking")
    monkeypatch.setattr(policies, "_REGISTERED", {})
    register_policy("zero", _decide)
    register_policy("ones", _factory)
    assert make_policy("zero", sc) is _decide  # a decision function is used as it is
    assert make_policy("ones", sc)(None, None, None).shape == (3, 2)  # a factory is called
    (tmp_path / "my_policies_xyz.py").write_text(
        "def fly(key, state, params):\n    return state\n\n"
        "def make(scenario):\n    return fly\n\nNOT_CALLABLE = 3\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert make_policy("my_policies_xyz:fly", sc).__name__ == "fly"
    assert make_policy("my_policies_xyz:make", sc).__name__ == "fly"
    for name, why in [
        ("my_policies_xyz:nope", "no attribute 'nope'"),
        ("my_policies_xyz:NOT_CALLABLE", "not callable"),
        ("no_such_module_xyz:f", "cannot import module"),
        ("unknown", "package.module:function"),
    ]:
        with pytest.raises(ValueError, match=re.escape(why)):
            resolve_policy(name)
    for bad in ("base", "a,b", "x/y", ""):
        with pytest.raises(ValueError, match="policy name"):
            register_policy(bad, _decide)
    with pytest.raises(ValueError, match="registered \\['ones', 'zero'\\]"):
        make_policy("unknown", sc)


def test_pad_scans_and_state_at_indexing():
    z, valid = pad_scans([np.ones((2, 2)), np.zeros((0, 2)), [[3.0, 4.0]]], 3)
    assert z.shape == (3, 3, 2) and valid.tolist() == [
        [True, True, False],
        [False, False, False],
        [True, False, False],
    ]
    assert z[2, 0].tolist() == [3.0, 4.0] and z[1].sum() == 0
    with pytest.raises(ValueError, match="max_meas = 1"):
        pad_scans([np.ones((2, 2))], 1)
    # a hand-made trial: E = 2 epochs of 3 steps, n = 2 agents, T = 2 slots
    E, m, n, T = 2, 3, 2, 2
    S = E * m + 1
    arrays = {
        "agent_pos": np.arange(S * n * 2, dtype=np.float32).reshape(S, n, 2),
        "agent_theta": np.arange(S * n, dtype=np.float32).reshape(S, n),
        "control": np.arange(E * n * 2, dtype=np.float32).reshape(E, n, 2),
        "tracks_mean": np.zeros((E, n, T, 4), np.float32),
        "tracks_cov": np.zeros((E, n, T, 4, 4), np.float32),
        "tracks_status": np.zeros((E, n, T), np.int32),
        "tracks_history": np.zeros((E, n, T, 3), bool),
        "tracks_n_counted": np.zeros((E, n, T), np.int32),
        "tracks_label": np.array([[[0, 2], [1, -1]], [[0, 5], [1, 7]]], np.int32),
    }
    st = state_at(arrays, 1)
    assert np.array_equal(st.agents.pos, arrays["agent_pos"][2 * m])  # the epoch's last instant
    assert np.array_equal(st.agents.theta, arrays["agent_theta"][2 * m])
    assert np.array_equal(st.control, arrays["control"][1])
    assert np.array_equal(st.tables.label, arrays["tracks_label"][1])
    # label = counter * n + agent: the next counter is past label 7 = 3 * 2 + 1
    assert st.next_label.tolist() == [4, 4]
    assert np.array_equal(state_at(arrays, -2).agents.pos, arrays["agent_pos"][m])
    with pytest.raises(ValueError, match="epochs 0 .. 1"):
        state_at(arrays, 2)
    with pytest.raises(ValueError, match="tracks_label"):
        state_at({k: v for k, v in arrays.items() if k != "tracks_label"}, 0)
