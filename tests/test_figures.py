"""sff_jax.figures: each helper returns a Figure with its panels, and the drawn line data are
the inputs (or norms computed here independently)."""

import dataclasses
import sys

import jax
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import sff_jax as sj  # noqa: E402
from sff_jax import figures  # noqa: E402


@pytest.fixture(scope="module")
def case():
    """One short LQR solve on the Keplerian model (one small compile), with its model states
    moved off the truth ones (on this preset they agree to rounding), a copy without truth (as
    `verify=False` leaves it: truth fields NaN), and the target orbit on its grid."""
    params = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=200.0).params()
    solved = sj.solve(params, sj.LQR(), model="kepler")
    sol = dataclasses.replace(solved, states=solved.states + np.array([0.3, 0, -0.2, 1e-4, 0.1, 0]))
    no_truth = dataclasses.replace(sol, truth_states=np.full(sol.states.shape, np.nan))
    target = sj.tracking_target(params)
    orbit = np.asarray(jax.vmap(target.state)(sol.ts))
    return sol, no_truth, target, orbit


@pytest.fixture(autouse=True)
def _render_and_close():
    """Every figure a test made must also render (log axes, 3-D aspect), then is closed."""
    yield
    for number in plt.get_fignums():
        plt.figure(number).canvas.draw()
    plt.close("all")


def _lines(ax):
    return [(np.asarray(line.get_xdata()), np.asarray(line.get_ydata())) for line in ax.lines]


def test_solution_is_drawn_from_truth_states_else_states(case):
    sol, no_truth, _, _ = case
    truth, model = np.asarray(sol.truth_states), np.asarray(sol.states)
    assert np.all(np.isfinite(truth)) and np.abs(truth - model).max() > 0.1
    fig = figures.plane_views({"truth": sol, "model": no_truth})
    (x0, y0), (x1, y1) = _lines(fig.axes[0])
    np.testing.assert_array_equal(x0, truth[:, 0])
    np.testing.assert_array_equal(y0, truth[:, 2])
    np.testing.assert_array_equal(x1, model[:, 0])
    np.testing.assert_array_equal(y1, model[:, 2])


def test_plane_views_mixed_inputs_and_target(case):
    sol, _, _, orbit = case
    X = np.asarray(sol.truth_states)
    other = X + 0.01  # any (N+1, 6) array beside a Solution
    fig = figures.plane_views({"lqr": sol, "array": other, "pair": (sol.ts, other * 2)},
                              target=orbit, title="planes")
    assert isinstance(fig, matplotlib.figure.Figure) and len(fig.axes) == 3
    assert fig.get_suptitle() == "planes"
    for ax, (i, j) in zip(fig.axes, ((0, 2), (0, 4), (2, 4)), strict=True):
        lines = _lines(ax)
        assert len(lines) == 4  # three trajectories and the target; markers are not lines
        for (xd, yd), Y in zip(lines, (X, other, other * 2, orbit), strict=True):
            np.testing.assert_array_equal(xd, Y[:, i])
            np.testing.assert_array_equal(yd, Y[:, j])
        assert ax.lines[3].get_linestyle() == "--" and ax.lines[3].get_color() == "k"
        assert len(ax.collections) == 6  # start and end markers of each trajectory
        assert ax.get_xlabel().endswith("[km]") and ax.get_ylabel().endswith("[km]")


def test_plane_views_into_given_axes():
    X = np.arange(30.0).reshape(5, 6)
    fig, axs = plt.subplots(2, 3)
    out = figures.plane_views({"a": X}, axes=axs[1], title="row 2")
    assert out is fig and len(fig.axes) == 6 and axs[1, 0].get_title() == "row 2"
    np.testing.assert_array_equal(axs[1, 2].lines[0].get_xdata(), X[:, 2])
    assert not axs[0, 0].lines
    with pytest.raises(ValueError, match="need 3 axes"):
        figures.plane_views({"a": X}, axes=axs[1, :2])
    with pytest.raises(ValueError, match=r"\(M, 6\)"):
        figures.plane_views({"bad": X[:, :3]})


def test_trajectory_3d(case):
    sol, _, _, orbit = case
    X, other = np.asarray(sol.truth_states), np.asarray(sol.states) - 0.5
    fig = figures.trajectory_3d({"lqr": sol, "array": other}, target=orbit, title="3-D")
    assert len(fig.axes) == 1 and fig.axes[0].name == "3d"
    ax = fig.axes[0]
    assert len(ax.lines) == 3
    for line, Y in zip(ax.lines, (X, other, orbit), strict=True):
        for got, want in zip(line.get_data_3d(), (Y[:, 0], Y[:, 2], Y[:, 4]), strict=True):
            np.testing.assert_array_equal(got, want)
    assert all(label.endswith("[km]") for label in
               (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()))
    with pytest.raises(ValueError, match="3-D Axes"):
        figures.trajectory_3d({"a": X}, ax=plt.figure().add_subplot())


