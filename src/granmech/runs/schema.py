"""The declared keys of granmech's TOML files and their one validator.

A key (:class:`Key`) is declared once -- its type, its range (an :class:`Interval` with
open or closed ends), its unit, its default and a one-line description -- and
:func:`check_value` checks a value against it with a one-line message that names the
key, the allowed values and the value given.  The run configuration
(:mod:`granmech.runs.config`), the loading path (:mod:`granmech.runs.loading`, whose
dataclass fields carry their keys' metadata) and the sweep files (:mod:`granmech.ensembles.sweep`)
are declared with it.  Imports only :mod:`granmech.errors`.
"""

from __future__ import annotations

import difflib
import json
import math
import numbers
import re
from dataclasses import MISSING, dataclass

from ..errors import GranmechError

#: the value types of keys
KINDS = ("number", "integer", "boolean", "choice", "path", "methods")


class _Required:
    """The default of a key that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED = _Required()


@dataclass(frozen=True)
class Interval:
    """An interval of the real line, ``(low, high]`` and the like.

    Parameters
    ----------
    low, high : float
        The ends (``-inf``/``inf`` for none).
    low_closed, high_closed : bool
        Whether the end belongs to the interval; a closed infinite end admits ``inf``.
    text : str
        How it is written (as declared: ``"(0, 1e-2]"``).
    """

    low: float
    high: float
    low_closed: bool
    high_closed: bool
    text: str

    @classmethod
    def parse(cls, text: str) -> Interval:
        """``"(0, 1e-2]"`` → Interval(0, 0.01, False, True)."""
        m = re.fullmatch(r"\s*([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])\s*", text)
        if m is None:
            raise ValueError(f"not an interval: {text!r}")
        return cls(float(m.group(2)), float(m.group(3)), m.group(1) == "[", m.group(4) == "]", text.strip())

    @classmethod
    def up_to(cls, high: float) -> Interval:
        """``(0, high]``."""
        return cls(0.0, high, False, True, f"(0, {_number(high)}]")

    def __contains__(self, x: float) -> bool:
        above = x >= self.low if self.low_closed else x > self.low
        below = x <= self.high if self.high_closed else x < self.high
        return bool(above and below)

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class Key:
    """One configuration key.

    Parameters
    ----------
    section, name : str
        Where it is: ``[section]`` ``name = ...``.
    kind : str
        One of :data:`KINDS`: ``number`` (an integer or a float), ``integer`` (a TOML
        integer), ``boolean``, ``choice`` (a string from ``choices``), ``path`` (a
        non-empty string), ``methods`` (a list of distinct names from ``choices``, or
        one name).
    doc : str
        What it is, one line.
    default : object
        Its value when absent; :data:`REQUIRED` when it must be given, ``None`` when it
        is one of alternatives (``packing.file`` / ``packing.preset``).
    range : Interval, optional
        The values a number or integer may take.
    unit : str
        SI unit (or what it counts) of a number or integer.
    choices : tuple of str
        The values of a ``choice`` or ``methods`` key.
    law : str, optional
        For ``[law]`` keys: the law the parameter belongs to.
    note : str
        Appended to its error messages (what lifts a limit).
    """

    section: str
    name: str
    kind: str
    doc: str
    default: object = REQUIRED
    range: Interval | None = None
    unit: str = ""
    choices: tuple = ()
    law: str | None = None
    note: str = ""

    @property
    def path(self) -> str:
        """``section.name``."""
        return f"{self.section}.{self.name}"


def _key(section: str, name: str, kind: str, doc: str, default: object = REQUIRED, range: str | None = None,
         unit: str = "", choices: tuple = (), law: str | None = None, note: str = "") -> Key:
    return Key(section, name, kind, doc, default, Interval.parse(range) if range else None, unit, tuple(choices),
               law, note)


_BY_TYPE = {"float": "number", "int": "integer", "bool": "boolean", "str": "choice"}


def _field_key(f) -> Key:
    """The [loading] key of a CompressionPath field (from its metadata)."""
    meta = f.metadata
    type_name = getattr(f.type, "__name__", f.type)
    default = REQUIRED if f.default is MISSING and f.default_factory is MISSING else f.default
    return Key("loading", f.name, _BY_TYPE[type_name], meta["doc"], default,
               Interval.parse(meta["range"]) if "range" in meta else None, meta.get("unit", ""),
               tuple(meta.get("choices", ())))


#: the strain increments of control = "strain" (without allow_large_increment)
STRAIN_INCREMENTS = Interval.parse("(0, 1e-2]")


# ---------------------------------------------------------------- messages
def _number(x: float) -> str:
    return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:.6g}"


def show_value(value: object, depth: int = 0) -> str:
    """A value as TOML would write it, on one line and short."""
    if depth > 2:
        return "..."
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value)  # escapes every control character: one line
    elif isinstance(value, numbers.Integral):
        bits = abs(int(value)).bit_length()  # (str() refuses integers of more than 4300 digits)
        text = str(int(value)) if bits <= 128 else f"an integer of about {int(bits * math.log10(2)) + 1} digits"
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, (list, tuple)):
        text = ("[" + ", ".join(show_value(v, depth + 1) for v in list(value)[:6])
                + (", ...]" if len(value) > 6 else "]"))
    elif isinstance(value, dict):
        items = list(value.items())[:6]
        text = "{" + ", ".join(f"{_name(k)} = {show_value(v, depth + 1)}" for k, v in items) + "}"
    else:
        iso = getattr(value, "isoformat", None)  # TOML dates and times
        text = iso() if callable(iso) else "None" if value is None else f"<{type(value).__name__}>"
    return text if len(text) <= 80 else text[:77] + "..."


def _name(name: object) -> str:
    """A key or section name, quoted where TOML would quote it."""
    if isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9_-]+", name):
        return name
    return show_value(str(name))


def _bad(where: str, problem: str, origin: str = "config: ") -> GranmechError:
    return GranmechError(f"{origin}{where}: {problem}")


def closest_name(name: object, candidates) -> str | None:
    """The candidate ``name`` is most likely a misspelling of (case aside), or None."""
    lower = {str(c).lower(): c for c in candidates}
    text = str(name).strip().lower()
    close = difflib.get_close_matches(text, list(lower), n=1, cutoff=0.6)
    if not close and len(text) >= 3:  # an abbreviation: tol, max_iter
        close = [c for c in lower if c.startswith(text)]
    return lower[close[0]] if close else None


def suggest_name(name: object, candidates, quote=str) -> str:
    close = closest_name(name, candidates)
    return f"did you mean {quote(close)}?" if close else f"use one of {', '.join(map(quote, candidates))}"


def _quoted(choices) -> str:
    return ", ".join(json.dumps(c) for c in choices)


def _expected(key: Key) -> str:
    """What a key's value must be, as in its error messages."""
    unit = f" ({key.unit})" if key.unit else ""
    if key.kind == "number":
        return f"a number in {key.range}{unit}"
    if key.kind == "integer":
        return f"an integer in {key.range}{unit}"
    if key.kind == "boolean":
        return "true or false"
    if key.kind == "choice":
        return f"one of {_quoted(key.choices)}"
    if key.kind == "path":
        return "a non-empty string (a path)"
    return f"a list of distinct names from {_quoted(key.choices)}"


