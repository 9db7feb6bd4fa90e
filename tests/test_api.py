import subprocess
import sys

import jaxmtt


def test_public_names_resolve():
    for name in jaxmtt.__all__:
        assert getattr(jaxmtt, name) is not None


def test_import_is_lazy():
    code = "import sys, jaxmtt; jaxmtt.load_scenario('parking'); print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_names_a_new_user_reaches_for():
    import re

    from jaxmtt.planning import policies
    from jaxmtt.tracks import TrackTable, tracker_step
    from jaxmtt.types import TrackTable as Table

    assert TrackTable is Table and callable(tracker_step)
    # every ``name(...)`` the policies docstring shows exists (it once named a missing function)
    spans = re.findall(r"``(.+?)``", policies.__doc__)
    called = {n for span in spans for n in re.findall(r"(\w+)\(", span)} - {"jit", "decide"}
    assert "make_policy" in called and all(hasattr(policies, n) for n in called), called
    for name in ("register_policy", "state_at", "track_scans", "gospa_parts", "plan_inputs"):
        assert name in jaxmtt.__all__


def test_readme_library_example_uses_only_the_public_api():
    """The README's library example imports nothing but ``jaxmtt`` (and ``jax``), and every
    ``jaxmtt.<name>`` it uses is in ``jaxmtt.__all__`` (the example itself runs in
    ``tests/test_docs.py``)."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("## Library", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    imports = re.findall(r"^\s*(?:from|import)\s+([\w.]+)", block, flags=re.M)
    assert set(imports) == {"jax", "jaxmtt"}, imports
    used = set(re.findall(r"\bjaxmtt\.([A-Za-z]\w*)", block))
    assert used and used <= set(jaxmtt.__all__), used - set(jaxmtt.__all__)
