"""Config loading: TOML files into typed section classes, strictly (tomllib + msgspec.convert).

Each service declares its section as a class with defaults (the defaults are the
embedded configuration that "just works"): a dataclass or a ``msgspec.Struct``.
:func:`section` builds it from a mapping with ``msgspec.convert`` (strict: no number
from a string, no float from a bool), refusing unknown keys and wrong types with a
message that names the key (``controller.gains.k1: expected a number, got 'fast'``),
then runs each (nested) section's ``validate()``. A plain ``float`` field must be finite;
a field annotated ``Annotated[float, msgspec.Meta(...)]`` accepts what its constraints
accept (``Meta(gt=0)``: any positive number, ``inf`` included). Overrides from the
command line use ``--set section.key=value`` with TOML value syntax; :func:`dump_toml`
writes TOML back (tomli-w: ``inf`` stays ``inf``).

The whole file is a mapping of sections; :func:`load_file` reads it, and
:func:`check_sections` refuses unknown section names when the caller knows
them all (``follow run``).
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from pathlib import Path
from typing import Any, Iterable, TypeVar

import msgspec
import tomli_w

T = TypeVar("T")


class ConfigError(ValueError):
    """A config that cannot be used; the message names the file and key."""


def load_file(path: str | Path | None) -> dict[str, Any]:
    """Read a TOML file into a dict (empty when ``path`` is None)."""
    if path is None or path == "":
        return {}
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as error:
        raise ConfigError(f"{p}: cannot read: {error.strerror or error}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{p}: not valid TOML: {error}") from None


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``section.key=value`` strings (TOML values; bare words are strings)."""
    out = _deep_copy(raw)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected section.key=value")
        dotted, value_text = item.split("=", 1)
        parts = [p.strip() for p in dotted.strip().split(".") if p.strip()]
        if len(parts) < 2:
            raise ConfigError(f"--set {item!r}: the key must name a section, e.g. controller.law")
        try:
            value = tomllib.loads(f"v = {value_text}")["v"]
        except tomllib.TOMLDecodeError:
            value = value_text  # a bare word: a string
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part} is not a table")
        node[parts[-1]] = value
    return out


def _deep_copy(raw: dict) -> dict:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in raw.items()}


def check_sections(raw: dict[str, Any], known: Iterable[str], source: str = "config") -> None:
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"{source}: unknown section(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")


def is_section(cls: Any) -> bool:
    """Whether ``cls`` is a section class (a dataclass or a msgspec Struct type)."""
    return isinstance(cls, type) and (dataclasses.is_dataclass(cls) or issubclass(cls, msgspec.Struct))


def field_names(cls: type) -> list[str]:
    """The keys of section class ``cls``, in declaration order."""
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls)]
    return list(cls.__struct_fields__)


def section(cls: type[T], raw: Any, name: str) -> T:
    """Build section class ``cls`` from mapping ``raw`` (missing keys take defaults)."""
    if raw is None:
        raw = {}
    _check_keys(cls, raw, name)
    try:
        obj = msgspec.convert(raw, cls, strict=True)
    except msgspec.ValidationError as error:
        raise _refusal(error, raw, name) from None
    except (TypeError, ValueError) as error:  # a __post_init__ of the section
        raise ConfigError(f"{name}: {error}") from None
    _validate(obj, name)
    return obj


def _check_keys(cls: type, raw: Any, where: str) -> None:
    """Refuse unknown keys (msgspec ignores them for dataclasses) and non-finite numbers
    where the field is a plain float, through nested sections."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a table, got {type(raw).__name__}")
    names = field_names(cls)
    unknown = sorted(set(raw) - set(names))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; known: {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls, include_extras=True)
    for key, value in raw.items():
        hint = hints[key]
        if is_section(hint) and isinstance(value, dict):
            _check_keys(hint, value, f"{where}.{key}")
        elif typing.get_origin(hint) is not typing.Annotated and _not_finite(value):
            raise ConfigError(f"{where}.{key}: expected a finite number, got {value!r}")


def _not_finite(value: Any) -> bool:
    if isinstance(value, float):
        return not math.isfinite(value)
    if isinstance(value, (list, tuple)):
        return any(_not_finite(v) for v in value)
    if isinstance(value, dict):
        return any(_not_finite(v) for v in value.values())
    return False


def _validate(obj: Any, where: str) -> None:
    """Each section's own ``validate()`` (ValueError: what is wrong), nested ones first."""
    for key in field_names(type(obj)):
        value = getattr(obj, key)
        if is_section(type(value)):
            _validate(value, f"{where}.{key}")
    check = getattr(obj, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as error:
            raise ConfigError(f"{where}: {error}") from None


_WORDS = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false", "array": "a list",
          "object": "a table"}
_AT = re.compile(r"^(?P<text>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)


def _refusal(error: msgspec.ValidationError, raw: dict, name: str) -> ConfigError:
    """msgspec's error in the loader's words, naming the key and the value given:
    ``controller.gains.k1: expected a number, got 'fast'``."""
    parsed = _AT.match(str(error))
    text, path = parsed["text"], parsed["path"] or ""
    value: Any = raw
    for key, index in re.findall(r"\.([^.\[]+)|\[(\d+)\]", path):
        try:
            value = value[key] if key else value[int(index)]
        except (KeyError, IndexError, TypeError):
            break
    expected = re.match(r"Expected `(\w+)`", text)
    if expected and expected[1] in _WORDS and text.startswith(f"Expected `{expected[1]}`, got"):
        text = f"expected {_WORDS[expected[1]]}, got {value!r}"
    else:
        text = text.replace("`", "")
        text = text[:1].lower() + text[1:]
    return ConfigError(f"{name}{path}: {text}")


def dump_toml(config: dict[str, Any]) -> str:
    """``config`` (tables of TOML values) as TOML text that :func:`load_file` reads back."""
    return tomli_w.dumps(config)


def to_dict(obj: Any) -> Any:
    """A config section back to plain TOML-able values."""
    if is_section(type(obj)):
        return {name: to_dict(getattr(obj, name)) for name in field_names(type(obj))}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj
