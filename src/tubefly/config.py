"""Strict, immutable configuration models (pydantic) and the one-line error format.

Every configuration table in tubefly (vehicle files, scenario files, sub-tables) is a
subclass of :class:`StrictModel`: unknown keys are refused, values are validated at
construction, and the first problem is reported as one line naming the field, via
:func:`validated`.

Input read from files (``validated(..., strict=True)``) is held to more: it must be plain
data (tables, arrays, strings, booleans, numbers; no dates), every number finite and of
sane size (:data:`MAX_ABS_NUMBER`), strings and arrays of bounded length and nesting,
and no value is coerced from another type (``"yes"`` is not a boolean, ``"0.9"`` not a
number, ``1.5`` not an integer).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from tubefly.errors import ConfigError

M = TypeVar("M", bound=BaseModel)

MAX_ABS_NUMBER = 1e12
"""Largest magnitude of a number read from a file (no physical input needs more)."""
MAX_STRING_CHARS = 4096
"""Longest string read from a file (a path)."""
MAX_ARRAY_ITEMS = 200_000
"""Most items of one array read from a file (the poles of a world file)."""
MAX_NESTING = 16
"""Deepest nesting of tables and arrays read from a file."""


class StrictModel(BaseModel):
    """Base of all configuration tables: frozen, unknown keys refused."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)


_FIELD_HEAD = re.compile(r"^([A-Za-z_][\w.]*(?:\[\d+\])*): ")


def one_line(err: ValidationError, prefix: str = "") -> str:
    """The first error of a pydantic ``ValidationError`` as ``field.path: reason``."""
    first = err.errors()[0]
    # union members appear in the location as tags ("constrained-int"): not fields
    loc = ""
    for p in first["loc"]:
        if isinstance(p, int):
            loc += f"[{p}]"
        elif str(p).isidentifier():
            loc += f".{p}" if loc else str(p)
    field = f"{prefix}.{loc}" if prefix and loc else (prefix or loc)
    msg = first["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
        head = _FIELD_HEAD.match(msg)
        if head:  # a table's own check names its field first: "x_m: must be ..."
            field = f"{field}.{head.group(1)}" if field else head.group(1)
            msg = msg[head.end() :]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    elif isinstance(first.get("input"), dict) and first["type"] == "value_error":
        pass  # a table's own check: its message names the values
    elif "input" in first and first["type"] != "missing":
        shown = repr(first["input"])
        if len(shown) > 80:
            shown = shown[:77] + "..."
        msg = f"{msg} (got {shown})"
    return f"{field}: {msg}"


def _at(path: str, key: object) -> str:
    return f"{path}[{key}]" if isinstance(key, int) else f"{path}.{key}" if path else str(key)


def check_plain(data: Any, prefix: str = "") -> None:
    """Refuse, in one line naming the field, what no configuration value may be.

    Accepted: tables (str keys), arrays, strings of at most :data:`MAX_STRING_CHARS`,
    booleans, integers and finite floats of magnitude at most :data:`MAX_ABS_NUMBER`,
    arrays of at most :data:`MAX_ARRAY_ITEMS`, nested at most :data:`MAX_NESTING` deep.
    Iterative, so a deeply nested input cannot exhaust the stack.
    """
    stack: list[tuple[Any, str, int]] = [(data, prefix, 0)]
    while stack:
        value, path, depth = stack.pop()
        where = path or "input"
        if isinstance(value, dict | list | tuple):
            if depth >= MAX_NESTING:
                raise ConfigError(f"{where}: nested more than {MAX_NESTING} deep")
            if isinstance(value, dict):
                items = list(value.items())
            else:
                if len(value) > MAX_ARRAY_ITEMS:
                    raise ConfigError(
                        f"{where}: more than {MAX_ARRAY_ITEMS} items (got {len(value)})"
                    )
                items = list(enumerate(value))
            for key, item in items:
                if not isinstance(key, str | int):
                    raise ConfigError(f"{where}: keys must be strings (got {key!r})")
                stack.append((item, _at(path, key), depth + 1))
        elif isinstance(value, str):
            if len(value) > MAX_STRING_CHARS:
                raise ConfigError(
                    f"{where}: longer than {MAX_STRING_CHARS} characters (got {len(value)})"
                )
            if "\x00" in value:
                raise ConfigError(f"{where}: must not contain a NUL character")
        elif isinstance(value, bool) or value is None:
            continue
        elif isinstance(value, int):
            if abs(value) > 2**63 - 1:
                raise ConfigError(f"{where}: integer out of range (got {value})")
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise ConfigError(f"{where}: must be a finite number (got {value})")
            if abs(value) > MAX_ABS_NUMBER:
                raise ConfigError(
                    f"{where}: magnitude above {MAX_ABS_NUMBER:g} is not meaningful (got {value:g})"
                )
        else:
            raise ConfigError(
                f"{where}: must be a table, array, string, boolean or number "
                f"(got a {type(value).__name__})"
            )


def validated(model: type[M], data: dict[str, Any], prefix: str = "", *, strict: bool = False) -> M:
    """Build ``model`` from ``data`` or raise :class:`ConfigError` with one line.

    ``strict``: ``data`` was read from a file: it must be plain data (:func:`check_plain`)
    and is validated as JSON in pydantic's strict mode (arrays become tuples, integers
    floats, strings enums; nothing else is coerced).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'input'}: must be a table (got {type(data).__name__})")
    try:
        if strict:
            check_plain(data, prefix)
            return model.model_validate_json(json.dumps(data), strict=True)
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(one_line(err, prefix)) from None


def check_out_dir(path: Any, option: str = "--out") -> None:
    """Refuse, before any work, an output folder that cannot be created or written.

    ``path`` must be a folder or not exist yet; its nearest existing ancestor must be a
    writable folder (not a file such as ``/dev/null``). Nothing is created here.
    """
    p = Path(path)
    shown = str(p) if len(str(p)) <= 200 else str(p)[:197] + "..."
    try:
        if p.exists() and not p.is_dir():
            raise ConfigError(f"{option}: {shown} exists and is not a folder")
        ancestor = p if p.exists() else p.parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise ConfigError(f"{option}: {shown} is under {ancestor}, which is not a folder")
        if not os.access(ancestor, os.W_OK | os.X_OK):
            raise ConfigError(f"{option}: cannot write into {ancestor} (permission denied)")
    except ConfigError:
        raise
    except OSError as err:
        raise ConfigError(f"{option}: {shown}: {err.strerror or err}") from None
    except ValueError as err:
        raise ConfigError(f"{option}: bad path ({err})") from None
