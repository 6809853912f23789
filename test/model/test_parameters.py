"""Parameters: defaults, YAML config, overrides and every bad-input message."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from viscobeam_ros.errors import ConfigError
from viscobeam_ros.io.config import load_config, parse_overrides, render_config_yaml
from viscobeam_ros.model.parameters import (MIN_SEGMENTS, ArmParameters, ParameterError,
                                            parameter_specs)
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.integrators import IntegrationError, make_stepper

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
        "model.geometric_stiffening", "payload.mass", "payload.inertia", "joint.flexible",
        "joint.stiffness", "joint.damping", "friction.coulomb", "friction.viscous",
        "friction.stiction", "sensors.encoder_counts", "sensors.velocity",
        "sensors.angle_noise", "sensors.velocity_noise", "sensors.tip_noise",
        "sensors.current_noise", "sensors.tip_bias", "sensors.tip_lowpass_hz",
        "sensors.delay_ticks", "sensors.seed", "actuator.mode",
        "actuator.current_bandwidth_hz", "actuator.current_limit",
        "actuator.voltage_resolution", "actuator.delay_ticks"]


def test_default_yaml_is_generated_from_the_specs():
    assert DEFAULT_YAML.read_text() == render_config_yaml(), \
        "config/default.yaml is stale: regenerate it with ./dev docs default-config"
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
    ("beam.length=0", "beam.length", "out of range"),
    ("beam.length=-1", "beam.length", "out of range"),
    ("beam.length=nan", "beam.length", "not finite"),
    ("beam.length=inf", "beam.length", "not finite"),
    ("beam.mass_per_length=0", "beam.mass_per_length", "out of range"),
    ("beam.youngs_modulus=-5", "beam.youngs_modulus", "out of range"),
    ("beam.second_moment=0", "beam.second_moment", "out of range"),
    ("beam.viscosity=-1", "beam.viscosity", ">= 0"),
    ("beam.hub_radius=-0.1", "beam.hub_radius", ">= 0"),
    ("hub.inertia=0", "hub.inertia", "out of range"),
    ("motor.resistance=0", "motor.resistance", "out of range"),
    ("motor.inductance=-1", "motor.inductance", "out of range"),
    ("motor.rotor_inertia=-1", "motor.rotor_inertia", ">= 0"),
    ("motor.gear_ratio=0", "motor.gear_ratio", "out of range"),
    ("motor.load_inertia=0", "motor.load_inertia", "out of range"),
    ("motor.torque_constant=abc", "motor.torque_constant", "must be a number"),
    ("model.stencil=upwind", "model.stencil", "central, paper"),
    ("model.geometric_stiffening=3", "model.geometric_stiffening", "boolean"),
    ("beam.length=true", "beam.length", "must be a number"),
    # absurd values the ranges used to let through (they crashed the model build)
    ("beam.length=1e-300", "beam.length", ">= 0.001"),
    ("beam.length=1e308", "beam.length", "<= 1000"),
    ("beam.viscosity=1e308", "beam.viscosity", "<= 1e+16"),
    ("beam.second_moment=1e300", "beam.second_moment", "<= 10"),
    ("beam.youngs_modulus=1e300", "beam.youngs_modulus", "<= 1e+13"),
    ("beam.mass_per_length=1e-300", "beam.mass_per_length", ">= 1e-06"),
    ("beam.hub_radius=1e300", "beam.hub_radius", "<= 100"),
    ("motor.inductance=1e-300", "motor.inductance", ">= 1e-09"),
    ("motor.torque_constant=1e300", "motor.torque_constant", "<= 1000"),
    ("motor.rotor_inertia=1e308", "motor.rotor_inertia", "<= 1000"),
    ("motor.gear_ratio=1e200", "motor.gear_ratio", "<= 100000"),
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
    with pytest.raises(ConfigError, match="cannot read config file .*nope.yaml"):
        load_config(tmp_path / "nope.yaml")


def test_bad_yaml_is_named(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("beam: [1, 2\n")
    with pytest.raises(ConfigError, match="bad.yaml is not valid YAML"):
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


# -- every range is finite, and every value in it builds a model or is refused by name -------
def _numeric_specs():
    """Every numeric spec a user can set: model keys, controller designs, node parameters."""
    from viscobeam_ros.control.design import LQGDesign, PDDesign
    specs = list(parameter_specs().values())
    for design in (PDDesign, LQGDesign):
        specs += list(design.specs().values())
    return [s for s in specs if s.kind in (int, float)]


def test_every_numeric_range_has_finite_bounds():
    unbounded = [s.key for s in _numeric_specs()
                 if s.low is None or s.high is None
                 or not (math.isfinite(s.low) and math.isfinite(s.high))]
    assert unbounded == []


def _corner_values():
    """(key, value) at each end of each model key's range (n kept small except once)."""
    for key, spec in parameter_specs().items():
        if spec.kind is float:
            yield key, float(spec.low)
            yield key, float(spec.high)
    yield "beam.segments", MIN_SEGMENTS


@pytest.mark.parametrize("key,value", list(_corner_values()))
@pytest.mark.parametrize("drive", ["motor", "torque"])
def test_range_ends_build_or_are_refused_by_name(key, value, drive):
    # Absurd but in-range values (a 1 mm beam of 1e13 Pa, a 1e-9 H armature, ...) either give
    # a model and a stepper, or the package's ParameterError naming what to change; never
    # ZeroDivisionError, OverflowError, LinAlgError or a non-finite matrix.
    params = ArmParameters().with_values({key: value})
    try:
        system = ArmSystem(params, drive)
        stepper = make_stepper(system, 1e-3)
    except ParameterError as exc:
        assert "=" in str(exc) or key in str(exc)
        return
    x = system.rest_state()
    u = np.ones(system.n_inputs)
    try:
        x = stepper.advance(x, u)
    except IntegrationError:
        return                           # refused at run time with the package's error
    assert np.all(np.isfinite(x))


def test_any_numeric_failure_of_the_build_becomes_a_parameter_error(monkeypatch):
    # The translation net under every build: an arithmetic failure inside the matrices (here
    # forced) reaches the user as the package's ParameterError naming the parameters farthest
    # from their defaults, not as ZeroDivisionError.
    from viscobeam_ros.model import beam

    def fail(params):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(beam.BeamHubModel, "from_parameters", fail)
    params = ArmParameters().with_values({"beam.length": 1e-3, "motor.inductance": 10.0})
    with pytest.raises(ParameterError) as err:
        ArmSystem(params, "motor")
    text = str(err.value)
    assert "cannot be built" in text and "division by zero" in text
    assert "beam.length = 0.001" in text and "motor.inductance = 10" in text
