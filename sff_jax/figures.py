"""Figures of solved transfers for the thesis chapters (matplotlib: `pip install matplotlib`).

Every function draws into the `axes` (or `ax`) given, or into a new figure, and returns the
Figure. `title` is the new figure's title, or with `axes` given the first panel's title.

A trajectory is a `Solution` (drawn from `truth_states`, the controls re-simulated on the truth
plant, unless that is missing or all NaN as after `solve(..., verify=False)`; then from
`states`, the method's own model), a `(ts, states)` pair, or a states array, where states are
Hill states X = [x, ẋ, y, ẏ, z, ż] of shape (N+1, 6) in km and km/s and ts (N+1,) in s.
The functions that plot against time need a `Solution` or a `(ts, states)` pair.
"""

import jax
import jax.numpy as jnp
import numpy as np

from sff_jax._scoring.solution import Solution

__all__ = ["plane_views", "trajectory_3d", "control_histories", "tracking_errors",
           "state_differences"]

_AXIS = {0: "x (radial)", 2: "y (along-track)", 4: "z (cross-track)"}
_POS, _VEL = ("x", "y", "z"), ("ẋ", "ẏ", "ż")


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImportError("sff_jax.figures needs matplotlib: pip install matplotlib "
                          "(or pip install 'sff_jax[plot]')") from None
    return plt


def _trajectory(item, label) -> tuple[np.ndarray | None, np.ndarray]:
    """(ts (M,) or None, states (M, 6)) of a Solution, a (ts, states) pair or a states array."""
    if isinstance(item, Solution):
        ts, X = item.ts, item.truth_states
        if X is None or np.all(np.isnan(np.asarray(X))):
            X = item.states
    elif isinstance(item, tuple) and len(item) == 2:
        ts, X = item
    else:
        ts, X = None, item
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 6:
        raise ValueError(f"{label!r}: states of shape {X.shape}; need (M, 6) Hill states "
                         "[x, ẋ, y, ẏ, z, ż] (of a batched Solution, index one scenario first)")
    if ts is not None:
        ts = np.asarray(ts, dtype=float)
        if ts.shape != (len(X),):
            raise ValueError(f"{label!r}: ts of shape {ts.shape} for {len(X)} states")
    return ts, X


def _timed(item, label) -> tuple[np.ndarray, np.ndarray]:
    ts, X = _trajectory(item, label)
    if ts is None:
        raise ValueError(f"{label!r}: a states array has no times; pass the Solution or a "
                         "(ts, states) pair")
    return ts, X


def _panels(axes, n, *, rows, figsize, projection=None):
    """(figure, list of n axes, whether the figure is new)."""
    plt = _pyplot()
    if axes is None:
        if projection is not None:
            fig = plt.figure(figsize=figsize, layout="constrained")
            return fig, [fig.add_subplot(projection=projection)], True
        shape = (n, 1) if rows else (1, n)
        fig, axs = plt.subplots(*shape, figsize=figsize, layout="constrained", sharex=rows,
                                squeeze=False)
        return fig, list(axs.ravel()), True
    axs = list(np.ravel(np.asarray(axes, dtype=object)))
    if len(axs) != n:
        raise ValueError(f"need {n} axes, got {len(axs)}")
    return axs[0].figure, axs, False


def _finish(fig, axs, new, title):
    if title is not None:
        (fig.suptitle if new else axs[0].set_title)(title)
    return fig


