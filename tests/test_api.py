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
