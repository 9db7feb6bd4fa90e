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
