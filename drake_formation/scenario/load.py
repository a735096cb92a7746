"""Loading scenarios from files, YAML text and the bundled files, with
``KEY=VALUE`` overrides; writing them back as YAML.

A scenario file is YAML whose top-level keys are scenario names; each value
is one scenario, loaded into :class:`Scenario` with
``pydrake.common.yaml.yaml_load_typed`` (unknown keys are errors). Root keys
that begin with an underscore are private (YAML anchors to share parts) and
are not scenarios. A file whose top-level keys are the fields of
:class:`Scenario` (``duration``, ``robots``, ...) holds one unnamed scenario,
named after the file's stem; this is what :func:`scenario_to_yaml` writes
without a name.

Loading runs in three steps, so that every error names the dotted path of the
field and the bad value in one line (:class:`ScenarioError`):

1. the raw YAML (after ``KEY=VALUE`` overrides) is checked against the
   dataclass type hints: unknown keys, wrong types, null and non-finite
   numbers; integers written for real-valued fields become floats;
2. ``yaml_load_typed`` builds the dataclasses, starting from a
   ``SimulatorConfig`` whose defaults depend on ``controller.mode``;
3. schedules written as bare numbers become constant :class:`Schedule`
   instances, and :func:`validate` checks ranges and sizes.

``yaml_load_typed`` alone would do steps 2 and 3, but its messages name
neither the field's path nor, for a wrong type, the field ("could not
convert string to float: 'x'"); step 1 is there for the messages.
"""

import copy
import dataclasses
import difflib
import importlib.resources
import math
import os
import re
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import (
    yaml_dump,
    yaml_dump_typed,
    yaml_load_data,
    yaml_load_typed,
)

from drake_formation.model.schedules import Schedule
from drake_formation.scenario._common import (
    DISTRIBUTIONS,
    LARGEST,
    MAX_DOCUMENT_CHARS,
    ScenarioError,
    as_schedule,
    is_number,
    join,
    one_line,
    show,
    suggestion,
)
from drake_formation.scenario.schema import (
    Controller,
    Scenario,
    default_simulator_config,
)
from drake_formation.scenario.validate import validate

# PyYAML reads YAML 1.1, where `1e-3` (no dot) is a string, not a float; such
# strings are accepted wherever a number is expected.
_EXPONENT_NUMBER = re.compile(r"[-+]?(\d+(\.\d*)?|\.\d+)[eE][-+]?\d+")


_UnionType = type(int | str)


def _struct_fields(schema) -> dict | None:
    """Returns {name: type} of a dataclass or a bound Drake struct, else None."""
    if dataclasses.is_dataclass(schema) and isinstance(schema, type):
        return typing.get_type_hints(schema)
    fields = getattr(schema, "__fields__", None)
    if isinstance(schema, type) and fields is not None:
        return {field.name: field.type for field in fields}
    return None


def _required_fields(schema) -> list[str]:
    if not dataclasses.is_dataclass(schema):
        return []
    return [f.name for f in dataclasses.fields(schema) if f.metadata.get("required")]


def _describe(schema) -> str:
    """Returns what a value of ``schema`` looks like in YAML, in words."""
    if schema is float:
        return "a number"
    if schema is int:
        return "an integer"
    if schema is str:
        return "a string"
    if schema is bool:
        return "true or false"
    if schema is type(None):
        return "null"
    if typing.get_origin(schema) is list:
        return "a list"
    if typing.get_origin(schema) in (typing.Union, _UnionType):
        return " or ".join(_describe(alt) for alt in typing.get_args(schema))
    if schema is Schedule:
        return "a schedule mapping {initial, final, profile, rate}"
    if schema in DISTRIBUTIONS:
        return f"!{schema.__name__} {{{', '.join(f.name for f in schema.__fields__)}}}"
    return "a mapping"


def _tag(value):
    """Returns a raw mapping's YAML tag without the '!', or None."""
    return value.get("_tag", "!")[1:] or None if isinstance(value, dict) else None


