"""YAML configuration files, checked against a small schema with one-line errors.

A schema is plain Python data:

- `float` (any number, returned as float), `int`, `str`, `bool`: a value of that type;
- `Number(lo, hi, integer=False)`: a number within [lo, hi];
- `Choice(values)`: one of the given values;
- `[spec]`: a list whose items all match `spec`; `ListOf(spec, min_len, max_len)` for its length;
- `{key: spec}`: a mapping with exactly these keys; every key is required unless its spec is
  `Optional(spec, default)`; unknown keys are errors (with a difflib suggestion);
- `Variant(key, {value: mapping schema})`: a mapping whose schema is picked by one of its keys;
- `Nullable(spec)`: `null` or a value matching `spec`.

Settings (the pipeline's, the analytics') are frozen dataclasses, and their fields are the schema:
`from_mapping(cls, mapping, source, path)` checks a YAML mapping of overrides against the field
types (bool, int, float, str, `X | None`, tuples, nested setting dataclasses) and the bounds and
choices a field declares with `setting(default, lo, hi, choices=...)`, and returns `cls` with the
overrides applied: a key left out keeps the dataclass's default, so no default is written twice.

A file may start from another: `base: other.yaml` (relative to the file) takes that file's top-level
sections, and the sections this file names replace them whole.

Every error is a `ConfigError` whose message is one line naming the file, the dotted key path and
the problem, e.g. `configs/sensors/x.yaml: sensors[2].pose.yaw_deg: expected a number, got 'abc'`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

import sportcap
from sportcap.errors import ConfigError

CONFIG_DIR = Path(sportcap.__file__).resolve().parent / "configs"  # package data; ./configs links here
_MISSING = object()




@dataclass(frozen=True)
class Optional:
    """A mapping key that may be left out; `default` is filled in (or the key stays absent if omitted)."""

    spec: Any
    default: Any = _MISSING


@dataclass(frozen=True)
class Number:
    """A number in [lo, hi]; `integer` also requires a whole number (returned as int)."""

    lo: float = -float("inf")
    hi: float = float("inf")
    integer: bool = False


@dataclass(frozen=True)
class Choice:
    values: tuple


@dataclass(frozen=True)
class ListOf:
    item: Any
    min_len: int = 0
    max_len: int | None = None


@dataclass(frozen=True)
class Nullable:
    """`null` (None) or a value matching `spec`."""

    spec: Any


@dataclass(frozen=True)
class Variant:
    """A mapping whose schema depends on the value of `key` (which each schema must also list)."""

    key: str
    schemas: dict


def error(source: str, path: str, problem: str) -> ConfigError:
    """The one-line error for `problem` at dotted key `path` (may be empty) of file `source`."""
    return ConfigError(f"{source}: {path}: {problem}" if path else f"{source}: {problem}")


def display_path(path: str | os.PathLike) -> str:
    """`path` for messages: a shipped config as configs/..., a file under the working directory
    relative to it, any other as given."""
    p = Path(path).resolve()
    for base in (CONFIG_DIR.parent, Path.cwd()):
        if p.is_relative_to(base):
            return str(p.relative_to(base))
    return str(path)


def find_config(kind: str, name_or_path: str | os.PathLike) -> Path:
    """An existing file path as given, else the shipped `configs/<kind>/<name>.yaml`.

    Raises ConfigError listing the shipped names when neither exists.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    shipped = CONFIG_DIR / kind / (p.name if p.suffix in (".yaml", ".yml") else f"{p.name}.yaml")
    if p.parent == Path(".") and shipped.is_file():
        return shipped
    names = sorted(f.stem for f in (CONFIG_DIR / kind).glob("*.yaml"))
    raise ConfigError(
        f"{name_or_path}: no such file, nor a name in {display_path(CONFIG_DIR / kind)}/ "
        f"(known: {', '.join(names) or 'none; configs/ is not next to the sportcap package'})"
    )


class UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a mapping naming one key twice: PyYAML keeps the last one
    silently, so a setting written twice (one of them a stale value) would pass unnoticed."""


def _unique_mapping(loader: UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if isinstance(key, typing.Hashable) and key in seen:
            raise yaml.constructor.ConstructorError("while constructing a mapping", node.start_mark,
                                                    f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def parse_yaml(text: str) -> Any:
    """YAML text as Python data (UniqueKeyLoader); yaml.YAMLError if it is not (see yaml_problem)."""
    return yaml.load(text, Loader=UniqueKeyLoader)


def yaml_problem(e: yaml.YAMLError) -> str:
    """One line saying where and what a YAML error is: 'line N: problem'."""
    mark = getattr(e, "problem_mark", None)
    where = f"line {mark.line + 1}: " if mark is not None else ""
    return where + (getattr(e, "problem", None) or str(e).splitlines()[0])


def read_mapping(path: str | os.PathLike, chain: tuple[Path, ...] = ()) -> Any:
    """The YAML at path as Python data, with its `base:` file's sections under its own."""
    source = display_path(path)
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise ConfigError(f"{source}: cannot read: {e.strerror or e}") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: invalid YAML: {yaml_problem(e)}") from None
    if not isinstance(data, dict) or "base" not in data:
        return data
    base = data.pop("base")
    if not isinstance(base, str):
        raise ConfigError(f"{source}: base: expected a file name, got {base!r}")
    base_path = (Path(path).parent / base).resolve()
    if base_path in chain or base_path == Path(path).resolve():
        raise ConfigError(f"{source}: base: {base} includes itself")
    inherited = read_mapping(base_path, (*chain, Path(path).resolve()))
    if not isinstance(inherited, dict):
        raise ConfigError(f"{source}: base: {base} is not a mapping")
    return {**inherited, **data}


def load_yaml(path: str | os.PathLike, schema: Any, overrides: tuple[tuple[str, str], ...] = ()) -> dict:
    """Read the YAML file at `path` (and its `base:`) and return it checked against `schema`,
    defaults filled in; `overrides` are (dotted key, YAML text) pairs set in the file's mapping
    before the check."""
    source = display_path(path)
    data = read_mapping(path)
    for key, text in overrides:
        node = data
        *parents, leaf = key.split(".")
        for k in parents:
            node = node.setdefault(k, {}) if isinstance(node, dict) else None
        if not isinstance(node, dict) or not leaf:
            raise ConfigError(f"{source}: cannot set '{key}'")
        try:
            node[leaf] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ConfigError(f"{source}: '{key}={text}': the value is not YAML") from None
    return validate(data, schema, source)


