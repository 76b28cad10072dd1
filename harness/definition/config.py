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
    """The TOML file's content; a syntax error names the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), "(file)", f"not valid TOML ({e})", "TOML 1.0") from None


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