def plane_views(trajectories: dict, *, target=None, axes=None, title: str | None = None):
    """Trajectories in the Hill x–y, x–z and y–z planes (three panels, km, equal scales).

    **Arguments:**
    - `trajectories`: dict label -> `Solution`, `(ts, states)` or (N+1, 6) states (km, km/s).
    - `target`: optional (M, 6) Hill states of the target orbit (e.g.
      `jax.vmap(sj.tracking_target(params).state)(ts)`), drawn dashed black.
    - `axes`: three Axes to draw into (default: a new 1 × 3 figure).

    Each panel holds one line per trajectory in dict order (then the target's): the x–y
    panel's first line is (X[:, 0], X[:, 2]). Start (○) and end (×) points are marked.
    """
    trajs = [(label, _trajectory(item, label)[1]) for label, item in trajectories.items()]
    fig, axs, new = _panels(axes, 3, rows=False, figsize=(14, 4.6))
    T = None if target is None else _trajectory(target, "target")[1]
    for ax, (i, j) in zip(axs, ((0, 2), (0, 4), (2, 4)), strict=True):
        for c, (label, X) in enumerate(trajs):
            ax.plot(X[:, i], X[:, j], color=f"C{c}", label=label)
        if T is not None:
            ax.plot(T[:, i], T[:, j], "k--", lw=1, label="target orbit")
        for c, (_, X) in enumerate(trajs):
            ax.scatter(X[0, i], X[0, j], marker="o", facecolors="none", edgecolors=f"C{c}")
            ax.scatter(X[-1, i], X[-1, j], marker="x", color=f"C{c}")
        ax.set_xlabel(f"{_AXIS[i]} [km]")
        ax.set_ylabel(f"{_AXIS[j]} [km]")
        ax.set_aspect("equal", adjustable="datalim")
    axs[0].legend(fontsize="small")
    return _finish(fig, axs, new, title)


def trajectory_3d(trajectories: dict, *, target=None, ax=None, title: str | None = None):
    """Trajectories in 3-D Hill coordinates (km, equal scales): one panel.

    `trajectories` and `target` as for `plane_views`; `ax` a 3-D Axes
    (`fig.add_subplot(projection="3d")`) to draw into (default: a new figure). One line per
    trajectory, (X[:, 0], X[:, 2], X[:, 4]), then the target's, dashed black.
    """
    trajs = [(label, _trajectory(item, label)[1]) for label, item in trajectories.items()]
    if ax is not None and getattr(ax, "name", None) != "3d":
        raise ValueError("ax must be a 3-D Axes: fig.add_subplot(projection='3d')")
    fig, axs, new = _panels(None if ax is None else [ax], 1, rows=False, figsize=(7, 6),
                            projection="3d")
    (ax,) = axs
    for c, (label, X) in enumerate(trajs):
        ax.plot(X[:, 0], X[:, 2], X[:, 4], color=f"C{c}", label=label)
    if target is not None:
        T = _trajectory(target, "target")[1]
        ax.plot(T[:, 0], T[:, 2], T[:, 4], "k--", lw=1, label="target orbit")
    for c, (_, X) in enumerate(trajs):
        ax.scatter(*X[0, 0::2], marker="o", facecolors="none", edgecolors=f"C{c}")
        ax.scatter(*X[-1, 0::2], marker="x", color=f"C{c}")
    ax.set_xlabel(f"{_AXIS[0]} [km]")
    ax.set_ylabel(f"{_AXIS[2]} [km]")
    ax.set_zlabel(f"{_AXIS[4]} [km]")
    ax.set_aspect("equal")
    ax.legend(fontsize="small")
    return _finish(fig, axs, new, title)


def control_histories(solutions: dict, *, axes=None, title: str | None = None,
                      scale: float = 1e3, unit: str = "m/s²"):
    """Control components u_x, u_y, u_z against time (three stacked panels).

    **Arguments:**
    - `solutions`: dict label -> `Solution` or `(ts, controls)`, controls (N, 3) in km/s²
      (Hill frame), ts (N+1,) grid times in s (or (N,), the start of each interval).
    - `scale`, `unit`: the plotted values are controls·scale in `unit` (default m/s²).
    - `axes`: three Axes (default: a new 3 × 1 figure sharing the time axis).

    The controls are held on [t_k, t_k+1), so each line is a step (`drawstyle="steps-post"`):
    with ts (N+1,) its data are (ts, [U[:, k], U[-1, k]]·scale), the last value repeated to
    draw the last interval up to t_f; with ts (N,), (ts, U[:, k]·scale).
    """
    fig, axs, new = _panels(axes, 3, rows=True, figsize=(8, 7))
    for c, (label, item) in enumerate(solutions.items()):
        ts, U = (item.ts, item.controls) if isinstance(item, Solution) else item
        ts, U = np.asarray(ts, dtype=float), np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != 3 or ts.shape not in ((len(U),), (len(U) + 1,)):
            raise ValueError(f"{label!r}: ts {ts.shape} and controls {U.shape}; need (N+1,) "
                             "or (N,) times and (N, 3) controls")
        if len(ts) == len(U) + 1:
            U = np.concatenate([U, U[-1:]])
        for k, ax in enumerate(axs):
            ax.plot(ts, U[:, k] * scale, drawstyle="steps-post", color=f"C{c}", label=label)
    for name, ax in zip(_POS, axs, strict=True):
        ax.set_ylabel(f"u_{name} [{unit}]")
    axs[-1].set_xlabel("t [s]")
    axs[0].legend(fontsize="small")
    return _finish(fig, axs, new, title)


