"""Validation of ropetwin's JSON formats and configs through pydantic v2 models, reported in the
project's own words: the file, the key, the reason (as before the models), never pydantic's
multi-line report. The models also give the formats' JSON Schemas (scripts/json_schemas.py)."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from core.data.errors import DemoFormatError

M = TypeVar("M", bound=BaseModel)
C = TypeVar("C", bound=type)

# A field's messages: one template for every problem, or {error kind: template} with "*" as
# the fallback. Kinds are pydantic error types, plus "type" for any wrong-type/parse error.
# Templates may use {key} (the field), {loc} (dotted location) and {input} (the bad value).
Templates = Mapping[str, str | Mapping[str, str]]


def _kind(error_type: str) -> str:
    return "type" if error_type.endswith(("_type", "_parsing")) else error_type


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def integral(v: Any) -> Any:
    """A BeforeValidator: 640.0 is read as 640 (JSON writers may emit integral floats)."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


def describe(exc: ValidationError, templates: Templates | None = None) -> tuple[tuple, str]:
    """(location, reason) of the first problem (a missing key before any other): a message a
    validator raised is kept word for word; others come from `templates` or a plain default."""
    errors = exc.errors(include_url=False)

    def missing_key(x: dict) -> bool:
        return x["type"] == "missing" and bool(x["loc"]) and isinstance(x["loc"][-1], str)

    e = next((x for x in errors if missing_key(x)), errors[0])
    loc = tuple(p for p in e["loc"] if isinstance(p, int | str))
    if e["type"] == "value_error" and "error" in e.get("ctx", {}):
        return loc, str(e["ctx"]["error"])
    key = next((str(p) for p in reversed(loc) if isinstance(p, str)), "")
    if missing_key(e):
        return loc[:-1], f"missing key {key!r}"
    if e["type"] in ("extra_forbidden", "unexpected_keyword_argument"):
        return loc[:-1], f"unknown key {key!r}"
    spec = (templates or {}).get(key)
    if isinstance(spec, Mapping):
        spec = spec.get(_kind(e["type"]), spec.get("*"))
    if spec is None:
        return loc, f"{_dotted(loc) or 'value'}: {e['msg'][0].lower()}{e['msg'][1:]}"
    return loc, spec.format(key=key, loc=_dotted(loc), input=e.get("input"))


def validate_doc(
    model: type[M],
    doc: Any,
    file: str | os.PathLike[str],
    templates: Templates | None = None,
    where: Callable[[tuple, Any], str] | None = None,
    error: Callable[[str | os.PathLike[str], str], Exception] = DemoFormatError,
) -> M:
    """`doc` (parsed JSON) as a `model`, or `error(file, reason)`; `where(loc, doc)` may name
    the part of the document the problem is in (e.g. "camera 'left': ")."""
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        loc, reason = describe(exc, templates)
        raise error(file, (where(loc, doc) if where else "") + reason) from None


def reports_as(error: Callable[[str], Exception], templates: Templates | None = None):
    """Class decorator for a pydantic dataclass: constructing it raises `error(reason)` with
    the project's message instead of pydantic's ValidationError."""

    def wrap(cls: C) -> C:
        init = cls.__init__

        @functools.wraps(init)
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            try:
                init(self, *args, **kwargs)
            except ValidationError as exc:
                raise error(describe(exc, templates)[1]) from None

        cls.__init__ = __init__  # type: ignore[misc]
        return cls

    return wrap
