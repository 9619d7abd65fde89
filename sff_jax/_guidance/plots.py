"""Figures of a guided Monte Carlo (matplotlib, `pip install 'sff_jax[plot]'`): the terminal
miss scatter, the Δv histogram and a bundle of true trajectories, one colour per method."""

import os

import numpy as np

MISS_FILE = "_guide_miss.png"
DELTA_V_FILE = "_guide_delta_v.png"
BUNDLE_FILE = "_guide_trajectories.png"
PLOT_FILES = (MISS_FILE, DELTA_V_FILE, BUNDLE_FILE)


def plot_guide(df, out_dir: str, bundles: dict | None = None, floor: dict | None = None):
    """Write the figures of the Monte-Carlo rows `df` (`read_guide`) into `out_dir`:
    the in-plane terminal miss (radial x against along-track y, km, log-symmetric axes), the
    Δv histogram, and with `bundles` ({method: true Hill states (R, N+1, 6)}) the
    trajectories in the x–y plane. `floor`: the navigation floor's median, drawn as a circle.
    Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(df["method"]))
    paths = []
    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    scale = max(float(np.nanmax(np.abs(df[["dx_km", "dy_km"]].to_numpy()))), 1e-12)
    lin = 10 ** np.floor(np.log10(max(float(df["miss_km"].min()), 1e-12)))
    for method in methods:
        rows = df[df["method"] == method]
        ax.scatter(rows["dx_km"], rows["dy_km"], s=6, alpha=0.6,
                   label=f"{method} (median {rows['miss_km'].median():.2e} km)")
    if floor is not None:
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(floor["p50"] * np.cos(t), floor["p50"] * np.sin(t), "k--", lw=1,
                label=f"navigation floor, median 3-D miss {floor['p50']:.2e} km")
    ax.set_xscale("symlog", linthresh=lin)
    ax.set_yscale("symlog", linthresh=lin)
    ax.set_xlim(-2 * scale, 2 * scale)
    ax.set_ylim(-2 * scale, 2 * scale)
    ax.set_xlabel("terminal miss x (radial) [km]")
    ax.set_ylabel("terminal miss y (along-track) [km]")
    ax.legend(fontsize=7)
    ax.set_title(f"terminal miss on the truth plant, {df['run'].nunique()} runs per method")
    paths.append(_save(fig, out_dir, MISS_FILE, plt))

    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    bins = np.linspace(df["delta_v"].min(), df["delta_v"].max(), 41)
    for method in methods:
        ax.hist(df[df["method"] == method]["delta_v"], bins=bins, alpha=0.5, label=method)
    ax.set_xlabel("Δv [km/s]")
    ax.set_ylabel("runs")
    ax.legend(fontsize=7)
    paths.append(_save(fig, out_dir, DELTA_V_FILE, plt))

    if bundles:
        fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
        for i, (method, states) in enumerate(bundles.items()):
            colour = f"C{i}"
            for j, s in enumerate(np.asarray(states)):
                ax.plot(s[:, 0], s[:, 2], color=colour, lw=0.5, alpha=0.5,
                        label=method if j == 0 else None)
        ax.set_xlabel("x (radial) [km]")
        ax.set_ylabel("y (along-track) [km]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
        ax.set_title("true trajectories (Hill frame)")
        paths.append(_save(fig, out_dir, BUNDLE_FILE, plt))
    return paths


def _save(fig, out_dir, name, plt) -> str:
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
