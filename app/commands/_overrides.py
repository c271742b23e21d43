"""``--set NAME=VALUE``: any field of a pipeline's config dataclass from the command line.

The value is read by the field's declared type: ``bool`` (``true/false``, ``on/off``, ``1/0``),
``int``, ``float``, ``str``, ``X | None`` (``none``), and tuples of numbers written ``a,b``. Anything
else (a tuple of pairs, a nested config) is refused by name, as are unknown fields and values that do
not parse. Checks of a value's meaning (a named choice) are the config's own: the commands run
``TrackerConfig.check()``, and ``PoseConfig``'s backends refuse unknown names when they are built.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any

from pipelines.common.errors import HandoverStudioError

_TRUE = {"true", "on", "yes", "1"}
_FALSE = {"false", "off", "no", "0"}


def _parse(name: str, text: str, typ: Any) -> Any:
    origin = typing.get_origin(typ)
    args = typing.get_args(typ)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != len(args) and text.strip().lower() in {"none", "null", ""}:
            return None
        if len(inner) == 1:
            return _parse(name, text, inner[0])
        raise HandoverStudioError(f"--set {name}: its type {typ} cannot be set from the command line")
    if typ is bool:
        t = text.strip().lower()
        if t in _TRUE:
            return True
        if t in _FALSE:
            return False
        raise HandoverStudioError(f"--set {name}={text}: not a boolean (true/false, on/off, 1/0)")
    if typ in (int, float, str):
        try:
            return typ(text.strip()) if typ is not str else text
        except ValueError:
            raise HandoverStudioError(
                f"--set {name}={text}: not {'an' if typ is int else 'a'} {typ.__name__}"
            ) from None
    if origin is tuple and args and all(a in (int, float) for a in args if a is not Ellipsis):
        parts = [p for p in text.replace(" ", "").split(",") if p]
        elem = [a for a in args if a is not Ellipsis]
        if Ellipsis not in args and len(parts) != len(args):
            raise HandoverStudioError(f"--set {name}={text}: needs {len(args)} comma-separated numbers")
        try:
            return tuple((elem[0] if Ellipsis in args else elem[i])(p) for i, p in enumerate(parts))
        except ValueError:
            raise HandoverStudioError(f"--set {name}={text}: not comma-separated numbers") from None
    raise HandoverStudioError(f"--set {name}: its type {typ} cannot be set from the command line")


def add_set_option(p: argparse.ArgumentParser, help_text: str) -> None:
    """The repeatable ``--set NAME=VALUE`` option (into ``args.overrides``)."""
    p.add_argument(
        "--set", action="append", default=[], dest="overrides", metavar="NAME=VALUE", help=help_text
    )


def parse_overrides(
    cfg_cls: type, items: list[str], *, reserved: dict[str, str] | None = None
) -> dict[str, Any]:
    """``["name=value", ...]`` -> ``{name: typed value}`` for the dataclass ``cfg_cls``.

    ``reserved`` names fields the command sets itself, with the option to use instead.
    """
    hints = typing.get_type_hints(cfg_cls)
    fields = {f.name for f in dataclasses.fields(cfg_cls) if not f.name.startswith("_")}
    out: dict[str, Any] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not eq or not name:
            raise HandoverStudioError(f"--set {item!r}: write it NAME=VALUE")
        if name not in fields:
            near = sorted(f for f in fields if name.split("_")[0] in f)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise HandoverStudioError(f"--set {name}: {cfg_cls.__name__} has no such field{hint}")
        if reserved and name in reserved:
            raise HandoverStudioError(f"--set {name}: set by this command; use {reserved[name]}")
        out[name] = _parse(name, text, hints[name])
    return out


def apply_overrides(cfg: Any, overrides: dict[str, Any]) -> Any:
    """``dataclasses.replace`` with a clear error when the config refuses a value."""
    try:
        return dataclasses.replace(cfg, **overrides)
    except (TypeError, ValueError) as e:
        raise HandoverStudioError(f"--set: {e}") from None
