"""Test configuration.

Numerical tests run under ``jax.disable_jit()`` (pure Python/numpy-speed execution of every
primitive, so that failures point at the line that computed them). Tests marked
``@pytest.mark.jitted`` run the compiled entry point instead and compare it with the unjitted
result. The ``x64`` fixture switches on double precision for the duration of one test.
"""

from __future__ import annotations

import jax
import pytest


@pytest.fixture(autouse=True)
def _jit_mode(request):
    if request.node.get_closest_marker("jitted") is not None:
        yield
    else:
        with jax.disable_jit():
            yield


@pytest.fixture
def x64():
    """Run the test body with float64 enabled (restored afterwards)."""
    with jax.enable_x64(True):
        yield
