"""Command lines made from the typed configurations: one dataclass is a component's defaults,
its checks (the dataclass's own __post_init__), its JSON and its flags.

A field becomes the flag --field-name, its type the flag's, its attribute docstring the help
(the first paragraph) and its default the default. Written here, not with tyro, because the
commands mix a configuration's fields with flags of their own in one argparse parser, and
keep argparse's help, errors and exit status 2 that the tests and users rely on.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap
import types
import typing
from pathlib import Path
from typing import Any

UNSET = None
"""The default of a flag made with given_only=True: the flag was not given."""


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's ArgumentDefaultsHelpFormatter, except where the help names its default itself
    ("default: the task's 1000") or there is none to show (None: the option is off or derived):
    there argparse would add a second, misleading "(default: None)"."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if action.default is None or "(default:" in text or text.startswith("default:"):
            return text
        return super()._get_help_string(action)


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's attribute docstring (the string literal below it), first paragraph, one line."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.strip().split("\n\n")[0].split())
    return docs


def flag(name: str) -> str:
    """The flag of a field: history_stride -> --history-stride."""
    return "--" + name.replace("_", "-")


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _argument(kind: Any) -> dict[str, Any]:
    """argparse keywords for a field's type."""
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType):  # int | None: an int, or left out
        (kind,) = [a for a in args if a is not type(None)]
        return _argument(kind)
    if kind is bool:
        return {"action": argparse.BooleanOptionalAction}
    if typing.get_origin(kind) is typing.Literal:
        return {"choices": list(args)}
    if typing.get_origin(kind) is tuple:
        return {"type": args[0], "nargs": "+", "metavar": args[0].__name__.upper()}
    if kind in (int, float, str, Path):
        return {"type": kind}
    raise TypeError(f"no flag for a field of type {kind!r}")


def add_fields(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    cls: type,
    *,
    only: tuple[str, ...] | None = None,
    exclude: tuple[str, ...] = (),
    given_only: bool = False,
    extra: dict[str, dict[str, Any]] | None = None,
) -> tuple[str, ...]:
    """Adds a flag per field of the dataclass `cls` (those of `only`, less `exclude`; nested
    dataclasses are left to their own call); returns the fields added. extra: more argparse
    keywords for a field's flag (a metavar, nargs="?" with a const). given_only: the flags
    default to UNSET, so a caller can tell a flag given from one left out (the help still
    names the field's default)."""
    docs, kinds, base = field_docs(cls), _field_types(cls), cls()
    added = []
    for f in dataclasses.fields(cls):
        if (only is not None and f.name not in only) or f.name in exclude or dataclasses.is_dataclass(kinds[f.name]):
            continue
        default = getattr(base, f.name)
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        text = docs.get(f.name, "").replace("%", "%%")
        if given_only and "(default:" not in text:
            text += f" (default: {shown})" if shown not in (None, "") else ""
        parser.add_argument(
            flag(f.name),
            dest=f.name,
            default=UNSET if given_only else default,
            help=text,
            **(_argument(kinds[f.name]) | (extra or {}).get(f.name, {})),
        )
        added.append(f.name)
    return tuple(added)


def given(args: argparse.Namespace, names: tuple[str, ...]) -> dict[str, Any]:
    """The fields of `names` whose flag (made with given_only=True) was given, with their values."""
    return {n: _value(getattr(args, n)) for n in names if getattr(args, n) is not UNSET}


def _value(v: Any) -> Any:
    return tuple(v) if isinstance(v, list) else v


def from_args(cls: type, args: argparse.Namespace, names: tuple[str, ...], base: Any = None) -> Any:
    """base (default: cls()) with the fields of `names` as parsed (a flag left out keeps base's)."""
    return dataclasses.replace(base if base is not None else cls(), **given(args, names))


def from_dict(cls: type, data: dict, *, base: Any = None, missing: dict | None = None) -> Any:
    """The configuration a JSON object (a checkpoint's, a policy file's, a run's) recorded: over
    base (default: cls()), keys of fields that no longer exist dropped, `missing` for fields the
    record predates, lists back to tuples, nested configurations read the same way."""
    if not isinstance(data, dict):
        raise ValueError(f"a {cls.__name__} is a JSON object, not {type(data).__name__}")
    base = base if base is not None else cls()
    kinds, values = _field_types(cls), dict(missing or {})
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        v = data[f.name]
        if dataclasses.is_dataclass(kinds[f.name]):
            v = from_dict(kinds[f.name], v, base=getattr(base, f.name))
        values[f.name] = _value(v)
    return dataclasses.replace(base, **values)


def to_argv(config: Any, names: tuple[str, ...]) -> list[str]:
    """The flags that give `config`'s fields of `names` to a command made with add_fields."""
    argv: list[str] = []
    for n in names:
        v = getattr(config, n)
        if isinstance(v, bool):
            argv.append(flag(n) if v else "--no-" + flag(n)[2:])
        elif isinstance(v, (tuple, list)):
            argv += [flag(n), *map(str, v)]
        elif v is not None:
            argv += [flag(n), repr(v) if isinstance(v, float) else str(v)]
    return argv


class ConfigError(ValueError):
    """A configuration with a value out of its range; the message names the flag."""


def check_bounds(config: Any, bounds: dict[str, tuple[float | None, float | None]]) -> None:
    """Raises ConfigError naming each field of `bounds` whose value lies outside [low, high]
    (None: unbounded; a None value is left alone); __post_init__ of the configurations."""
    problems = []
    for name, (low, high) in bounds.items():
        v = getattr(config, name)
        if v is None or ((low is None or v >= low) and (high is None or v <= high)):
            continue
        where = (
            f"in [{low}, {high}]"
            if low is not None and high is not None
            else f">= {low}"
            if low is not None
            else f"<= {high}"
        )
        problems.append(f"{flag(name)} must be {where}, not {v}")
    if problems:
        raise ConfigError("; ".join(problems))
