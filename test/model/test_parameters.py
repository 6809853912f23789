"""Parameters: defaults, YAML config, overrides and every bad-input message."""

import dataclasses
from pathlib import Path

import pytest

from viscobeam_ros.io.config import load_config, parse_overrides, render_config_yaml
from viscobeam_ros.model.parameters import ArmParameters, ParameterError, parameter_specs
from viscobeam_ros.model.system import ArmSystem

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_YAML = ROOT / "config" / "default.yaml"


def test_defaults_are_table_1_and_section_6():
    p = ArmParameters()
    assert (p.beam.length, p.beam.mass_per_length, p.beam.youngs_modulus) == (1.0, 1.0, 1e6)
    assert p.beam.flexural_rigidity == pytest.approx(1480.0)      # notes 2: I = 1.48e-3 m^4
    assert p.beam.step == pytest.approx(0.125)                    # notes 1: h = L / n
    assert (p.beam.hub_radius, p.hub.inertia, p.beam.segments) == (0.075, 0.0174, 8)
    m = p.motor
    assert (m.torque_constant, m.resistance, m.inductance) == (0.05, 1.2, 0.05)
    assert (m.rotor_inertia, m.gear_ratio, m.load_inertia) == (8e-4, 12.0, 0.02)
    assert m.effective_inertia == pytest.approx(0.1352)           # notes: J_e = 0.1352
    assert (p.model.stencil, p.model.geometric_stiffening) == ("central", True)


def test_keys_are_exactly_the_documented_ones():
    assert list(parameter_specs()) == [
        "beam.length", "beam.mass_per_length", "beam.youngs_modulus", "beam.second_moment",
        "beam.viscosity", "beam.hub_radius", "beam.segments", "hub.inertia",
        "motor.torque_constant", "motor.resistance", "motor.inductance", "motor.rotor_inertia",
        "motor.gear_ratio", "motor.load_inertia", "model.stencil",
        "model.geometric_stiffening"]


def test_default_yaml_is_generated_from_the_specs():
    assert DEFAULT_YAML.read_text() == render_config_yaml(), \
        "config/default.yaml is stale: regenerate it with render_config_yaml()"
    assert load_config(DEFAULT_YAML) == ArmParameters()


def test_parameters_are_frozen():
    p = ArmParameters()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.beam.length = 2.0


def test_yaml_file_and_overrides(tmp_path):
    cfg = tmp_path / "arm.yaml"
    cfg.write_text("beam:\n  viscosity: 0\n  segments: 16\nmodel:\n  stencil: paper\n")
    p = load_config(cfg, ["beam.length=2", "model.geometric_stiffening=false",
                          "motor.gear_ratio=1e1"])
    assert p.beam.viscosity == 0.0 and isinstance(p.beam.viscosity, float)
    assert p.beam.segments == 16 and p.model.stencil == "paper"
    assert p.beam.length == 2.0 and p.model.geometric_stiffening is False
    assert p.motor.gear_ratio == 10.0


def test_dotted_keys_in_a_file(tmp_path):
    cfg = tmp_path / "flat.yaml"
    cfg.write_text("beam.segments: 12\n")
    assert load_config(cfg).beam.segments == 12


def test_round_trip_flat():
    p = ArmParameters().with_values({"beam.segments": 32, "hub.inertia": 1.0})
    assert ArmParameters().with_values(p.to_flat()) == p


BAD_VALUES = [
    ("beam.segments=3", "beam.segments", ">= 4"),
    ("beam.segments=8.5", "beam.segments", "integer"),
    ("beam.length=0", "beam.length", "> 0"),
    ("beam.length=-1", "beam.length", "> 0"),
    ("beam.length=nan", "beam.length", "not finite"),
    ("beam.length=inf", "beam.length", "not finite"),
    ("beam.mass_per_length=0", "beam.mass_per_length", "> 0"),
    ("beam.youngs_modulus=-5", "beam.youngs_modulus", "> 0"),
    ("beam.second_moment=0", "beam.second_moment", "> 0"),
    ("beam.viscosity=-1", "beam.viscosity", ">= 0"),
    ("beam.hub_radius=-0.1", "beam.hub_radius", ">= 0"),
    ("hub.inertia=0", "hub.inertia", "> 0"),
    ("motor.resistance=0", "motor.resistance", "> 0"),
    ("motor.inductance=-1", "motor.inductance", "> 0"),
    ("motor.rotor_inertia=-1", "motor.rotor_inertia", ">= 0"),
    ("motor.gear_ratio=0", "motor.gear_ratio", "> 0"),
    ("motor.load_inertia=0", "motor.load_inertia", "> 0"),
    ("motor.torque_constant=abc", "motor.torque_constant", "must be a number"),
    ("model.stencil=upwind", "model.stencil", "central, paper"),
    ("model.geometric_stiffening=3", "model.geometric_stiffening", "boolean"),
    ("beam.length=true", "beam.length", "must be a number"),
]


@pytest.mark.parametrize("override,key,allowed", BAD_VALUES)
def test_bad_value_names_key_and_range(override, key, allowed):
    with pytest.raises(ParameterError) as err:
        load_config(None, [override])
    assert key in str(err.value) and allowed in str(err.value)


def test_unknown_key_suggests_the_right_one():
    with pytest.raises(ParameterError, match=r"unknown parameter 'beam.lenght'.*beam.length"):
        load_config(None, ["beam.lenght=1"])


def test_override_without_equals():
    with pytest.raises(ParameterError, match="KEY=VALUE"):
        parse_overrides(["beam.length"])


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ParameterError, match="cannot read config file .*nope.yaml"):
        load_config(tmp_path / "nope.yaml")


def test_bad_yaml_is_named(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("beam: [1, 2\n")
    with pytest.raises(ParameterError, match="bad.yaml is not valid YAML"):
        load_config(cfg)


@pytest.mark.parametrize("text,where", [("- 1\n- 2\n", "top level"),
                                        ("beam: 3\n", "unknown parameter 'beam'")])
def test_yaml_of_the_wrong_shape(tmp_path, text, where):
    cfg = tmp_path / "shape.yaml"
    cfg.write_text(text)
    with pytest.raises(ParameterError, match=where):
        load_config(cfg)


def test_wrong_type_in_file(tmp_path):
    cfg = tmp_path / "t.yaml"
    cfg.write_text("beam:\n  segments: eight\n")
    with pytest.raises(ParameterError, match="beam.segments must be an integer"):
        load_config(cfg)


def test_hub_too_light_for_the_discretisation():
    # With a very light hub the lumped beam inertia exceeds the exact one and M(0) would be
    # indefinite: refused with the key named.
    p = ArmParameters().with_values({"hub.inertia": 1e-4, "beam.segments": 4})
    with pytest.raises(ParameterError, match="hub.inertia"):
        ArmSystem(p, "torque")