def validate(value: Any, schema: Any, source: str, path: str = "") -> Any:
    """`value` checked against `schema` (see the module docstring); errors name `source` and `path`."""
    if isinstance(schema, Nullable):
        return None if value is None else validate(value, schema.spec, source, path)
    if isinstance(schema, Variant):
        _expect(isinstance(value, dict), value, "a mapping", source, path)
        if schema.key not in value:
            raise error(source, path, f"missing key '{schema.key}'")
        tag = validate(value[schema.key], Choice(tuple(schema.schemas)), source, _key(path, schema.key))
        return validate(value, schema.schemas[tag], source, path)
    if isinstance(schema, dict):
        _expect(isinstance(value, dict), value, "a mapping", source, path)
        return _mapping(value, schema, source, path)
    if isinstance(schema, list):
        schema = ListOf(schema[0])
    if isinstance(schema, ListOf):
        _expect(isinstance(value, list), value, "a list", source, path)
        if len(value) < schema.min_len:
            raise error(source, path, f"expected at least {schema.min_len} item(s), got {len(value)}")
        if schema.max_len is not None and len(value) > schema.max_len:
            raise error(source, path, f"expected at most {schema.max_len} item(s), got {len(value)}")
        return [validate(v, schema.item, source, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(schema, Choice):
        if value not in schema.values:
            options = [str(v) for v in schema.values]
            close = difflib.get_close_matches(str(value), options, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise error(source, path, f"unknown value {_describe(value)}{hint}; expected one of: {', '.join(options)}")
        return value
    if schema is float:
        schema = Number()
    if isinstance(schema, Number):
        return _number(value, schema, source, path)
    if schema is int:
        return _number(value, Number(integer=True), source, path)
    if schema in (str, bool):
        _expect(isinstance(value, schema), value, "text" if schema is str else "true or false", source, path)
        return value
    raise TypeError(f"not a schema: {schema!r}")


def _mapping(value: dict, schema: dict, source: str, path: str) -> dict:
    for k in value:
        if k not in schema:
            close = difflib.get_close_matches(str(k), [str(s) for s in schema], n=1)
            hint = f"did you mean '{close[0]}'?" if close else f"expected one of: {', '.join(map(str, schema))}"
            raise error(source, path, f"unknown key '{k}' ({hint})")
    out = {}
    for k, spec in schema.items():
        if k in value:
            out[k] = validate(value[k], spec.spec if isinstance(spec, Optional) else spec, source, _key(path, k))
        elif not isinstance(spec, Optional):
            raise error(source, path, f"missing key '{k}'")
        elif spec.default is not _MISSING:
            out[k] = spec.default
    return out


def _number(value: Any, spec: Number, source: str, path: str) -> float | int:
    kind = "an integer" if spec.integer else "a number"
    if isinstance(value, str) and re.fullmatch(r"[-+]?\d+(\.\d*)?[eE][-+]?\d+", value.strip()):
        # PyYAML (YAML 1.1) reads exponents without a dot as text.
        raise error(source, path, f"expected {kind}, got '{value}' (YAML reads this as text: write e.g. 1.0e-3)")
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    _expect(ok and (not spec.integer or isinstance(value, int)), value, kind, source, path)
    if not math.isfinite(value):  # YAML's .nan and .inf are floats, and NaN fails no comparison
        raise error(source, path, f"expected {kind}, got {value} (not a finite number)")
    if not spec.lo <= value <= spec.hi:
        raise error(source, path, f"expected {kind} in [{spec.lo:g}, {spec.hi:g}], got {value:g}")
    return int(value) if spec.integer else float(value)


def _expect(ok: bool, value: Any, what: str, source: str, path: str) -> None:
    if not ok:
        raise error(source, path, f"expected {what}, got {_describe(value)}")


def _describe(value: Any) -> str:
    if isinstance(value, str):
        return f"'{value}'"
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "nothing (null)"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return str(value)


def _key(path: str, key: str) -> str:
    return f"{path}.{key}" if path else str(key)


# --------------------------------------------------------------------------------------------
# Settings dataclasses as schemas


def setting(default: Any, lo: float = -math.inf, hi: float = math.inf, choices: tuple | None = None) -> Any:
    """A settings dataclass field: its default, and the bounds [lo, hi] (numbers) or the choices
    (text) a config value must keep to."""
    return dataclasses.field(default=default, metadata={"lo": lo, "hi": hi, "choices": choices})


def check_bounds(settings: Any, section: str) -> None:
    """ConfigError naming `section` and the key for a field of a settings dataclass outside its
    declared bounds or choices (for settings built in code; from_mapping checks a file's values
    before they get here)."""
    for f in dataclasses.fields(settings):
        value, lo, hi = getattr(settings, f.name), f.metadata.get("lo"), f.metadata.get("hi")
        if lo is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConfigError(f"{section}.{f.name}: expected a number in [{lo:g}, {hi:g}], got {value:g}")
        choices = f.metadata.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{section}.{f.name}: expected one of {', '.join(map(str, choices))}, got {value!r}")


def schema_for(cls: type) -> dict:
    """The schema of settings dataclass `cls`: every field optional, typed by its annotation."""
    hints = typing.get_type_hints(cls)
    return {f.name: Optional(_field_spec(hints[f.name], f.metadata, cls)) for f in dataclasses.fields(cls) if f.init}


def _field_spec(hint: Any, meta: Any, cls: type) -> Any:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        (inner,) = [a for a in args if a is not type(None)]
        return Nullable(_field_spec(inner, meta, cls))
    if dataclasses.is_dataclass(hint):
        return schema_for(hint)
    if origin is tuple:
        items = {_field_spec(a, meta, cls) for a in args if a is not Ellipsis}
        if len(items) != 1:
            raise TypeError(f"{cls.__name__}: tuple fields hold one kind of item")
        (item,) = items
        return ListOf(item) if Ellipsis in args else ListOf(item, len(args), len(args))
    if hint is bool or hint is str:
        choices = meta.get("choices")
        return Choice(tuple(choices)) if choices else hint
    if hint in (int, float):
        return Number(meta.get("lo", -math.inf), meta.get("hi", math.inf), integer=hint is int)
    raise TypeError(f"{cls.__name__}: no config schema for fields of type {hint!r}")


def from_mapping(cls: type, mapping: Any, source: str, path: str = "") -> Any:
    """`cls` with the overrides in `mapping` (None: none) checked and applied; errors name `source`
    and the dotted key. A ValueError the dataclass raises on a combination of values (its
    __post_init__) becomes a ConfigError naming `source` and `path`."""
    checked = validate({} if mapping is None else mapping, schema_for(cls), source, path)
    return _build(cls, checked, source, path)


def _build(cls: type, values: dict, source: str, path: str) -> Any:
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in values.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            value = _build(hint, value, source, _key(path, name))
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as e:
        raise error(source, path, str(e)) from None


def to_mapping(settings: Any) -> dict:
    """A settings dataclass as plain YAML-ready data (tuples as lists), nested sections included."""
    out = {}
    for f in dataclasses.fields(settings):
        v = getattr(settings, f.name)
        out[f.name] = to_mapping(v) if dataclasses.is_dataclass(v) else list(v) if isinstance(v, tuple) else v
    return out
