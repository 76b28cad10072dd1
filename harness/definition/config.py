"""Reading the harness's data files (systems, scenarios): typed keys and clear errors.

Every error names the file (or "command line"), the key and what is allowed, unknown
keys included.
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path


class ConfigError(ValueError):
    """A key of a system or scenario file is unknown or its value is not allowed.

    Attributes
    ----------
    source : str
        The file, or "command line".
    key : str
        The dotted key, e.g. "road.phase".
    allowed : str
        What the key accepts (for an unknown key: the known keys).
    """

    def __init__(self, source: str, key: str, problem: str, allowed: str):
        super().__init__(f"{source}: {key}: {problem}; allowed: {allowed}")
        self.source, self.key, self.allowed = source, key, allowed


def read_toml(path: Path) -> dict:
    """The TOML file's content; a syntax error, text that is not UTF-8 and arrays or
    tables nested deeper than the parser's recursion can go name the file."""
    try:
        with open(path, "rb") as f:
            return toml_loads(f.read().decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(str(path), "(file)", f"not UTF-8 text (byte {e.object[e.start]:#04x} at offset "
                          f"{e.start})", "TOML 1.0, which is UTF-8") from None
    except ValueError as e:
        raise ConfigError(str(path), "(file)", str(e), "TOML 1.0") from None


def toml_loads(text: str) -> dict:
    """`tomllib.loads` of ``text``.

    Raises
    ------
    ValueError
        "not valid TOML (...)" for a syntax error; "nested too deeply ..." where tomllib,
        which parses arrays and inline tables recursively, would exceed Python's
        recursion limit (a RecursionError, hundreds of levels deep).
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"not valid TOML ({e})") from None
    except RecursionError:
        raise ValueError("arrays or inline tables nested too deeply to be read (a RecursionError)") from None


class Table:
    """One TOML table of a data file, read key by key with type and range checks.

    Parameters
    ----------
    source : str
        Named in errors: the file or "command line".
    data : dict
        The table.
    prefix : str
        Dotted path of the table ("" at the top level, "road." for [road]).
    """

    def __init__(self, source: str, data, prefix: str = ""):
        if not isinstance(data, dict):
            raise ConfigError(source, prefix.rstrip(".") or "(file)", f"{data!r} is not a table",
                              "a TOML table")
        self.source, self.data, self.prefix = source, data, prefix

    def error(self, key: str, problem: str, allowed: str) -> ConfigError:
        return ConfigError(self.source, self.prefix + key, problem, allowed)

    def only(self, keys) -> None:
        """Refuse keys not in ``keys``."""
        for key in self.data:
            if key not in keys:
                raise self.error(key, "unknown key", ", ".join(keys))

    def table(self, key: str) -> "Table":
        return Table(self.source, self.data.get(key, {}), f"{self.prefix}{key}.")

    def _get(self, key, default, kind, what):
        value = self.data.get(key, default)
        if value is None:
            raise self.error(key, "missing", what)
        ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
        if not ok:
            raise self.error(key, f"{value!r} has the wrong type", what)
        return value

    def string(self, key: str, default: str | None = None, choices=None) -> str:
        """A string, one of ``choices`` if given."""
        what = ", ".join(choices) if choices else "a string"
        value = self._get(key, default, str, what)
        if choices and value not in choices:
            raise self.error(key, f"{value!r} is not allowed", what)
        return value

    def number(self, key: str, default: float | None = None, *, minimum: float = -math.inf,
               strict: bool = False, finite: bool = True) -> float:
        """A number (TOML integer or float), finite and >= ``minimum`` (> if ``strict``)
        unless ``finite`` is False, which lets any float through (nan, inf: for values
        the FMUs check themselves)."""
        if not finite:
            return float(self._get(key, default, (int, float), "a number"))
        what = f"a finite number {'>' if strict else '>='} {minimum:g}"
        value = float(self._get(key, default, (int, float), what))
        if not (math.isfinite(value) and (value > minimum if strict else value >= minimum)):
            raise self.error(key, f"{value!r} is not allowed", what)
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        return self._get(key, default, bool, "true or false")

    def integer(self, key: str, default: int | None = None, minimum: int | None = None,
                maximum: int | None = None) -> int:
        """An integer, >= ``minimum`` and <= ``maximum`` where given."""
        if minimum is not None and maximum is not None:
            what = f"an integer from {minimum} to {maximum}"
        else:
            what = "an integer" + (f" >= {minimum}" if minimum is not None else "") \
                + (f" <= {maximum}" if maximum is not None else "")
        value = self._get(key, default, int, what)
        if minimum is not None and value < minimum or maximum is not None and value > maximum:
            raise self.error(key, f"{value!r} is not allowed", what)
        return value

    def array(self, key: str, default=None, what: str = "an array") -> list:
        return self._get(key, default, list, what)


def toml_text(data: dict) -> str:
    """``data`` as TOML that `tomllib` reads back to an equal dict: tables (nested dicts),
    arrays of tables (lists of dicts), strings, integers, floats (``repr``, so they read
    back to the same double; nan and inf as TOML's), booleans and arrays of these scalars.

    Raises
    ------
    TypeError
        For another value type (None, dates, mixed arrays of tables and scalars), naming
        the key.
    """
    lines: list[str] = []
    _toml_table(data, (), lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _toml_key(key) -> str:
    if not isinstance(key, str):
        raise TypeError(f"TOML key {key!r} is not a string")
    if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key):
        return key
    return _toml_string(key)


def _toml_string(text: str) -> str:
    escapes = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}
    out = []
    for c in text:
        if c in escapes:
            out.append(escapes[c])
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            out.append(f"\\u{ord(c):04X}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _toml_value(value, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)) + "]"
    raise TypeError(f"{where}: {value!r} ({type(value).__name__}) has no TOML form here")


def _is_table_array(value) -> bool:
    return isinstance(value, (list, tuple)) and bool(value) and all(isinstance(v, dict) for v in value)


def _toml_table(data: dict, path: tuple, lines: list[str]) -> None:
    where = ".".join(path) or "(top)"
    simple = {k: v for k, v in data.items() if not isinstance(v, dict) and not _is_table_array(v)}
    for key, value in simple.items():
        if isinstance(value, (list, tuple)) and any(isinstance(v, dict) for v in value):
            raise TypeError(f"{where}.{key}: an array of tables and other values has no TOML form here")
        lines.append(f"{_toml_key(key)} = {_toml_value(value, f'{where}.{key}')}")
    for key, value in data.items():
        if key in simple:
            continue
        name = ".".join(_toml_key(k) for k in (*path, key))
        if isinstance(value, dict):
            lines += ["", f"[{name}]"]
            _toml_table(value, (*path, key), lines)
        else:
            for item in value:
                lines += ["", f"[[{name}]]"]
                _toml_table(item, (*path, key), lines)