def _shape_matches(schema, value) -> bool:
    """Returns whether ``value`` has the YAML shape of ``schema``."""
    if isinstance(value, dict) and _tag(value) is not None:
        return getattr(schema, "__name__", None) == _tag(value)
    if schema is float:
        return is_number(value) or (
            isinstance(value, str) and _EXPONENT_NUMBER.fullmatch(value) is not None
        )
    if schema is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if schema is str:
        return isinstance(value, str)
    if schema is bool:
        return isinstance(value, bool)
    if schema is type(None):
        return value is None
    if typing.get_origin(schema) is list:
        return isinstance(value, list)
    return isinstance(value, dict)


def _check_raw(value, schema, path: str):
    """Checks raw YAML data against ``schema`` and returns a normalized copy.

    Raises ScenarioError naming ``path`` for unknown or missing keys, wrong
    types, null and non-finite numbers. Integers for float fields become
    floats, and number strings such as ``1e-3`` become numbers.
    """
    where = path or "scenario"
    origin = typing.get_origin(schema)
    if origin in (typing.Union, _UnionType):
        for alternative in typing.get_args(schema):
            if _shape_matches(alternative, value):
                return _check_raw(value, alternative, path)
        raise ScenarioError(f"{where} must be {_describe(schema)}, got {show(value)}")
    if not _shape_matches(schema, value):
        raise ScenarioError(f"{where} must be {_describe(schema)}, got {show(value)}")
    if schema is float:
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            number = math.inf
        if not math.isfinite(number):
            raise ScenarioError(f"{where} must be finite, got {show(value)}")
        if abs(number) > LARGEST:
            raise ScenarioError(
                f"{where} must be in [-{LARGEST:g}, {LARGEST:g}], got {show(number)}"
            )
        return number
    if schema in (int, str, bool, type(None)):
        return value
    if origin is list:
        (item_schema,) = typing.get_args(schema)
        return [
            _check_raw(item, item_schema, f"{path}[{k}]")
            for k, item in enumerate(value)
        ]
    fields = _struct_fields(schema)
    if fields is None:
        raise NotImplementedError(f"unsupported schema type {schema!r} at {where}")
    result = {}
    if "_tag" in value:
        result["_tag"] = value["_tag"]
    for key, item in value.items():
        if key == "_tag":
            continue
        if key not in fields:
            raise ScenarioError(
                f"unknown key {join(path, key)!r}{suggestion(path, key, fields)}"
            )
        result[key] = _check_raw(item, fields[key], join(path, key))
    for key in _required_fields(schema):
        if key not in value:
            raise ScenarioError(f"{join(path, key)} is required")
    if schema is Schedule:
        # A schedule mapping is complete: unwritten keys take the Schedule
        # defaults, not those of the field's default schedule.
        result = {**dataclasses.asdict(Schedule()), **result}
    return result


def _struct_alternative(schema):
    """Returns the struct type inside ``schema`` (itself or a Union member)."""
    if typing.get_origin(schema) in (typing.Union, _UnionType):
        for alternative in typing.get_args(schema):
            if _struct_fields(alternative) is not None:
                return alternative
        return None
    return schema if _struct_fields(schema) is not None else None


