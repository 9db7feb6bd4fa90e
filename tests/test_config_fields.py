"""The declarative configuration layer: one declaration per field is its check, its docs and
its TOML type (``jaxmtt/config/fields.py``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

import jaxmtt.config as config
from jaxmtt.config import ConfigError, rules, section, setting
from jaxmtt.config.toml_io import flat_keys

ROOT = Path(__file__).resolve().parents[1]

#: Required fields of the sections that have some, for building a valid instance.
REQUIRED = {
    config.AgentConfig: {"start": (0.0, 0.0)},
    config.RouteConfig: {"start": (0.0, 0.0), "end": (1.0, 0.0)},
}
SECTIONS = sorted({*config.TABLES.values(), config.SensorConfig}, key=lambda c: c.__name__)


def _numeric_cases():
    for cls in SECTIONS:
        for name, rule in rules(cls).items():
            if rule.kind in ("float", "int") and rule.allows is None:
                yield pytest.param(cls, name, rule, id=f"{cls.__name__}.{name}")


def _build(cls, **kw):
    return cls(**{**REQUIRED.get(cls, {}), **kw})


@pytest.mark.parametrize(("cls", "name", "rule"), list(_numeric_cases()))
def test_the_documented_range_is_the_checked_range(cls, name, rule):
    """Each bound, as the docs print it, is where the check starts refusing: the bound itself
    is accepted unless the interval is open there, a step beyond it is refused with the field's
    path and the documented interval."""
    owner = cls._owner
    step = 1 if rule.kind == "int" else max(1e-6, 1e-9 * abs(rule.hi or rule.lo or 1.0))
    for bound, is_open, sign in ((rule.lo, rule.lo_open, -1), (rule.hi, rule.hi_open, 1)):
        if bound is None:
            continue
        value = int(bound) if rule.kind == "int" else float(bound)
        if is_open:
            with pytest.raises(ConfigError, match=rf"^{owner}\.{name} = "):
                _build(cls, **{name: value})
        else:
            try:
                _build(cls, **{name: value})
            except ConfigError as exc:  # only a cross-field rule of another field may refuse
                assert exc.path != (name,) or "out of range" not in str(exc), exc
        outside = value + sign * step
        with pytest.raises(ConfigError) as info:
            _build(cls, **{name: outside})
        assert str(info.value).startswith(f"{owner}.{name} = ")
        shown = rule.allowed().removeprefix("integer ").removeprefix("in ")
        lo_txt, hi_txt = (t.strip("[]() ") for t in shown.split(","))
        assert f"{float(lo_txt):g}" == f"{rule.lo if rule.lo is not None else -1e999:g}"
        assert f"{float(hi_txt):g}" == f"{rule.hi if rule.hi is not None else 1e999:g}"


def test_choices_are_the_declared_tuples_and_the_message_lists_them():
    seen = 0
    for cls in SECTIONS:
        for name, rule in rules(cls).items():
            if rule.kind != "choice":
                continue
            seen += 1
            assert isinstance(rule.choices, tuple) and rule.choices
            assert rule.choices in {
                getattr(config, n)
                for n in config.choices.__all__
                if isinstance(getattr(config, n), tuple)
            }, name
            with pytest.raises(ConfigError) as info:
                _build(cls, **{name: "no-such-choice"})
            allowed = ", ".join(f'"{c}"' for c in rule.choices)
            assert str(info.value).endswith(f"choose one of {allowed}")
    assert seen >= 15


def test_the_kernels_branch_on_the_same_tuples():
    from jaxmtt.consensus import graph
    from jaxmtt.filters import jpda
    from jaxmtt.planning import base_policy, de

    assert graph.WEIGHT_KINDS is config.CONSENSUS_WEIGHTS
    assert de.STRATEGIES is config.DE_STRATEGIES
    assert base_policy.SIGNS is config.BASE_POLICY_SIGNS
    assert jpda.EXACT_HARD_LIMIT == config.EXACT_JPDA_MAX
    assert de.DESettings().population == config.PlannerConfig().population


def test_every_field_is_declared_documented_and_typed_for_toml():
    for cls in SECTIONS:
        declared = rules(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        assert list(declared) == names, cls.__name__
        for name in names:
            assert f"    {name}: " in cls.__doc__, (cls.__name__, name)
            assert declared[name].doc.strip()
        keys = flat_keys(cls)
        for name, rule in declared.items():
            if rule.kind in ("float", "int", "bool"):
                assert keys[name].desc != "any value", (cls.__name__, name)


def test_numbers_are_stored_as_floats_and_to_dict_gives_plain_lists():
    t = config.TrackerConfig(
        p_d=1, birth_cov=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    )
    assert type(t.p_d) is float and t == config.TrackerConfig(p_d=1.0, birth_cov=t.birth_cov)
    assert hash(t) == hash(config.TrackerConfig(p_d=1.0, birth_cov=t.birth_cov))
    d = t.to_dict()
    assert d["birth_cov"][0] == [1.0, 0.0, 0.0, 0.0] and isinstance(d["birth_cov"], list)
    assert set(d) == {f.name for f in dataclasses.fields(t)}


def test_settings_reference_is_up_to_date():
    page = (ROOT / "docs" / "settings.md").read_text()
    assert page == config.settings_markdown(), (
        "docs/settings.md differs from the declarations: regenerate it (command at its top)"
    )
    for table, cls in config.TABLES.items():
        assert f"## `{table}`" in page
        for name in rules(cls):
            if name != "sensor":  # an agent's camera is written flat: fov, alpha, r0
                assert f"| `{name}` |" in page, (table, name)


def test_a_new_section_gets_checks_docs_and_to_dict_from_its_declarations():
    @section("demo")
    class Demo:
        """A demo section."""

        gain: float = setting(1.0, doc="A gain.", lo=0.0, lo_open=True, hi=10.0)
        mode: str = setting("a", doc="A mode.", choices=("a", "b"))
        on: bool = setting(True, doc="A switch.")
        count: int | None = setting(None, kind="int", optional=True, doc="A count.", lo=1, hi=5)

        def _check(self):
            if self.mode == "b" and self.count is None:
                raise ConfigError("demo", "count", ' is required with mode = "b"')

    d = Demo(gain=2)
    assert d.gain == 2.0 and type(d.gain) is float
    assert d.to_dict() == {"gain": 2.0, "mode": "a", "on": True, "count": None}
    assert "gain: A gain. Allowed: in (0, 10]." in Demo.__doc__
    assert 'mode: A mode. Allowed: "a" or "b".' in Demo.__doc__
    with pytest.raises(
        ConfigError, match=r"^demo\.gain = 0\.0 is out of range: allowed \(0\.0, 10\.0\]"
    ):
        Demo(gain=0.0)
    with pytest.raises(ConfigError, match=r"^demo\.on must be a boolean"):
        Demo(on=1)
    with pytest.raises(ConfigError, match=r"^demo\.count must be an integer in \[1, 5\]"):
        Demo(count=2.5)
    with pytest.raises(ConfigError, match=r'^demo\.count is required with mode = "b"'):
        Demo(mode="b")
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.gain = 3.0
    with pytest.raises(ValueError, match="setting kind"):
        setting(1, doc="x", kind="complex")


def test_kernels_check_python_and_numpy_numbers_and_pass_arrays_through():
    """``check_field`` (the kernels' check of a raw configuration value): Python and numpy
    scalars and 0-d arrays (``jaxmtt.numbers.fill`` gives those) are checked by the declaration;
    arrays (numbers as data, batched, or JAX arrays and tracers) pass through unchecked."""
    import jax.numpy as jnp
    import numpy as np

    from jaxmtt.config import check_field
    from jaxmtt.filters import jpda

    tc = config.TrackerConfig
    for ok in (0.999, np.float32(0.999), np.float64(0.999), np.array(0.999)):
        assert check_field(tc, "p_g", ok, owner="jpda") == pytest.approx(0.999)
        assert jpda.gate_threshold(ok) == pytest.approx(-2.0 * np.log1p(-0.999), rel=1e-4)
    assert check_field(config.ConsensusConfig, "iterations", np.int64(5), owner="c") == 5
    for bad in (1.0, np.float32(1.5), np.array(0.0), True, "0.5"):
        with pytest.raises(ConfigError, match=r"^jpda\.p_g"):
            check_field(tc, "p_g", bad, owner="jpda")
    batched, traced = np.array([0.9, 2.0]), jnp.asarray(2.0)
    assert check_field(tc, "p_g", batched, owner="jpda") is batched
    assert check_field(tc, "p_g", traced, owner="jpda") is traced


def test_a_replayed_file_changed_at_the_same_path_is_a_new_truth(tmp_path):
    """Two configurations of one path compare equal; the truth caches key on the file's hash."""
    from jaxmtt.experiments.executor import trial_truth

    csv = tmp_path / "truth.csv"
    base = {
        "name": "r",
        "base": "parking",
        "truth": {"kind": "replay", "replay_file": str(csv)},
    }
    csv.write_text("t,target,x,y\n0,1,0,0\n40,1,40,0\n")
    a = config.scenario_from_dict(base)
    csv.write_text("t,target,x,y\n0,1,0,10\n40,1,40,10\n")
    b = config.scenario_from_dict(base)
    assert a.truth == b.truth and a.config_hash() != b.config_hash()
    ya = float(trial_truth(a, 0, 0).pos[3, 0, 1])
    yb = float(trial_truth(b, 0, 0).pos[3, 0, 1])
    assert (ya, yb) == (0.0, 10.0)
