"""Figures of a sweep (matplotlib, `pip install 'sff_jax[plot]'`): maps over a two-axis grid,
histograms otherwise."""

import os

import numpy as np

from sff_jax._batch.axes import AXES
from sff_jax._batch.sweep_dir import HISTOGRAMS_FILE, MAPS_FILE

MAPPED = (("effort", "effort [km²/s³]"),
          ("terminal_position_error", "truth terminal position error [km]"),
          ("delta_v", "Δv [km/s]"))


def plot_sweep(df, out_dir: str) -> list[str]:
    """Write figures of the sweep results `df` (from `read_sweep`) into `out_dir`; returns the
    paths. Two swept axes with several values each: one colour map per quantity over them;
    otherwise histograms (log scale for errors)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axis_cols = [a.column for a in AXES.values()
                 if a.column in df.columns and df[a.column].nunique() > 1]
    paths = []
    if len(axis_cols) == 2 and len(df) == df[axis_cols[0]].nunique() * df[axis_cols[1]].nunique():
        cx, cy = axis_cols
        xs, ys = np.sort(df[cx].unique()), np.sort(df[cy].unique())
        fig, axs = plt.subplots(1, len(MAPPED), figsize=(5 * len(MAPPED), 4), layout="constrained")
        for ax, (col, label) in zip(axs, MAPPED, strict=True):
            grid = df.pivot_table(index=cy, columns=cx, values=col).reindex(index=ys, columns=xs)
            values = grid.to_numpy()
            if col == "terminal_position_error":
                values = np.log10(np.maximum(values, 1e-16))
                label = "log₁₀ " + label
            mesh = ax.pcolormesh(xs, ys, values, shading="nearest")
            fig.colorbar(mesh, ax=ax, label=label)
            ax.set_xlabel(cx)
            ax.set_ylabel(cy)
        path = os.path.join(out_dir, MAPS_FILE)
    else:
        fig, axs = plt.subplots(1, len(MAPPED), figsize=(5 * len(MAPPED), 4), layout="constrained")
        for ax, (col, label) in zip(axs, MAPPED, strict=True):
            values = df[col].to_numpy()
            values = values[np.isfinite(values)]
            if col == "terminal_position_error":
                values = np.log10(np.maximum(values, 1e-16))
                label = "log₁₀ " + label
            ax.hist(values, bins=40)
            ax.set_xlabel(label)
            ax.set_ylabel("scenarios")
        path = os.path.join(out_dir, HISTOGRAMS_FILE)
    fig.suptitle(f"{len(df)} scenarios, {int(df['converged'].sum())} converged")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