def tracking_errors(solutions: dict, target, *, axes=None, title: str | None = None):
    """Distance from the target orbit against time, log scale: |r − r_d(t)| (km) and
    |v − v_d(t)| (km/s), two stacked panels.

    **Arguments:**
    - `solutions`: dict label -> `Solution` or `(ts, states)` (ts (M,) s, states (M, 6)).
    - `target`: a `TrackingTarget` (`sj.tracking_target(params)`), or anything with a
      `state(t)` that returns the (6,) Hill state X_d(t) and `jax.vmap`s over t.
    - `axes`: two Axes (default: a new 2 × 1 figure sharing the time axis).

    One line per trajectory in each panel, (ts, |X[:, 0::2] − X_d[:, 0::2]|) and
    (ts, |X[:, 1::2] − X_d[:, 1::2]|) with X_d = vmap(target.state)(ts). Zero errors (the
    log axis cannot show them) are left out of the drawing, not of the data.
    """
    fig, axs, new = _panels(axes, 2, rows=True, figsize=(8, 5.5))
    for c, (label, item) in enumerate(solutions.items()):
        ts, X = _timed(item, label)
        Xd = np.asarray(jax.vmap(target.state)(jnp.asarray(ts)))
        for part, ax in enumerate(axs):
            error = np.linalg.norm(X[:, part::2] - Xd[:, part::2], axis=1)
            ax.plot(ts, error, color=f"C{c}", label=label)
    for ax in axs:
        ax.set_yscale("log")
    axs[0].set_ylabel("|r − r_d(t)| [km]")
    axs[1].set_ylabel("|v − v_d(t)| [km/s]")
    axs[-1].set_xlabel("t [s]")
    axs[0].legend(fontsize="small")
    return _finish(fig, axs, new, title)


def state_differences(a, b, *, ts=None, axes=None, title: str | None = None):
    """Component-wise difference a − b of two trajectories against time (e.g. SDC Method I
    minus Method II): position components (km) and velocity components (km/s), two panels.

    **Arguments:**
    - `a`, `b`: each a `Solution`, `(ts, states)` or (M, 6) states (km, km/s), same M.
    - `ts`: (M,) times in s, needed only when neither `a` nor `b` carries them.
    - `axes`: two Axes (default: a new 2 × 1 figure sharing the time axis).

    Lines, in order: Δx, Δy, Δz = (a − b)[:, 0::2] in the first panel, Δẋ, Δẏ, Δż in the
    second, each against ts.
    """
    (ta, A), (tb, B) = _trajectory(a, "a"), _trajectory(b, "b")
    if A.shape != B.shape:
        raise ValueError(f"a has states of shape {A.shape}, b {B.shape}: need the same grid")
    if ta is not None and tb is not None and not np.allclose(ta, tb, rtol=0, atol=1e-9):
        raise ValueError("a and b are on different time grids")
    t = next((x for x in (ta, tb) if x is not None), None) if ts is None else \
        np.asarray(ts, dtype=float)
    if t is None or t.shape != (len(A),):
        raise ValueError(f"need ts of shape ({len(A)},): pass a Solution, a (ts, states) pair "
                         "or ts=")
    fig, axs, new = _panels(axes, 2, rows=True, figsize=(8, 5.5))
    D = A - B
    for part, (ax, names) in enumerate(zip(axs, (_POS, _VEL), strict=True)):
        for k, name in enumerate(names):
            ax.plot(t, D[:, part + 2 * k], color=f"C{k}", label=f"Δ{name}")
        ax.legend(fontsize="small", ncols=3)
    axs[0].set_ylabel("position difference [km]")
    axs[1].set_ylabel("velocity difference [km/s]")
    axs[-1].set_xlabel("t [s]")
    return _finish(fig, axs, new, title)
