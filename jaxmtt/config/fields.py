"""Declarative settings: one line per field gives its check, its TOML type and its doc.

A configuration section is a frozen dataclass decorated with :func:`section`; each field is a
:func:`setting` that names its default, its range or choices and its doc, in the manner of
Stone Soup's ``Property(default=, doc=)``. From these declarations :func:`section` generates

* ``__post_init__``: every field checked and normalised in declaration order (numbers typed
  ``float`` stored as Python floats, so equal configurations compare and hash equally), then the
  section's own cross-field rules (its ``_check`` method, if any);
* ``to_dict``: the fields as a JSON-ready dictionary (tuples become lists), unless the section
  writes its own;
* the ``Attributes:`` section of the class docstring, each field's doc followed by what it
  allows, so the documented range is the checked one;
* :func:`rules` / :func:`settings_reference`: the same facts for the TOML loader and for
  ``docs/settings.md`` (generated, and tested to be up to date).

A field whose value is structured (a matrix, a list of rows) declares ``kind="custom"`` with its
doc and ``allows`` text, and its section's ``_check`` validates it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from typing import Any

import numpy as np

from jaxmtt.config.checks import check_bool, check_choice, check_number, plain

__all__ = ["Rule", "check_field", "rules", "section", "setting", "settings_reference"]

_KINDS = ("float", "int", "bool", "choice", "custom")


@dataclass(frozen=True)
class Rule:
    """What one field accepts (the declaration behind :func:`setting`).

    Attributes:
        kind: ``"float"``, ``"int"``, ``"bool"``, ``"choice"`` or ``"custom"`` (checked by the
            section's ``_check``).
        doc: What the field means (no range: :meth:`allowed` adds it).
        lo: Lower bound of a number, or None.
        hi: Upper bound of a number, or None.
        lo_open: Whether ``lo`` itself is excluded.
        hi_open: Whether ``hi`` itself is excluded.
        choices: The allowed strings of a ``"choice"``.
        optional: Whether ``None`` is allowed (it means "resolved from other fields").
        allows: Text of what is allowed, replacing the generated one (``"custom"`` fields, or a
            bound that depends on another field).
    """

    kind: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False
    allows: str | None = None

    def check(self, owner: str, name: str, value: Any) -> Any:
        """Check ``value`` and return it normalised (raises :class:`ConfigError`)."""
        if value is None and self.optional:
            return None
        if self.kind in ("float", "int"):
            integer = self.kind == "int"
            bounds = {"lo": self.lo, "hi": self.hi, "lo_open": self.lo_open}
            check_number(owner, name, value, hi_open=self.hi_open, integer=integer, **bounds)
            return value if integer else float(value)
        if self.kind == "bool":
            return check_bool(owner, name, value)
        if self.kind == "choice":
            check_choice(owner, name, value, self.choices)
        return value

    def allowed(self) -> str:
        """What the field allows, in words (``"in (0.0, 1.0]"``, ``'"exact" or "lbp"'``)."""
        if self.allows is not None:
            return self.allows
        if self.kind == "choice":
            *head, last = (f'"{c}"' for c in self.choices)
            return f"{', '.join(head)} or {last}" if head else last
        if self.kind == "bool":
            return "true or false"
        if self.kind in ("float", "int"):
            left = "(" if self.lo_open or self.lo is None else "["
            right = ")" if self.hi_open or self.hi is None else "]"
            integer = self.kind == "int"
            lo = "-inf" if self.lo is None else _num(self.lo, integer)
            hi = "inf" if self.hi is None else _num(self.hi, integer)
            what = "integer in " if self.kind == "int" else "in "
            return f"{what}{left}{lo}, {hi}{right}"
        return ""

    @property
    def toml_type(self) -> str:
        """The TOML value type: ``"number"``, ``"integer"``, ``"boolean"``, ``"string"``, ...."""
        return {"float": "number", "int": "integer", "bool": "boolean", "choice": "string"}.get(
            self.kind, "custom"
        )


def _num(x: float, integer: bool = False) -> str:
    """A bound as docs write it: ``0``, ``1000``, ``1e6``, ``2147483647``, ``0.999``.

    An integer field's bound is written in full (``100000``: TOML reads ``1e5`` as a float).
    """
    if integer:
        return str(int(x))
    if float(x).is_integer():
        k = int(x)
        exp = len(str(abs(k))) - 1
        if abs(k) >= 100_000 and abs(k) == 10**exp:
            return f"{'-' if k < 0 else ''}1e{exp}"
        return str(k)
    return repr(float(x))


def setting(
    default: Any = MISSING,
    *,
    doc: str,
    kind: str | None = None,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple[str, ...] = (),
    optional: bool = False,
    allows: str | None = None,
    default_factory: Callable[[], Any] | None = None,
) -> Any:
    """Declare a configuration field (a :func:`dataclasses.field` carrying its :class:`Rule`).

    Args:
        default: The default value (left out: a required field).
        doc: What the field means.
        kind: ``"float"``, ``"int"``, ``"bool"``, ``"choice"`` or ``"custom"``; inferred when
            left out: ``"choice"`` with ``choices``, else from the default's type.
        lo: Lower bound of a number.
        hi: Upper bound of a number.
        lo_open: Exclude ``lo``.
        hi_open: Exclude ``hi``.
        choices: The allowed strings.
        optional: Allow ``None``.
        allows: What is allowed, in words, replacing the generated text.
        default_factory: A factory instead of ``default`` (mutable or nested defaults).

    Returns:
        The dataclass field.
    """
    if kind is None:
        if choices:
            kind = "choice"
        elif isinstance(default, bool):
            kind = "bool"
        elif isinstance(default, int) and default is not None:
            kind = "int"
        elif isinstance(default, float):
            kind = "float"
        else:
            kind = "custom"
    if kind not in _KINDS:
        raise ValueError(f"setting kind must be one of {_KINDS}, got {kind!r}")
    rule = Rule(kind, doc, lo, hi, lo_open, hi_open, tuple(choices), optional, allows)
    extra = {} if default_factory is None else {"default_factory": default_factory}
    if default is not MISSING:
        extra["default"] = default
    return dataclasses.field(metadata={"rule": rule}, **extra)


def _post_init(self: Any) -> None:
    owner = type(self)._owner
    for f in fields(self):
        rule = f.metadata.get("rule")
        if rule is not None:
            object.__setattr__(self, f.name, rule.check(owner, f.name, getattr(self, f.name)))
    check = getattr(self, "_check", None)
    if check is not None:
        check()


def _to_dict(self: Any) -> dict[str, Any]:
    """Fields as a JSON-ready dictionary (tuples become lists)."""
    return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


def _attributes_doc(cls: type) -> str:
    lines = ["Attributes:"]
    for f in fields(cls):
        rule = f.metadata.get("rule")
        if rule is None:
            continue
        allowed = rule.allowed()
        text = f"{rule.doc} Allowed: {allowed}." if allowed else rule.doc
        if rule.optional and "None" not in text:
            text += " ``None``: resolved (see above)."
        lines.append(f"    {f.name}: {text}")
    return "\n".join(lines)


def section(owner: str) -> Callable[[type], type]:
    """Class decorator: a frozen, validated configuration section named ``owner``.

    ``owner`` starts the field paths of the section's errors (``"tracker"`` gives
    ``tracker.p_d = ...``; ``""`` for the top level).
    """

    def wrap(cls: type) -> type:
        cls._owner = owner
        cls.__post_init__ = _post_init
        if "to_dict" not in cls.__dict__:
            cls.to_dict = _to_dict
        out = dataclass(frozen=True)(cls)
        out.__doc__ = (out.__doc__ or "").rstrip() + "\n\n" + _attributes_doc(out) + "\n"
        return out

    return wrap


def rules(cls: type) -> dict[str, Rule]:
    """The declared :class:`Rule` of each field of a :func:`section` class, in order."""
    return {f.name: f.metadata["rule"] for f in fields(cls) if "rule" in f.metadata}


def check_field(cls: type, name: str, value: Any, *, owner: str) -> Any:
    """Check a raw value against the declared rule of ``cls.name`` (a kernel called directly).

    The kernels that take a configuration value as a Python number (``filters/jpda.py``,
    ``consensus/fusion.py``, ``consensus/graph.py``) check it with the field's own declaration,
    so its range is written once. An array (a scenario's number passed as data,
    :mod:`jaxmtt.numbers`, or a tracer) passes through: the configuration checked it.

    Args:
        cls: The :func:`section` class declaring the field.
        name: The field.
        value: The value.
        owner: What the message names as the owner (``"jpda"`` gives ``jpda.p_d = ...``).

    Returns:
        The value, normalised as the section stores it.

    Raises:
        ConfigError: The value is outside the declared range or choices.
    """
    if hasattr(value, "aval"):  # a JAX array or a tracer
        return value
    if isinstance(value, np.ndarray | np.generic):
        if value.ndim > 0:  # numbers as data, batched
            return value
        value = value.item()  # a numpy scalar or a 0-d array (jaxmtt.numbers.fill): a number
    return rules(cls)[name].check(owner, name, value)


def _default(f: dataclasses.Field) -> str:
    if f.default is not MISSING:
        v = f.default
    elif f.default_factory is not MISSING:
        v = f.default_factory()
        if dataclasses.is_dataclass(v):
            return "(table)"
    else:
        return "required"
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "(none)"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float) and math.isfinite(v):
        return repr(v)
    return str(list(plain(v)) if isinstance(v, tuple) else v)


def _markdown(text: str) -> str:
    """A docstring fragment as Markdown: ``x`` -> `x`, :role:`x` -> `x`, one line, pipes escaped."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"`\1`", " ".join(text.split()))
    return text.replace("``", "`").replace("|", "\\|")


def _rows(cls: type) -> list[str]:
    out = []
    for f in fields(cls):
        rule = f.metadata.get("rule")
        if rule is None:
            continue
        nested = f.default_factory() if f.default_factory is not MISSING else None
        if nested is not None and hasattr(type(nested), "_owner"):
            out += _rows(type(nested))  # written flat in the table (an agent's camera)
            continue
        allowed, doc = _markdown(rule.allowed()), _markdown(rule.doc)
        out.append(f"| `{f.name}` | `{_default(f)}` | {allowed} | {doc} |")
    return out


def settings_reference(tables: dict[str, type]) -> str:
    """A Markdown reference of every declared field: table, key, default, allowed, meaning.

    Args:
        tables: TOML table name (as written in a scenario file) -> :func:`section` class.

    Returns:
        The Markdown text (``docs/settings.md`` is this text).
    """
    out = []
    for table, cls in tables.items():
        out += [f"## `{table}`", "", "| key | default | allowed | meaning |", "|---|---|---|---|"]
        out += [*_rows(cls), ""]
    return "\n".join(out)