def _apply_override(raw: dict, override: str) -> None:
    """Applies one ``KEY=VALUE`` override (dotted KEY, YAML VALUE) to ``raw``."""
    if not isinstance(override, str):
        raise ScenarioError(
            f"override must be a 'KEY=VALUE' string, got {show(override)}"
        )
    key, sep, value_text = override.partition("=")
    key = key.strip()
    if len(value_text) > MAX_DOCUMENT_CHARS:
        raise ScenarioError(
            f"override {key!r}: VALUE must be at most {MAX_DOCUMENT_CHARS:,} "
            f"characters, got {len(value_text):,}"
        )
    if not sep or not key:
        raise ScenarioError(
            f"override {override!r} must have the form KEY=VALUE, "
            "e.g. controller.beta=0"
        )
    value = _load_yaml(value_text, origin=f"override {override!r}: VALUE", private=True)
    parts = key.split(".")
    node, schema, path = raw, Scenario, ""
    default = Scenario()
    for depth, part in enumerate(parts):
        fields = _struct_fields(schema)
        if part not in fields:
            raise ScenarioError(
                f"override {override!r}: unknown key {join(path, part)!r}"
                f"{suggestion(path, part, fields)}"
            )
        path = join(path, part)
        if depth == len(parts) - 1:
            node[part] = value
            return
        sub_schema = _struct_alternative(fields[part])
        if sub_schema is None:
            raise ScenarioError(f"override {override!r}: {path} has no sub-keys")
        default = getattr(default, part, None)
        child = node.get(part, {})
        if sub_schema is Schedule and is_number(child):
            # A schedule written as a bare number is {initial: number}.
            child = {"initial": child}
        elif sub_schema is Schedule and part not in node:
            # Edit the field's default schedule.
            child = dataclasses.asdict(as_schedule(default))
        if not isinstance(child, dict):
            raise ScenarioError(
                f"override {override!r}: {path} must be a mapping, got {show(child)}"
            )
        node[part] = child
        node, schema = child, sub_schema


def _load_yaml(text: str, *, origin: str, private: bool = False):
    """Returns the data of YAML ``text`` (``yaml_load_data``), refusing what
    PyYAML accepts or reports obscurely: a key given twice in one mapping
    (PyYAML keeps the last one silently) and a tab used for indentation."""
    try:
        data = yaml_load_data(text, private=private)
        _check_unique_keys(yaml.compose(text, Loader=yaml.SafeLoader), origin)
    except yaml.YAMLError as error:
        problem = getattr(error, "problem", "") or ""
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        if "'\\t'" in problem:
            raise ScenarioError(
                f"{origin}: {where}a tab character; YAML indents with spaces "
                "only (replace the tab with spaces)"
            ) from error
        raise ScenarioError(f"{origin}: invalid YAML: {one_line(error)}") from error
    return data


def _check_unique_keys(root, origin: str) -> None:
    """Raises ScenarioError for a mapping that gives one key twice. Keys
    merged in with ``<<: *anchor`` may be overridden; that is YAML's rule."""
    seen, stack = set(), [(root, "")]
    while stack:
        node, path = stack.pop()
        # An alias reuses its anchor's node; each node is checked once.
        if node is None or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            stack.extend((item, f"{path}[{k}]") for k, item in enumerate(node.value))
        elif isinstance(node, yaml.MappingNode):
            lines = {}
            for key, value in node.value:
                name = key.value if isinstance(key, yaml.ScalarNode) else None
                if name == "<<" or name is None:
                    stack.append((value, path))
                    continue
                if name in lines:
                    raise ScenarioError(
                        f"{origin}: line {key.start_mark.line + 1}: key "
                        f"{join(path, name)!r} is given twice (first on line "
                        f"{lines[name]}); YAML would keep only the last"
                    )
                lines[name] = key.start_mark.line + 1
                stack.append((value, join(path, name)))


def _parse_document(text: str, *, origin: str, stem: str) -> dict:
    """Returns {scenario name: raw scenario} of one YAML document."""
    if len(text) > MAX_DOCUMENT_CHARS:
        raise ScenarioError(
            f"{origin} must be at most {MAX_DOCUMENT_CHARS:,} characters of "
            f"YAML, got {len(text):,}"
        )
    document = _load_yaml(text, origin=origin)
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ScenarioError(
            f"{origin}: the top level must map scenario names to scenarios, "
            f"got {show(document)}"
        )
    scenario_fields = _struct_fields(Scenario)
    if any(key in scenario_fields for key in document):
        return {stem: document}
    for name in document:
        if not isinstance(name, str):
            raise ScenarioError(
                f"{origin}: scenario names must be strings, got {show(name)}"
            )
    return dict(document)