# ---------------------------------------------------------------- the validator
def check_value(key: Key, value: object, origin: str = "config: ") -> object:
    """Check one value against its key; returns it normalised (floats for numbers).

    Raises
    ------
    GranmechError
        ``<origin><section.name>: must be <what>, got <value>``.
    """
    problem, hint = None, key.note
    if key.kind == "number":
        if isinstance(value, numbers.Real) and not isinstance(value, bool):
            try:
                x = float(value)
            except OverflowError:
                x = math.inf if value > 0 else -math.inf
            if x in key.range:  # (NaN is in no interval)
                return x
        problem = "must be " + _expected(key)
    elif key.kind == "integer":
        if isinstance(value, numbers.Integral) and not isinstance(value, bool) and int(value) in key.range:
            return int(value)
        problem = "must be " + _expected(key)
        if isinstance(value, float) and value.is_integer():
            hint = f"write it without a decimal point: {int(value)}"
    elif key.kind == "boolean":
        if isinstance(value, bool):
            return value
        problem = "must be " + _expected(key)
    elif key.kind == "choice":
        if isinstance(value, str) and value in key.choices:
            return value
        problem = "must be " + _expected(key)
        if isinstance(value, str) and closest_name(value, key.choices):
            hint = suggest_name(value, key.choices, json.dumps)
    elif key.kind == "path":
        if isinstance(value, str) and value and "\0" not in value:
            return value
        problem = "must be " + _expected(key)
    elif key.kind == "methods":
        names = [value] if isinstance(value, str) else value
        if isinstance(names, (list, tuple)) and names and all(isinstance(n, str) and n in key.choices
                                                               for n in names):
            if len(set(names)) == len(names):
                return tuple(names)
            twice = next(n for n in names if names.count(n) > 1)
            problem = f"must be {_expected(key)}: {json.dumps(twice)} is given twice"
        else:
            problem = "must be " + _expected(key)
    else:  # pragma: no cover - a declaration error
        raise AssertionError(f"unknown kind {key.kind!r} of {key.path}")
    raise _bad(key.path, f"{problem}, got {show_value(value)}" + (f"; {hint}" if hint else ""), origin)


def _missing(key: Key, origin: str = "config: ") -> GranmechError:
    return _bad(key.path, f"missing; give {_expected(key)}: {key.doc}", origin)
