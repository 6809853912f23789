"""SPEC grammar, key binding and sampling of ``viscobeam sweep`` (pure unit tests)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats

from viscobeam_ros.model.parameters import parameter_specs
from viscobeam_ros.sweep.definition import DefinitionError, make_vary
from viscobeam_ros.sweep.spec import (Distribution, GridAxis, SpecError, grid_values,
                                      parse_spec, sample_values)


def test_lists_and_ranges():
    assert parse_spec("1, 2.5,-3e2").values == (1.0, 2.5, -300.0)
    assert parse_spec("0:1:5").values == (0.0, 0.25, 0.5, 0.75, 1.0)
    log = parse_spec("log:1e-2:1e2:5").values
    np.testing.assert_allclose(log, [1e-2, 1e-1, 1.0, 1e1, 1e2], rtol=1e-15)
    assert log[0] == 1e-2 and log[-1] == 1e2          # the ends exactly as written
    assert parse_spec("true,False").values == (True, False)


def test_distributions():
    d = parse_spec("uniform( 0.8 , 1.2 )")
    assert isinstance(d, Distribution) and (d.name, d.first, d.second) == ("uniform", 0.8, 1.2)
    assert parse_spec("normal(1,0.1)").name == "normal"
    assert parse_spec("LogNormal(0,0.2)").name == "lognormal"


@pytest.mark.parametrize("text, words", [
    ("", "empty"), ("1,,2", "empty item"), ("a,b", "'a' is not a number"),
    ("nan", "finite"), ("1:2", "start:stop:count"), ("1:2:x", "not an integer"),
    ("1:2:1", "count must be"), ("log:0:1:3", "> 0"), ("gamma(1,2)", "unknown distribution"),
    ("uniform(2,1)", "a < b"), ("normal(0,0)", "sigma > 0"), ("lognormal(0,-1)", "sigma > 0"),
    ("normal(1)", "expected normal(mu,sigma)"), ("1:2:99999999", "count must be")])
def test_malformed_specs_are_refused_by_name(text, words):
    with pytest.raises(SpecError) as info:
        parse_spec(text)
    message = str(info.value)
    assert words in message and "\n" not in message
    if text:
        assert repr(text) in message


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40) | st.from_regex(r"(log:)?-?[0-9.e]{0,4}(:[0-9.e-]{0,4}){0,3}")
       | st.from_regex(r"[a-z]{0,9}\([0-9., e-]{0,12}\)"))
def test_any_text_is_a_valid_spec_or_a_clear_refusal(text):
    try:
        spec = parse_spec(text)
    except SpecError as exc:
        assert "SPEC" in str(exc) and "\n" not in str(exc)
        return
    if isinstance(spec, GridAxis):
        assert spec.values and all(isinstance(v, bool) or math.isfinite(v)
                                   for v in spec.values)
    else:
        assert math.isfinite(spec.first) and math.isfinite(spec.second)


def test_keys_are_bound_to_their_specs():
    v = make_vary("beam.segments", "4:16:4")
    assert v.spec.values == (4, 8, 12, 16) and all(type(x) is int for x in v.spec.values)
    assert make_vary("design.kp", "1,2", "pd").parameter.unit == "V/rad"
    for key in parameter_specs():            # every model key, whatever sections exist
        spec = parameter_specs()[key]
        if spec.kind in (float, int):
            assert make_vary(key, str(spec.default)).spec.values == (spec.default,)


@pytest.mark.parametrize("key, text, controller, words", [
    ("beam.viscosty", "1,2", None, "did you mean beam.viscosity"),
    ("design.kp", "1,2", None, "need --controller"),
    ("design.kq", "1,2", "pd", "did you mean design.kp"),
    ("beam.segments", "4.5,8", None, "beam.segments must be an integer"),
    ("beam.length", "-1,1", None, "out of range"),
    ("beam.length", "uniform(-1,1)", None, "out of range"),
    ("beam.segments", "uniform(4,8)", None, "real-valued key"),
    ("model.stencil", "1,2", None, "a sweep varies numbers and booleans"),
    ("beam.length", "1:2", None, "argument --vary beam.length=1:2: SPEC '1:2'"),
])
def test_bad_keys_and_values_name_the_key(key, text, controller, words):
    with pytest.raises(DefinitionError) as info:
        make_vary(key, text, controller)
    assert words in str(info.value)


def test_full_grid_first_axis_slowest():
    axes = [GridAxis("a", (1, 2)), GridAxis("b", (10, 20, 30))]
    assert grid_values(axes) == [(1, 10), (1, 20), (1, 30), (2, 10), (2, 20), (2, 30)]


def test_samples_are_a_function_of_the_seed():
    dists = [parse_spec("uniform(0,1)"), parse_spec("normal(5,2)")]
    a = sample_values(dists, 50, seed=3)
    assert np.array_equal(a, sample_values(dists, 50, seed=3))
    assert not np.array_equal(a, sample_values(dists, 50, seed=4))
    assert np.array_equal(sample_values(dists, 50, 3, True), sample_values(dists, 50, 3, True))


def test_latin_hypercube_puts_one_sample_in_each_stratum():
    n = 64
    u = sample_values([parse_spec("uniform(0,1)")] * 3, n, seed=1, latin_hypercube=True)
    for column in u.T:
        assert sorted(np.floor(column * n).astype(int)) == list(range(n))


def test_inverse_cdfs_match_scipy():
    # an independent implementation of each quantile function (scipy.stats)
    u = np.linspace(0.01, 0.99, 41)
    np.testing.assert_allclose(parse_spec("normal(2,0.5)").ppf(u),
                               stats.norm(2, 0.5).ppf(u), rtol=1e-13)
    np.testing.assert_allclose(parse_spec("lognormal(0.3,0.2)").ppf(u),
                               stats.lognorm(0.2, scale=math.exp(0.3)).ppf(u), rtol=1e-13)
    np.testing.assert_allclose(parse_spec("uniform(-1,3)").ppf(u),
                               stats.uniform(-1, 4).ppf(u), rtol=1e-15)
    assert np.isfinite(parse_spec("normal(0,1)").ppf(np.array([0.0]))).all()