def _bundled_documents() -> dict:
    """Returns {name: raw scenario} across the bundled YAML files."""
    folder = importlib.resources.files("drake_formation").joinpath("scenarios")
    result = {}
    origins = {}
    for entry in sorted(folder.iterdir(), key=lambda entry: entry.name):
        if not (entry.name.endswith(".yaml") and entry.is_file()):
            continue
        origin = f"bundled {entry.name}"
        stem = entry.name[: -len(".yaml")]
        for name, raw in _parse_document(
            entry.read_text(encoding="utf-8"), origin=origin, stem=stem
        ).items():
            if name in result:
                raise ScenarioError(
                    f"scenario {name!r} is defined in both {origins[name]} and {origin}"
                )
            result[name] = raw
            origins[name] = origin
    return result


def _read(source, data) -> tuple[dict, str]:
    """Returns ({name: raw scenario}, a label of where they came from)."""
    if source is not None and data is not None:
        raise TypeError("pass at most one of source and data")
    if data is not None:
        return _parse_document(data, origin="the YAML data", stem=""), "the YAML data"
    if source is None:
        return _bundled_documents(), "the bundled scenarios"
    if not isinstance(source, str | os.PathLike):
        raise TypeError(f"source must be a path or None, got {type(source).__name__}")
    path = Path(source)
    try:
        size = path.stat().st_size
        if size > MAX_DOCUMENT_CHARS:
            raise ScenarioError(
                f"scenario file {str(path)!r} must be at most "
                f"{MAX_DOCUMENT_CHARS:,} bytes, got {size:,}"
            )
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(
            f"cannot read scenario file {str(path)!r}: {error.strerror or error}"
        ) from error
    except UnicodeDecodeError as error:
        raise ScenarioError(
            f"cannot read scenario file {str(path)!r}: not UTF-8 text ({error.reason} "
            f"at byte {error.start})"
        ) from error
    return _parse_document(text, origin=str(path), stem=path.stem), str(path)


def _check_overrides(overrides) -> None:
    if isinstance(overrides, str):
        raise ScenarioError(
            f"overrides must be a list of 'KEY=VALUE' strings, got the single "
            f"string {overrides!r}"
        )


def _build(raw, overrides, name: str = "") -> Scenario:
    """Returns the validated Scenario of a raw scenario and overrides."""
    raw = {} if raw is None else copy.deepcopy(raw)
    if not isinstance(raw, dict):
        label = f"scenario {name!r}" if name else "scenario"
        raise ScenarioError(f"{label} must be a mapping, got {show(raw)}")
    for override in overrides:
        _apply_override(raw, override)
    clean = _check_raw(raw, Scenario, "")
    controller = clean.get("controller", {})
    defaults = Scenario(
        simulator_config=default_simulator_config(
            mode=controller.get("mode", Controller.mode),
            period=controller.get("period", Controller.period),
        )
    )
    try:
        scenario = yaml_load_typed(
            schema=Scenario, data=yaml_dump(clean), defaults=defaults
        )
    except Exception as error:
        raise ScenarioError(f"cannot load scenario: {one_line(error)}") from error
    formation = scenario.formation
    for name in ("a", "b", "m", "center_x", "center_y"):
        setattr(formation, name, as_schedule(getattr(formation, name)))
    formation.phase_deg = [as_schedule(phase) for phase in formation.phase_deg]
    validate(scenario)
    return scenario


def list_scenarios(source=None, *, data: str | None = None) -> list[str]:
    """Returns the sorted scenario names in a file, YAML text, or (with
    neither) the bundled files."""
    documents, _ = _read(source, data)
    return sorted(documents)


def list_bundled_scenarios() -> list[str]:
    """Returns the sorted names of the bundled scenarios."""
    return list_scenarios()


