"""Configuration (de)serialisation and overrides, for every config dataclass of the package.

A config is a (nested) frozen dataclass. ``to_dict`` turns it into plain dicts and lists (JSON and
YAML compatible), ``from_dict`` rebuilds it and rejects unknown keys, ``merge_overrides`` applies a
nested *partial* mapping on top of a ``to_dict`` tree, and ``read_overrides`` reads such a mapping
from a YAML or JSON file:

    cfg = from_dict(LocalizerConfig, merge_overrides(to_dict(LocalizerConfig()), read_overrides(path)), "config")

Named presets (``paper``, ``default``, ``fast``) are such override files of ``LocalizerConfig``,
shipped as package data in ``bevloc/presets/NAME.yaml``: ``read_preset(name)`` reads one (see
README "Configuration" for what each changes).

Base layer: imports only ``bevloc.errors``, the standard library and (lazily) PyYAML.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any

from .errors import ConfigError

__all__ = ["to_dict", "from_dict", "diff_configs", "merge_overrides", "read_overrides", "read_mapping", "preset_names",
           "read_preset"]


def to_dict(obj: Any) -> Any:
    """A nested dataclass as plain dicts/lists (JSON-compatible)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def from_dict(cls: type, data: dict[str, Any], path: str = "") -> Any:
    """Rebuild dataclass ``cls`` from ``to_dict`` output; unknown keys raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or cls.__name__}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{path or cls.__name__}: unknown field(s) {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {}
    for name, value in data.items():
        t = hints[name]
        sub = f"{path}.{name}" if path else name
        if dataclasses.is_dataclass(t):
            kwargs[name] = from_dict(t, value, sub)
        elif isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def diff_configs(a: Any, b: Any, path: str = "") -> list[str]:
    """Dotted names of the fields where two (dict-form) configs differ, with both values."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b)):
            out += diff_configs(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        return out
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def merge_overrides(base: dict[str, Any], over: dict[str, Any], path: str = "") -> dict[str, Any]:
    """``base`` (a ``to_dict`` tree) with the nested partial ``over`` applied; an unknown key
    raises ConfigError naming it."""
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            raise ConfigError(f"config: unknown field {path + k!r}; known: {sorted(base)}")
        out[k] = merge_overrides(base[k], v, f"{path}{k}.") if isinstance(v, dict) and isinstance(base[k], dict) and base[k] else v
    return out


def read_mapping(text: str, name: str, json_format: bool = False) -> dict[str, Any]:
    """The mapping a YAML (or, with ``json_format``, JSON) document holds; anything else (an empty
    document included) raises ConfigError naming ``name``."""
    if json_format:
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as e:
            raise ConfigError(f"{name}: not valid JSON ({e})") from None
    else:
        import yaml

        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{name}: not valid YAML ({e})") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{name} must hold a mapping, got {type(doc).__name__}")
    return doc


def read_overrides(path: str | Path) -> dict[str, Any]:
    """A YAML or JSON file (by its ``.json`` suffix) of config overrides -> dict."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--config: no such file {p}")
    return read_mapping(p.read_text(), f"--config: {p}", json_format=p.suffix == ".json")


def preset_names() -> tuple[str, ...]:
    """The names of the shipped ``LocalizerConfig`` presets (``bevloc/presets/*.yaml``), sorted."""
    from importlib.resources import files

    return tuple(sorted(f.name[: -len(".yaml")] for f in files("bevloc").joinpath("presets").iterdir() if f.name.endswith(".yaml")))


def read_preset(name: str) -> dict[str, Any]:
    """The overrides of ``LocalizerConfig`` that preset ``name`` makes; an unknown name raises
    ConfigError listing the known ones."""
    from importlib.resources import files

    names = preset_names()
    if name not in names:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(names)}")
    return read_mapping(files("bevloc").joinpath("presets", f"{name}.yaml").read_text(), f"preset {name!r}")
