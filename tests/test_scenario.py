"""Scenarios: presets, the TOML format and every bad input (docs/scenario-file.md)."""

import math
import re

import numpy as np
import pytest

import sff_jax as sj

VALID_TOML = """\
[chief]
a_km = 10000.0
e = 0.15
i_deg = 0.0
raan_deg = 0.0
argp_deg = 0.0
nu0_deg = 10.0
[deputy.initial]
rho_km = 0.5
theta_deg = 45.0
a_km = 0.0
b_km = 0.0
m = 1.0
n = 0.0
[deputy.final]
rho_km = 5.0
theta_deg = 60.0
a_km = 0.0
b_km = 0.0
m = 1.5
n = 0.0
[transfer]
tf_s = 2000.0
dt_s = 1.0
[model]
j2 = false
mu_km3_s2 = 398601.0
"""


def _write(tmp_path, text, name="case.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_spec_example_file_equals_the_thesis_mpsp_ecc_preset(tmp_path):
    loaded = sj.load_scenario(_write(tmp_path, VALID_TOML))
    preset = sj.get_scenario("thesis-mpsp-ecc")
    for field in ("chief", "initial", "final", "tf_s", "dt_s", "j2", "mu_km3_s2"):
        assert getattr(loaded, field) == getattr(preset, field)
    assert loaded.name == "case"
    assert loaded.n_steps == 2000


@pytest.mark.parametrize("name", list(sj.PRESETS))
def test_every_preset_round_trips_through_toml(tmp_path, name):
    preset = sj.get_scenario(name)
    again = sj.load_scenario(_write(tmp_path, sj.scenario_to_toml(preset)))
    assert again == preset


def test_presets_are_the_spec_table():
    expected = {  # name: (a, e, i, rho_i, rho_f, tf, j2)
        "thesis-lqr-circ": (10000, 0, 0, 1, 10, 4000, False),
        "thesis-lqr-ecc": (10000, 0.15, 0, 1, 10, 4000, False),
        "thesis-sdre-inf": (10000, 0.15, 0, 5, 25, 4000, False),
        "thesis-fsdre-e0": (10000, 0, 0, 10, 100, 2000, False),
        "thesis-fsdre-e005": (10000, 0.05, 0, 10, 100, 2000, False),
        "thesis-fsdre-e015": (10000, 0.15, 0, 10, 100, 2000, False),
        "thesis-mpsp-circ": (10000, 0, 0, 0.5, 5, 2000, False),
        "thesis-mpsp-ecc": (10000, 0.15, 0, 0.5, 5, 2000, False),
        "thesis-mpsp-100km": (10000, 0, 0, 0.5, 100, 2000, False),
        "thesis-mpsp-j2": (10000, 0.15, 60, 0.5, 5, 2000, True),
        "thesis-gmpsp-j2": (10000, 0.1, 60, 10, 2.5, 2000, True),
        "thesis-lqrnn": (10000, 0, 0, 0.5, 5, 2000, True),
        "lqrnn-physical": (10000, 0, 0, 0.5, 5, 4000, True),
    }
    assert set(expected) == set(sj.PRESETS)
    for name, (a, e, i, rho_i, rho_f, tf, j2) in expected.items():
        s = sj.PRESETS[name]
        assert (s.chief.a_km, s.chief.e, s.chief.i_deg) == (a, e, i)
        assert (s.initial.rho_km, s.final.rho_km, s.tf_s, s.dt_s, s.j2) == (rho_i, rho_f, tf,
                                                                             1.0, j2)
        assert s.chief.nu0_deg == 10.0 and s.mu_km3_s2 == 398601.0
    lqrnn = sj.PRESETS["thesis-lqrnn"]
    assert (lqrnn.plant_chief.a_km, lqrnn.plant_chief.e) == (11114.51658, 0.5)
    assert lqrnn.allow_subsurface_perigee
    physical = sj.PRESETS["lqrnn-physical"]
    assert (physical.plant_chief.a_km, physical.plant_chief.e, physical.plant_j2) == (
        11114.51658, 0.05, True)
    assert physical.plant_chief.perigee_km > sj.R_EARTH_KM
    assert not physical.allow_subsurface_perigee


def test_params_are_float64_and_in_radians():
    p = sj.get_scenario("thesis-mpsp-j2").params()
    import jax
    for leaf in jax.tree.leaves(p):
        assert leaf.dtype == np.float64
    assert float(p.dynamics.i) == pytest.approx(math.radians(60.0))
    assert float(p.dynamics.j2) == sj.J2_EARTH
    assert float(sj.get_scenario("thesis-mpsp-ecc").params().dynamics.j2) == 0.0
    assert p.n_steps == 2000 and float(p.tf) == 2000.0


def _replace_line(text, key_line, new_line):
    assert key_line in text
    return text.replace(key_line, new_line, 1)


BAD_FILES = [  # (change to VALID_TOML, key named, rule fragment)
    (("e = 0.15", "e = 1.0"), "chief.e", "0 <= e < 1"),
    (("e = 0.15", "e = -0.1"), "chief.e", "0 <= e < 1"),
    (("a_km = 10000.0", "a_km = 0.0"), "chief.a_km", "> 0"),
    (("a_km = 10000.0", "a_km = -5.0"), "chief.a_km", "> 0"),
    (("a_km = 10000.0", "a_km = 7000.0\n"), "chief.a_km, chief.e", "below the Earth's surface"),
    (("rho_km = 0.5", "rho_km = -1.0"), "deputy.initial.rho_km", ">= 0"),
    (("tf_s = 2000.0", "tf_s = 0.0"), "transfer.tf_s", "> 0"),
    (("dt_s = 1.0", "dt_s = -1.0"), "transfer.dt_s", "> 0"),
    (("dt_s = 1.0", "dt_s = 0.0"), "transfer.dt_s", "> 0"),
    (("dt_s = 1.0", "dt_s = 0.7"), "transfer.tf_s / transfer.dt_s", "whole number"),
    (("e = 0.15", "e = nan"), "chief.e", "NaN"),
    (("theta_deg = 45.0", "theta_deg = nan"), "deputy.initial.theta_deg", "NaN"),
    (("mu_km3_s2 = 398601.0", "mu_km3_s2 = inf"), "model.mu_km3_s2", "finite"),
    (("nu0_deg = 10.0", "nu0_deg = 10.0\nnu_deg = 3.0"), "chief.nu_deg", "unknown key"),
    (("[transfer]", "[transfer]\nsteps = 4"), "transfer.steps", "unknown key"),
    (("[model]", "[extra]\nx = 1\n[model]"), "extra", "unknown key"),
    (("nu0_deg = 10.0\n", ""), "chief.nu0_deg", "missing key"),
    (("tf_s = 2000.0\n", ""), "transfer.tf_s", "missing key"),
    (("e = 0.15", 'e = "big"'), "chief.e", "must be a number"),
    (("j2 = false", "j2 = 1"), "model.j2", "true or false"),
]


@pytest.mark.parametrize("change, key, rule", BAD_FILES)
def test_every_bad_input_gets_one_message_naming_key_and_rule(tmp_path, change, key, rule):
    path = _write(tmp_path, _replace_line(VALID_TOML, *change))
    with pytest.raises(sj.ScenarioError) as info:
        sj.load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert key in message and rule in message
    assert str(path) in message


def test_missing_section_and_bad_toml(tmp_path):
    no_deputy = re.sub(r"\[deputy\.final\][^\[]*", "", VALID_TOML)
    with pytest.raises(sj.ScenarioError, match=r"deputy\.final: missing section"):
        sj.load_scenario(_write(tmp_path, no_deputy))
    with pytest.raises(sj.ScenarioError, match="not valid TOML"):
        sj.load_scenario(_write(tmp_path, "[chief\na_km = 1"))
    with pytest.raises(sj.ScenarioError, match="cannot read"):
        sj.load_scenario(tmp_path / "nope.toml")


def test_subsurface_perigee_allowed_only_explicitly(tmp_path):
    text = _replace_line(VALID_TOML, "e = 0.15", "e = 0.5")
    with pytest.raises(sj.ScenarioError, match="allow_subsurface_perigee"):
        sj.load_scenario(_write(tmp_path, text))
    allowed = _replace_line(text, "nu0_deg = 10.0",
                            "nu0_deg = 10.0\nallow_subsurface_perigee = true")
    assert sj.load_scenario(_write(tmp_path, allowed)).chief.e == 0.5


def test_plant_section_overrides_the_real_chief(tmp_path):
    text = VALID_TOML + "[plant]\na_km = 11000.0\ne = 0.2\nj2 = true\n"
    s = sj.load_scenario(_write(tmp_path, text))
    assert (s.plant_chief.a_km, s.plant_chief.e, s.plant_j2) == (11000.0, 0.2, True)
    p = s.params()
    assert float(p.plant.a) == 11000.0 and float(p.dynamics.a) == 10000.0
    assert float(p.plant.j2) == sj.J2_EARTH and float(p.dynamics.j2) == 0.0


def test_python_construction_is_validated_too():
    base = sj.get_scenario("thesis-mpsp-ecc")
    with pytest.raises(sj.ScenarioError, match="chief.e"):
        base.replace(chief=sj.ChiefElements(10000.0, 1.5))
    with pytest.raises(sj.ScenarioError, match="deputy.final.rho_km"):
        base.replace(final=sj.RelativeOrbit(-2.0, 0.0))
    with pytest.raises(sj.ScenarioError, match="weights.r"):
        base.replace(r_weight=0.0)
    with pytest.raises(KeyError, match="unknown scenario"):
        sj.get_scenario("thesis-nope")


def test_a_leading_byte_order_mark_is_read_and_one_elsewhere_is_named(tmp_path):
    """A BOM (what some Windows editors write) is the UTF-8 signature of a valid UTF-8
    document, which TOML 1.0 asks for, and most TOML readers skip it; tomllib does not, so
    `load_scenario` removes one leading BOM. One anywhere else is refused with a message
    that names it and its line."""
    plain = tmp_path / "plain.toml"
    plain.write_text(VALID_TOML, encoding="utf-8")
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + VALID_TOML.encode("utf-8"))
    assert sj.load_scenario(bom).replace(name="x") == sj.load_scenario(plain).replace(name="x")
    inside = tmp_path / "inside.toml"
    inside.write_bytes(VALID_TOML.encode("utf-8").replace(b"[transfer]",
                                                          b"\xef\xbb\xbf[transfer]"))
    with pytest.raises(sj.ScenarioError, match=r"not valid TOML .*line 22 holds a "
                                               r"byte-order mark \(U\+FEFF, bytes EF BB BF\)"):
        sj.load_scenario(inside)
