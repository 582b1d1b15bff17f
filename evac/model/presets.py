"""Movement presets (docs/architecture.md "Scene files", "Movement presets"): named sets of
ModelParams overrides, each a data file ``evac/model/presets/NAME.toml`` (a flat table,
field = value, comments naming the data each value was fitted to).

``paper`` is empty: the paper's Table 1 is ModelParams' defaults. ``calibrated`` holds the
values ``./run.sh calibrate`` fitted to measured movement data (docs/calibration.md).

Resolution of a scene's model (:func:`resolve_model`), later wins:
ModelParams defaults < the preset (``--preset`` / ``--set preset=`` if given, else the
scene's ``[model] preset``, else "paper") < the scene's other ``[model]`` keys < ``--set``.
"""
from __future__ import annotations

import dataclasses
import os
import tomllib

from . import params
from .params import ModelParams, ParameterError, PresetNames, with_overrides

DEFAULT = "paper"
KEY = "preset"          # the ModelParams field, the scene's [model] key and the --set key


def preset_names() -> tuple[str, ...]:
    """The known presets: the NAME.toml files in evac/model/presets/ (sorted)."""
    return tuple(PresetNames())


def preset_path(name: str) -> str:
    return str(params.PRESET_DIR / f"{name}.toml")


def check_name(name, where: str = "preset") -> str:
    """``name`` if it is a known preset, else ParameterError naming the known ones."""
    known = preset_names()
    if not isinstance(name, str) or name not in known:
        raise ParameterError(f"{where}: unknown movement preset {name!r}; known: {', '.join(known)} "
                             f"(the files in {params.PRESET_DIR})")
    return name


def preset_overrides(name: str) -> dict:
    """The ModelParams overrides of preset ``name`` (typed values), checked like a scene's
    ``[model]`` table: an unknown key, a wrong type, a nested table or an impossible value is
    refused, naming the file and the key."""
    check_name(name)
    path = preset_path(name)
    if name == DEFAULT and not os.path.exists(path):
        return {}      # the paper's Table 1: the defaults
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{path}: TOML syntax error: {e}. Fix: correct the file at that line") from None
    if KEY in doc:
        raise ParameterError(f"{path}: '{KEY}' cannot be set inside a preset file. Fix: remove that line")
    for k, v in doc.items():
        if isinstance(v, dict):
            raise ParameterError(f"{path}: '{k}' is a table; a preset is a flat table of ModelParams "
                                 "fields (field = value)")
    where = f"{path}"
    obj = with_overrides(ModelParams(), doc, where)
    obj.validate(where)
    return {k: getattr(obj, k) for k in doc}


def preset_table() -> list[tuple[str, dict]]:
    """[(name, overrides)] of every known preset (``./run.sh params`` prints them)."""
    return [(n, preset_overrides(n)) for n in preset_names()]


def resolve_model(scene_model: dict | None = None, overrides: dict | None = None,
                  where: str = "model") -> ModelParams:
    """The model of a scene (checked): defaults < preset < ``scene_model`` (the scene's
    ``[model]`` table) < ``overrides`` (``--set``, ``--preset``). The preset is
    ``overrides['preset']`` if given, else ``scene_model['preset']``, else "paper"; the
    result's ``preset`` field names it. ParameterError for any bad value (the preset file's
    errors name that file)."""
    scene_model = dict(scene_model or {})
    overrides = dict(overrides or {})
    name = overrides.pop(KEY, None)
    scene_name = scene_model.pop(KEY, None)
    if name is None:
        name = DEFAULT if scene_name is None else scene_name
        name = check_name(name, f"{where}: '{KEY}'")
    else:
        name = check_name(name, f"{where} overrides: '{KEY}'")
        if scene_name is not None:
            check_name(scene_name, f"{where}: '{KEY}'")
    model = ModelParams()
    preset = preset_overrides(name)
    if preset:
        model = dataclasses.replace(model, **preset)
    model = with_overrides(model, scene_model, where)
    if overrides:
        model = with_overrides(model, overrides, f"{where} overrides")
    model = dataclasses.replace(model, preset=name)
    return model.validate(where)