def load_scenario(
    source=None,
    *,
    data: str | None = None,
    name: str | None = None,
    overrides: typing.Sequence[str] = (),
) -> Scenario:
    """Returns one validated scenario.

    Args:
        source: a YAML file path; None (and no ``data``) means the bundled
            scenarios, looked up across all bundled files.
        data: YAML text instead of a file.
        name: the scenario's name; may be omitted if there is only one.
        overrides: ``KEY=VALUE`` strings with dotted keys and YAML values
            (``controller.beta=0``, ``robots.mass=[1, 2, 3]``), applied in
            order to the raw YAML before loading.

    Raises:
        ScenarioError: one line naming the field path and the bad value.
    """
    _check_overrides(overrides)
    documents, origin = _read(source, data)
    available = ", ".join(sorted(documents))
    if name is None:
        if len(documents) == 1:
            (name,) = documents
        elif not documents:
            raise ScenarioError(f"{origin} holds no scenarios")
        else:
            raise ScenarioError(
                f"{origin} holds several scenarios; choose one by name: {available}"
            )
    if name not in documents:
        close = difflib.get_close_matches(str(name), list(documents), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ScenarioError(
            f"unknown scenario {name!r}; available: {available or 'none'}{hint}"
        )
    return _build(documents[name], overrides, name)


def load_scenarios(
    source=None, *, data: str | None = None, overrides: typing.Sequence[str] = ()
) -> dict[str, Scenario]:
    """Returns {name: validated scenario} of every scenario in a file, YAML
    text, or (with neither) the bundled files, each with ``overrides``.

    Error messages begin with the scenario's name.
    """
    _check_overrides(overrides)
    documents, _ = _read(source, data)
    result = {}
    for name, raw in documents.items():
        try:
            result[name] = _build(raw, overrides, name)
        except ScenarioError as error:
            raise ScenarioError(f"scenario {name!r}: {error}") from error
    return result


def scenario_to_yaml(scenario: Scenario, name: str | None = None) -> str:
    """Returns the YAML text of ``scenario`` with every field written out,
    nested under ``name`` if given; loading it gives an equal Scenario."""
    text = yaml_dump_typed(scenario, schema=Scenario, child_name=name)
    # yaml_dump_typed tags numbers of `list[float] | float` fields as
    # `!!float '0.1'`; re-emit the same data untagged and compact (with
    # libyaml: a fleet's lists make the pure-Python parser take seconds).
    plain = yaml.load(text, Loader=_TagLoader)
    return yaml.dump(plain, Dumper=_TagDumper, sort_keys=False, default_flow_style=None)


class _Tagged(dict):
    """A mapping written with a YAML tag (a schema distribution)."""

    def __init__(self, tag, items):
        super().__init__(items)
        self.tag = tag


_Loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _TagLoader(_Loader):
    pass


class _TagDumper(_Dumper):
    pass


_TagLoader.add_multi_constructor(
    "!",
    lambda loader, suffix, node: _Tagged(
        "!" + suffix, loader.construct_mapping(node, deep=True)
    ),
)
_TagDumper.add_representer(
    _Tagged, lambda dumper, data: dumper.represent_mapping(data.tag, dict(data))
)


def select_scenarios(source=None, *, name=None, overrides=()) -> dict:
    """Returns {name: Scenario} that a command's SCENARIO argument names.

    Args:
        source: a scenario YAML file, a bundled scenario's name, or None for
            every bundled scenario (or only ``name``). A value that names an
            existing file, ends in ``.yaml``/``.yml`` or holds a path
            separator is a file.
        name: the scenario to take from the file (or the bundled one).
        overrides: ``KEY=VALUE`` strings applied to each scenario.

    The order is that of the file (bundled: of the bundled files).

    Raises:
        ScenarioError: one line naming the scenario, field or file.
    """
    overrides = list(overrides)
    is_file = source is not None and (
        os.path.exists(source)
        or source.endswith((".yaml", ".yml"))
        or os.sep in source
        or (os.altsep is not None and os.altsep in source)
    )
    if source is not None and not is_file:
        if name is not None:
            raise ScenarioError(
                f"give a bundled scenario either as SCENARIO ({source!r}) or "
                f"with --scenario ({name!r}), not both"
            )
        name, source = source, None
    if name is not None:
        return {name: load_scenario(source, name=name, overrides=overrides)}
    scenarios = load_scenarios(source, overrides=overrides)
    if not scenarios:
        where = source if source is not None else "the bundled files"
        raise ScenarioError(f"{where} holds no scenarios")
    return scenarios
