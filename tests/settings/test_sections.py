"""The typed settings: defaults against configs/*.toml, the generated check, the schema."""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import pytest

import ursafe.configcheck
from ursafe.config import CONFIG_DIR, DEFAULT_CONFIG, load_config
from ursafe.errors import InputError
from ursafe.io import read_toml
from ursafe.settings import SECTIONS, Settings, fields_of, load_settings
from ursafe.settings import choices as ch
from ursafe.settings.core import Section
from ursafe.settings.schema import SCHEMA_PATH, config_schema, schema_text

#: fields with no key in configs/ur10e.toml: the real logs' and other sources' keys, and
#: simulator settings the workflows set (each stays documented in its section class)
NOT_IN_DEFAULT_TOML = {
    "simulation": {"friction", "stribeck_fs", "stribeck_vs", "friction_scale", "speed"},
    "identify": {
        "data_dir", "identification", "unloaded", "loaded", "validation", "jointwise", "rows"
    },
    "reproduce": {"free", "global_free", "hard", "soft", "duration"},
    "run": {"duration"},
}  # fmt: skip


def _plain(v):
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _table(doc: dict, name: str) -> dict:
    node = doc
    for part in name.split("."):
        node = node[part]
    return node


@pytest.mark.parametrize("name", sorted(SECTIONS))
def test_defaults_equal_the_builtin_toml(name: str) -> None:
    doc = read_toml(DEFAULT_CONFIG)
    table = _table(doc, name)
    fields = fields_of(SECTIONS[name])
    toml_keys = {
        k for k, v in table.items() if not (isinstance(v, dict) and f"{name}.{k}" in SECTIONS)
    }
    assert toml_keys <= set(fields), f"[{name}] keys without a field: {toml_keys - set(fields)}"
    missing = set(fields) - toml_keys - {k for k in fields if f"{name}.{k}" in SECTIONS}
    assert missing == NOT_IN_DEFAULT_TOML.get(name, set()), f"[{name}] fields not in the TOML"
    for key in toml_keys:
        default = fields[key][2]
        want = table[key]
        assert _plain(default) == want, f"[{name}] {key}: class {default!r}, TOML {want!r}"


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.toml")), ids=lambda p: p.name)
def test_every_committed_config_is_valid(path: Path) -> None:
    Settings.check(read_toml(path), str(path))
    robot = read_toml(path).get("model", {}).get("robot")
    s = load_settings(path if path != DEFAULT_CONFIG else None, robot)
    assert isinstance(s.estimation.drive_gain_prior.nominal, tuple)


def test_built_once_and_typed() -> None:
    s = load_settings(CONFIG_DIR / "ur10e-real.toml")
    assert s.identify.source == "logs"
    assert s.identify.rows["validation"] == (700, 4200)
    assert s.processing.trim_start == 0.5
    assert isinstance(s.processing.velocity_cutoff, float)
    assert s.import_.limits.qd == 20.0
    # ints of a float field become floats; lists become tuples (frozen)
    t = Settings.from_config({"processing": {"velocity_cutoff": 7}})
    assert isinstance(t.processing.velocity_cutoff, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.processing.order = 3  # type: ignore[misc]


def test_round_trip() -> None:
    s = load_settings(CONFIG_DIR / "ur10e-real.toml")
    again = Settings.from_config(s.to_mapping())
    assert again == s
    assert Settings.from_config(s) is s


def test_replace_is_checked() -> None:
    s = load_settings()
    assert s.processing.replace(order=3).order == 3
    with pytest.raises(InputError, match=r"\[processing\] order = 0: must be between 1 and 10"):
        s.processing.replace(order=0)


@pytest.mark.parametrize(
    "section, key, bad",
    [
        (name, key, bad)
        for name, cls in sorted(SECTIONS.items())
        for key, (tp, spec, default) in fields_of(cls).items()
        for bad in ([spec.choices and "not-a-choice"] if spec.choices else [])
        + ([-1e9] if spec.ge is not None or spec.gt is not None else [])
        + ([1e12] if spec.le is not None or spec.lt is not None else [])
    ],
)
def test_every_declared_choice_and_range_is_enforced(section: str, key: str, bad) -> None:
    """For every field with choices or bounds, an out-of-range user value is refused by
    the config check, naming [section] key (the rules come from the declarations)."""
    tp, _spec, default = fields_of(SECTIONS[section])[key]
    if isinstance(default, tuple):
        value = [bad] * max(1, len(default))
    elif isinstance(default, dict):
        value = {"1": bad}
    else:
        value = bad
    user: dict = {}
    node = user
    parts = section.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = {key: value}
    with pytest.raises(InputError, match=rf"my\.toml: \[{section}\] {key} = "):
        ursafe.configcheck.check_config(user, "my.toml")


def test_configcheck_has_no_hand_written_choice_list() -> None:
    """No literal tuple, list or set of two or more strings in configcheck: every choice
    comes from the section classes or the observer classes."""
    tree = ast.parse(Path(ursafe.configcheck.__file__).read_text())
    lists = [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Tuple | ast.List | ast.Set)
        and sum(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts) >= 2
    ]
    assert not lists, f"choice lists at configcheck.py lines {lists}"


