"""Strict loading of the YAML configuration files (``config/controller.yaml``,
``config/sensors.yaml``) into dataclasses: every field of the schema is required, unknown keys
are refused, every value must have its field's type and every number must be finite (a number
written as a string is read as that number: YAML 1.1 gives 1e-6 as one). Each error is a
:class:`ConfigError` naming the file and the dotted key (DESIGN §6, bad input).

The schemas' field types must be real types (no ``from __future__ import annotations``):
``float``, ``int``, ``str``, ``list[...]`` of those, or a nested dataclass.
"""

import dataclasses
import math
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_data


class ConfigError(ValueError):
    """A configuration file is unreadable, not YAML, or has a missing, unknown or bad value."""


def load_strict(schema, path, validate=None):
    """The dataclass ``schema`` read from the YAML file ``path``; ``validate(config)`` may raise
    ValueError for values out of range (as may the schema's ``__post_init__``)."""
    path = Path(path)
    try:
        with open(path) as stream:
            data = yaml_load_data(stream)
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot read config file {path}: {error}") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"config file {path} is not valid YAML ({error})") from None
    try:
        config = _build(schema, data, "")
        if validate is not None:
            validate(config)
    except ValueError as error:
        raise ConfigError(f"config file {path}: {error}") from None
    return config


def _build(schema, data, where: str):
    if not isinstance(data, dict):
        raise ValueError(f"{where or 'the file'} must be a mapping of keys to values, got {type(data).__name__}")
    names = [f.name for f in dataclasses.fields(schema)]
    unknown = [_at(where, key) for key in data if key not in names]
    if unknown:
        raise ValueError(f"unknown key(s) {unknown}")
    missing = [_at(where, name) for name in names if name not in data]
    if missing:
        raise ValueError(f"missing key(s) {missing}")
    return schema(**{f.name: _value(f.type, data[f.name], _at(where, f.name)) for f in dataclasses.fields(schema)})


def _value(kind, value, key: str):
    if dataclasses.is_dataclass(kind):
        return _build(kind, value, key)
    if typing.get_origin(kind) is list:
        if not isinstance(value, list):
            raise ValueError(f"{key} must be a list, got {value!r}")
        (item,) = typing.get_args(kind)
        return [_value(item, x, f"{key}[{i}]") for i, x in enumerate(value)]
    if kind is float:
        try:  # YAML 1.1 reads 1e-6 (no decimal point) as a string
            number = float(value) if isinstance(value, str) else value
        except ValueError:
            number = value
        if isinstance(number, bool) or not isinstance(number, (int, float)):
            raise ValueError(f"{key} must be a number, got {value!r}")
        if not math.isfinite(number):
            raise ValueError(f"{key} must be finite, got {value!r}")
        return float(number)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{key} must be an integer, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{key} must be a string, got {value!r}")
        return value
    raise TypeError(f"schema field {key} has an unsupported type {kind!r}")


def _at(where: str, key) -> str:
    return f"{where}.{key}" if where else str(key)
