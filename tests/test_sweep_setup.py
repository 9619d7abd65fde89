"""A sweep's set-up without Python per row: the table, its validation and the batched params are
built with array operations, and each equals the row-by-row reference (one `Scenario` per row)
exactly. No compile: these run on the host alone."""

import ast
import dataclasses
import itertools
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sff_jax as sj
from sff_jax._batch.sweep import (
    J2_COLUMN,
    SweepError,
    check_table,
    row_scenario,
    stack_params,
    suspect_rows,
    sweep_table,
    table_params,
    table_scenarios,
)
from sff_jax._scenario.scenario import PlantOverride

BASE = sj.get_scenario("thesis-mpsp-ecc")
WITH_PLANT = sj.get_scenario("lqrnn-physical")


def _row_by_row_table(axes: dict[str, np.ndarray], j2_values) -> dict[str, np.ndarray]:
    """The grid table as a loop over `itertools.product` (what `sweep_table` did per row)."""
    rows = [dict(zip(axes, combo, strict=True))
            for combo in itertools.product(*(v.tolist() for v in axes.values()))]
    table = {k: np.array([r[k] for r in rows for _ in j2_values], dtype=np.float64)
             for k in axes}
    if j2_values != [None]:
        table[J2_COLUMN] = np.array([v for _ in rows for v in j2_values], dtype=bool)
    return {"scenario": np.arange(len(rows) * len(j2_values)), **table}


@pytest.mark.parametrize("j2", [None, "on", "both"])
def test_grid_table_equals_the_row_by_row_product(j2):
    table = sweep_table({"chief.e": "0:0.3:4", "deputy.final.rho_km": "1:9:3",
                         "chief.nu0_deg": "5"}, j2=j2)
    expected = _row_by_row_table({"chief.e": np.linspace(0, 0.3, 4),
                                  "chief.nu0_deg": np.array([5.0]),
                                  "deputy.final.rho_km": np.linspace(1, 9, 3)},
                                 {None: [None], "on": [True], "both": [False, True]}[j2])
    assert list(table) == list(expected)
    for k in table:
        assert table[k].dtype == expected[k].dtype and np.array_equal(table[k], expected[k]), k


def test_monte_carlo_table_holds_single_values_and_draws_the_rest():
    table = sweep_table({"plant_e": "uniform(0,0.1)", "chief.i_deg": "30"}, samples=7, seed=3,
                        j2="both")
    assert table["scenario"].size == 14
    assert np.all(table["chief.i_deg"] == 30.0)
    assert np.array_equal(table["plant.e"][0::2], table["plant.e"][1::2])  # J2 off/on pairs
    assert np.array_equal(table[J2_COLUMN], np.tile([False, True], 7))
    assert sweep_table({}, samples=5)["scenario"].size == 5


MANY_AXES = {"chief.e": "0.05:0.25:3", "chief.i_deg": "10:50:2", "chief.a_km": "9000:12000:2",
             "deputy.final.theta_deg": "0:270:4", "weights.r": "1e8:1e9:2",
             "limits.u_max_km_s2": "1e-5:3e-5:2"}


@pytest.mark.parametrize(("base", "axes", "j2"), [
    (BASE, MANY_AXES, "both"),
    (BASE, {"plant.a_km": "10000:11000:3", "chief.e": "0:0.2:2"}, None),
    (WITH_PLANT, {"plant_e": "0:0.1:3", "chief.a_km": "11000:12000:2", "model.mu_km3_s2":
                  "398600:398601:2"}, "both"),
    # a partial [plant] (e only: its a follows the chief's axis), J2 from the table
    (BASE.replace(plant=PlantOverride(e=0.1)), {"chief.a_km": "9000:12000:3",
                                                "chief.e": "0:0.2:2"}, "both"),
    # a ball limit, the other angles, the initial orbit and the state weight
    (BASE.replace(limits=sj.Limits(u_max_km_s2=2e-5, norm="ball")),
     {"chief.raan_deg": "0:90:2", "chief.argp_deg": "10:30:2", "chief.nu0_deg": "0:180:2",
      "deputy.initial.rho_km": "0.5:2:2", "deputy.initial.m": "0.5:1.5:2",
      "weights.q": "0:2:2", "limits.u_max_km_s2": "1e-5:3e-5:2"}, "on"),
], ids=["many-axes", "plant-axis", "plant-section", "partial-plant", "ball-angles"])
def test_batched_params_equal_the_scenario_path_bit_for_bit(base, axes, j2):
    table = sweep_table(axes, j2=j2)
    n = table["scenario"].size
    reference = stack_params(table_scenarios(base, table))
    template = check_table(base, table)
    for rows, size in ((slice(0, n), None), (slice(n - 3, n), 5)):
        got = table_params(template, table, rows, size)
        take = np.minimum(np.arange(rows.start, rows.start + (size or n)), n - 1)
        want = jax.tree.map(lambda leaf, t=take: np.asarray(leaf)[t], reference)
        assert jax.tree.structure(got) == jax.tree.structure(want)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            assert a.dtype == b.dtype and np.array_equal(a, b)


def _refused(base, table, k) -> bool:
    try:
        row_scenario(base, table, k)
    except SweepError:
        return True
    return False


