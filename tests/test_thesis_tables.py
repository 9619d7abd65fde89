"""Every number of ours that the README and the notebooks state beside a thesis table
(`sff_jax.experiments.PUBLISHED`) is recomputed here over the preset cases and checked to the
digits it is printed with (or as the bound it is stated as), and each document that states it
is checked to still print it so. Thesis columns come from `sff_jax.experiments.THESIS`."""

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from conftest import shipped_jit

import sff_jax as sj
from sff_jax.experiments import PUBLISHED, THESIS, Published

ROOT = Path(__file__).resolve().parents[1]


def _pos(v) -> float:
    return float(np.linalg.norm(np.asarray(v)[0::2]))


def _params(name):
    return sj.get_scenario(name).params()


@cache
def _solve(name, solver, model=None):
    if isinstance(solver, sj.SDRE):  # run-bound: a CARE every step (tests/conftest.py)
        return shipped_jit(lambda q: sj.solve(q, solver, model=model))(_params(name))
    return sj.solve(_params(name), solver, model=model)


MEASURE = {
    "lqr circular |dr_f| km": lambda: _pos(_solve("thesis-lqr-circ", sj.LQR()).terminal_error),
    "lqr eccentric |dr_f| km": lambda: _pos(_solve("thesis-lqr-ecc", sj.LQR()).terminal_error),
    "sdre method I |dr_f| km": lambda: _pos(
        _solve("thesis-sdre-inf", sj.SDRE(sdc="1")).terminal_error),
    "sdre method II |dr_f| km": lambda: _pos(
        _solve("thesis-sdre-inf", sj.SDRE(sdc="2")).terminal_error),
    "sdre method II printed |dr_f| km": lambda: _pos(
        _solve("thesis-sdre-inf", sj.SDRE(sdc="2-thesis")).terminal_error),
    "fsdre e015 SDC-1 |dr_f| km": lambda: _pos(
        _solve("thesis-fsdre-e015", sj.FiniteSDRE(sdc="1")).terminal_error),
    "table:1 fsdre / mpsp effort": lambda: float(
        _solve("thesis-mpsp-ecc", sj.FiniteSDRE()).effort
        / _solve("thesis-mpsp-ecc", sj.MPSP(), "truth").effort),
    "100km euler |dr_f| km": lambda: _pos(
        _solve("thesis-mpsp-100km", sj.MPSP(scheme="euler"), "kepler").terminal_error),
    "j2 hill-model mpsp |dr_f| km": lambda: _pos(
        _solve("thesis-mpsp-j2", sj.MPSP(), "j2").terminal_error),
    "gmpsp-j2 hill-model mpsp |dr_f| km": lambda: _pos(
        _solve("thesis-gmpsp-j2", sj.MPSP(), "j2").terminal_error),
    "j2 presets fsdre |dr_f| km": lambda: max(
        _pos(_solve(name, sj.FiniteSDRE(sdc=sdc)).terminal_error)
        for name in ("thesis-mpsp-j2", "thesis-gmpsp-j2") for sdc in ("1", "1-j2")),
}


def test_every_published_number_has_a_measurement():
    assert set(MEASURE) == set(PUBLISHED)


@pytest.mark.parametrize("key", list(PUBLISHED))
def test_published_number_is_what_the_code_computes(key):
    figure = PUBLISHED[key]
    measured = MEASURE[key]()
    assert figure.holds(measured), f"{figure.what}: published {figure.kind} {figure.text}, " \
                                   f"measured {measured:.6g}"


def _document_text(path: str) -> str:
    """The prose of a document: a notebook's markdown cells, or a Markdown file."""
    text = (ROOT / path).read_text(encoding="utf-8")
    if path.endswith(".ipynb"):
        cells = json.loads(text)["cells"]
        return "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "markdown")
    return text


@pytest.mark.parametrize("key", list(PUBLISHED))
def test_documents_state_the_published_number(key):
    figure = PUBLISHED[key]
    for path in figure.where:
        assert figure.text in _document_text(path), f"{path} does not state {key} = " \
                                                     f"{figure.text}"


def test_published_reading_rules():
    approx = Published("5.3e-05", "≈", (), "x")
    assert approx.holds(5.26e-5) and approx.holds(5.34e-5)
    assert not approx.holds(5.36e-5) and not approx.holds(5.24e-5)
    assert Published("0.12", "≈", (), "x").holds(0.1164)
    assert not Published("0.12", "≈", (), "x").holds(0.126)
    bound = Published("1e-10", "≤", (), "x")
    assert bound.holds(3e-11) and not bound.holds(2e-10)


def test_thesis_tables_are_complete_six_vectors():
    for label, table in THESIS.items():
        for column, values in table.items():
            if isinstance(values, list) and label not in ("COMP_R",):
                assert len(values) == 6, (label, column)