def test_control_histories(case):
    sol, _, _, _ = case
    U = np.asarray(sol.controls)
    ts = np.asarray(sol.ts)
    fig = figures.control_histories({"lqr": sol, "pair": (ts, U / 2), "starts": (ts[:-1], U)},
                                    title="controls")
    assert len(fig.axes) == 3 and fig.get_suptitle() == "controls"
    for k, ax in enumerate(fig.axes):
        (x0, y0), (x1, y1), (x2, y2) = _lines(ax)
        np.testing.assert_array_equal(x0, ts)
        np.testing.assert_array_equal(y0[:-1], U[:, k] * 1e3)  # the held last value repeated
        assert y0[-1] == y0[-2]
        np.testing.assert_array_equal(y1[:-1], U[:, k] / 2 * 1e3)
        np.testing.assert_array_equal(x2, ts[:-1])
        np.testing.assert_array_equal(y2, U[:, k] * 1e3)
        assert ax.lines[0].get_drawstyle() == "steps-post"
        assert ax.get_ylabel() == f"u_{'xyz'[k]} [m/s²]"
    assert fig.axes[-1].get_xlabel() == "t [s]"
    fig = figures.control_histories({"lqr": sol}, scale=1.0, unit="km/s²")
    np.testing.assert_array_equal(fig.axes[1].lines[0].get_ydata()[:-1], U[:, 1])
    assert fig.axes[1].get_ylabel() == "u_y [km/s²]"


def test_tracking_errors(case):
    sol, no_truth, target, orbit = case
    ts = np.asarray(sol.ts)
    X, M = np.asarray(sol.truth_states), np.asarray(sol.states)
    fig = figures.tracking_errors({"truth": sol, "model": no_truth, "pair": (ts, orbit + 1e-3)},
                                  target, title="tracking")
    assert len(fig.axes) == 2 and fig.get_suptitle() == "tracking"
    def norms(Y):  # (|r − r_d|, |v − v_d|) of every row of Y, written out
        d = Y - orbit
        return (np.sqrt(d[:, 0] ** 2 + d[:, 2] ** 2 + d[:, 4] ** 2),
                np.sqrt(d[:, 1] ** 2 + d[:, 3] ** 2 + d[:, 5] ** 2))

    wants = [norms(X), norms(M), (np.full(len(ts), np.sqrt(3) * 1e-3),) * 2]
    for part, ax in enumerate(fig.axes):
        assert ax.get_yscale() == "log" and ax.get_ylabel().endswith(("[km]", "[km/s]")[part])
        for (xd, yd), want in zip(_lines(ax), wants, strict=True):
            np.testing.assert_array_equal(xd, ts)
            np.testing.assert_allclose(yd, want[part], rtol=1e-9)
    # The LQR tracker closes on the target orbit over the transfer.
    assert fig.axes[0].lines[0].get_ydata()[-1] < fig.axes[0].lines[0].get_ydata()[0]
    with pytest.raises(ValueError, match="no times"):
        figures.tracking_errors({"array": X}, target)


def test_state_differences(case):
    sol, no_truth, _, orbit = case
    ts = np.asarray(sol.ts)
    X, M = np.asarray(sol.truth_states), np.asarray(sol.states)
    fig = figures.state_differences(sol, no_truth, title="truth − model")
    assert len(fig.axes) == 2 and fig.get_suptitle() == "truth − model"
    for part, ax in enumerate(fig.axes):
        lines = _lines(ax)
        assert len(lines) == 3
        for k, (xd, yd) in enumerate(lines):
            np.testing.assert_array_equal(xd, ts)
            np.testing.assert_array_equal(yd, X[:, part + 2 * k] - M[:, part + 2 * k])
    assert fig.axes[0].get_ylabel().endswith("[km]")
    assert fig.axes[1].get_ylabel().endswith("[km/s]")
    fig = figures.state_differences(orbit, sol)  # an array and a Solution: its times
    np.testing.assert_array_equal(fig.axes[1].lines[2].get_ydata(), orbit[:, 5] - X[:, 5])
    fig = figures.state_differences(orbit, X, ts=ts * 2)
    np.testing.assert_array_equal(fig.axes[0].lines[0].get_xdata(), ts * 2)
    with pytest.raises(ValueError, match="need ts"):
        figures.state_differences(orbit, X)
    with pytest.raises(ValueError, match="same grid"):
        figures.state_differences(orbit, X[:-1], ts=ts)


def test_missing_matplotlib_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)  # import fails as if absent
    with pytest.raises(ImportError, match="pip install matplotlib"):
        figures.plane_views({"a": np.zeros((3, 6))})