# Values on both sides of every rule: a ≤ 0, e ∉ [0, 1), ρ < 0, μ ≤ 0, q < 0, r ≤ 0,
# u_max ≤ 0, perigee below the Earth, NaN and infinities.
_VALUES = {"chief.a_km": [-1.0, 0.0, 6000.0, 6378.137, 7000.0, 12000.0],
           "chief.e": [-0.1, 0.0, 0.05, 0.2, 0.999, 1.0, 1.5],
           "plant.a_km": [0.0, 6500.0, 11000.0], "plant.e": [-0.01, 0.1, 0.6, 1.0],
           "deputy.initial.rho_km": [-1e-9, 0.0, 5.0], "deputy.final.rho_km": [-3.0, 1.0],
           "model.mu_km3_s2": [-1.0, 0.0, 398600.4418], "weights.q": [-1.0, 0.0, 1.0],
           "weights.r": [0.0, 1e9], "limits.u_max_km_s2": [-1e-5, 0.0, 1e-5],
           "chief.i_deg": [float("nan"), 30.0], "deputy.final.theta_deg": [float("inf"), 90.0]}


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_vectorised_validation_never_misses_a_refused_row(data):
    base = data.draw(st.sampled_from([BASE, WITH_PLANT,
                                      BASE.replace(plant=PlantOverride(e=0.1)),
                                      BASE.replace(allow_subsurface_perigee=True)]))
    keys = data.draw(st.lists(st.sampled_from(sorted(_VALUES)), min_size=1, max_size=4,
                              unique=True))
    n = data.draw(st.integers(2, 6))
    table = {"scenario": np.arange(n)}
    for key in keys:
        table[key] = np.array(data.draw(st.lists(st.sampled_from(_VALUES[key]), min_size=n,
                                                 max_size=n)))
    refused = [k for k in range(n) if _refused(base, table, k)]
    if 0 in refused:  # the template row itself: refused, and named
        with pytest.raises(SweepError, match="^scenario 0 "):
            check_table(base, table)
        return
    marked = suspect_rows(row_scenario(base, table, 0), table)
    assert all(marked[k] for k in refused), (refused, marked)
    if refused:
        with pytest.raises(SweepError, match=f"^scenario {refused[0]} "):
            check_table(base, table)
    else:
        check_table(base, table)


def test_the_first_refused_row_of_a_large_table_is_named_with_its_values():
    table = sweep_table({"deputy.final.rho_km": "100:-1:400001", "chief.e": "0.1"})
    first = int(np.flatnonzero(table["deputy.final.rho_km"] < 0)[0])  # ρ < 0 from here on
    assert first > 390_000
    rho = table["deputy.final.rho_km"][first]
    with pytest.raises(SweepError, match=rf"^scenario {first} \(chief.e=0.1, "
                                         rf"deputy.final.rho_km={rho:g}\): "
                                         rf"deputy.final.rho_km = {rho}: rho must be >= 0"):
        check_table(BASE, table)


def test_a_template_row_keeps_the_base_layout():
    table = sweep_table({"limits.u_max_km_s2": "1e-5:2e-5:2"})
    template = check_table(BASE, table)
    assert BASE.limits is None and template.limits.norm == "box"
    assert dataclasses.replace(template, limits=None) == BASE


def test_grid_rows_run_in_registry_order_the_last_key_fastest():
    """docs/sweeps.md (row order) and `sweep --help`: the registry's order, not the order the
    axes are given in, the last key fastest, `model.j2` of `--j2 both` faster still."""
    table = sweep_table({"rho_f": "5:20:2", "e": "0:0.3:2"}, j2="both")
    rows = list(zip(table["chief.e"], table["deputy.final.rho_km"], table[J2_COLUMN],
                    strict=True))
    assert rows == [(0.0, 5.0, False), (0.0, 5.0, True), (0.0, 20.0, False), (0.0, 20.0, True),
                    (0.3, 5.0, False), (0.3, 5.0, True), (0.3, 20.0, False), (0.3, 20.0, True)]


@pytest.mark.parametrize("module", ["sff_jax._runtime.resources", "sff_jax._batch.sweep",
                                    "sff_jax._batch.memory"])
def test_sweep_and_resources_import_alone_and_resources_stands_below(module):
    """`sff_jax._batch.sweep` and `sff_jax._runtime.resources` imported each other (the memory
    measurement lived in resources and compiled the sweep's solver): each imports alone in a
    fresh process, and resources pulls in neither the sweeps nor JAX."""
    code = (f"import sys, {module}\n"
            "print(sorted(m for m in ('jax', 'sff_jax._batch.sweep') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    if module == "sff_jax._runtime.resources":
        assert done.stdout.strip() == "[]"
    tree = ast.parse(Path(sj.__file__).with_name("_runtime").joinpath("resources.py")
                     .read_text(encoding="utf-8"))
    upward = [node.module for fn in tree.body if not (isinstance(fn, ast.FunctionDef) and
                                                      fn.name == "__getattr__")
              for node in ast.walk(fn) if isinstance(node, ast.ImportFrom)
              and (node.module or "").startswith("sff_jax._batch")]
    assert upward == []  # only the transitional alias `__getattr__` names the sweeps
