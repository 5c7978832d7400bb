"""TOML text of the values the design tools write (parameter, scenario and tuning files).

``tomllib`` reads TOML but the standard library writes none; the files written here
(``fitted.toml``, ``excitation.toml``, ``gains.toml``, ``mpc.toml``) hold only strings,
booleans, numbers, arrays of them and inline tables, which :func:`toml_value` spells as
TOML 1.0 does (strings in JSON's escaping, which TOML's basic strings accept).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any


def toml_value(value: Any) -> str:
    """A value as TOML: str, bool, int, float, list/tuple of values, or a mapping (an
    inline table)."""
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, int):
        return str(value)
    return repr(float(value))