def test_the_code_acts_on_the_declared_choices() -> None:
    from ursafe.detection.specs import THRESHOLD_KINDS
    from ursafe.estimation.drive_gains import METHODS as GAIN_METHODS
    from ursafe.estimation.estimate import METHODS
    from ursafe.experiment.simulate import INTEGRATORS
    from ursafe.fleet.workflow import FORMATS
    from ursafe.observers import OBSERVERS
    from ursafe.trajectory.optimize import OBJECTIVES

    assert METHODS is ch.ESTIMATION_METHODS
    assert GAIN_METHODS is ch.DRIVE_GAIN_METHODS
    assert INTEGRATORS is ch.INTEGRATORS
    assert OBJECTIVES is ch.OBJECTIVES
    assert FORMATS is ch.EVENT_FORMATS
    assert THRESHOLD_KINDS is ch.THRESHOLD_KINDS
    assert OBSERVERS["ndob"].choices["gain"] is ch.NDOB_GAINS


def test_observer_constraints_come_from_the_observer_classes(monkeypatch) -> None:
    from ursafe.observers import OBSERVERS

    cls = OBSERVERS["filtered"]
    ursafe.configcheck.check_config({"observers": {"filtered": {"cutoff": 5.0}}}, "a.toml")
    monkeypatch.setattr(cls, "positive", frozenset())
    # without the class's declaration a negative cut-off is no longer refused here
    ursafe.configcheck.check_config({"observers": {"filtered": {"cutoff": -5.0}}}, "a.toml")
    monkeypatch.setattr(cls, "positive", frozenset({"cutoff"}))
    with pytest.raises(InputError, match=r"\[observers.filtered\] cutoff = -5.0: expected > 0"):
        ursafe.configcheck.check_config({"observers": {"filtered": {"cutoff": -5.0}}}, "a.toml")


def test_schema_is_committed_and_current() -> None:
    assert SCHEMA_PATH.read_text() == schema_text(), (
        "docs/config.schema.json is stale: "
        "python -m ursafe.settings.schema > docs/config.schema.json"
    )


def test_schema_states_types_choices_ranges_and_defaults() -> None:
    sch = config_schema()
    est = sch["properties"]["estimation"]["properties"]
    assert est["method"]["enum"] == list(ch.ESTIMATION_METHODS)
    assert est["method"]["default"] == "pc"
    proc = sch["properties"]["processing"]["properties"]
    assert proc["order"] == {**proc["order"], "type": "integer", "minimum": 1, "maximum": 10}
    assert (
        sch["properties"]["import"]["properties"]["limits"]["properties"]["q"]["exclusiveMinimum"]
        == 0
    )
    assert sch["properties"]["processing"]["additionalProperties"] is False
    assert "additionalProperties" not in sch["properties"]["identify"]  # free keys
    json.dumps(sch)  # JSON-able


def test_schema_defaults_are_the_default_config() -> None:
    """Every default the schema states is the built-in config's value."""
    doc = read_toml(DEFAULT_CONFIG)

    def walk(node: dict, table: dict, where: str) -> None:
        for key, sub in node.get("properties", {}).items():
            if key not in table:
                continue
            if "properties" in sub:
                walk(sub, table[key], f"{where}.{key}")
            else:
                assert sub["default"] == table[key], f"{where}.{key}"

    walk(config_schema(), doc, "")


def test_sections_are_frozen_dataclasses_with_documented_fields() -> None:
    for name, cls in SECTIONS.items():
        assert issubclass(cls, Section) and dataclasses.is_dataclass(cls)
        assert cls.NAME == name and cls.DOC, name
        for key, (_tp, spec, _d) in fields_of(cls).items():
            assert spec.doc, f"[{name}] {key} has no documentation"


def test_load_config_and_settings_agree() -> None:
    cfg = load_config(CONFIG_DIR / "ur10e-real.toml")
    assert Settings.from_config(cfg) == load_settings(CONFIG_DIR / "ur10e-real.toml")
