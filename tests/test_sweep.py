"""Sweeps against single solves, resume against an uninterrupted run, bad specifications, a
forced 4-device CPU run against one device, and the bench command's JSON."""

import glob
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sff_jax as sj
from sff_jax._batch.bench import format_bench, headline_ratios, peer_ratios, scaling_exponents
from sff_jax._batch.sweep import SweepError, read_sweep, run_sweep, sweep_table, table_scenarios
from sff_jax._cli.main import main

BASE = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=200.0)
AXES = {"e": "0:0.3:2", "rho_f": "5:20:2", "theta0": "30"}


def _sweep(out, chunk=3):
    table = sweep_table(AXES)
    run_sweep(BASE, table, str(out), method="mpsp", chunk=chunk, model="kepler", progress=False)
    return table, read_sweep(str(out))


def test_sweep_rows_equal_single_solves(tmp_path):
    table, df = _sweep(tmp_path / "s")
    assert len(df) == 4 and len(glob.glob(str(tmp_path / "s" / "chunk-*.parquet"))) == 2
    for k, scenario in enumerate(table_scenarios(BASE, table)):
        assert scenario.chief.e == df["chief.e"][k]
        assert scenario.final.rho_km == df["deputy.final.rho_km"][k]
        assert scenario.initial.theta_deg == 30.0
        single = sj.solve(scenario.params(), sj.MPSP(), model="kepler")
        assert df["status"][k] == "converged" and df["iterations"][k] == int(single.iterations)
        assert df["effort"][k] == pytest.approx(float(single.effort), rel=1e-12)
        assert df["delta_v"][k] == pytest.approx(float(single.delta_v), rel=1e-12)
        err = float(np.linalg.norm(np.asarray(single.terminal_error)[0::2]))
        assert abs(df["terminal_position_error"][k] - err) <= 1e-12 and err <= 1e-9


def test_killed_then_resumed_sweep_equals_an_uninterrupted_one(tmp_path):
    _, whole = _sweep(tmp_path / "whole")
    _sweep(tmp_path / "cut")
    # The state a kill during the second chunk leaves: its file absent, a partial temp file.
    last = tmp_path / "cut" / "chunk-00001.parquet"
    os.remove(last)
    partial = tmp_path / "cut" / ".chunk-00001.parquet.tmp"
    partial.write_bytes(b"partial")
    with pytest.raises(SweepError, match="--resume"):
        _sweep(tmp_path / "cut")
    run_sweep(BASE, sweep_table(AXES), str(tmp_path / "cut"), method="mpsp", chunk=3,
              model="kepler", resume=True, progress=False)
    resumed = read_sweep(str(tmp_path / "cut"))
    assert last.exists() and not partial.exists()
    assert resumed.equals(whole)
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(BASE, sweep_table({"e": "0:0.2:2"}), str(tmp_path / "cut"), method="mpsp",
                  chunk=3, model="kepler", resume=True, progress=False)


def test_monte_carlo_table_is_reproducible_from_its_seed():
    a = sweep_table({"e": "uniform(0,0.5)", "rho_f": "normal(50,5)"}, samples=100, seed=7)
    b = sweep_table({"e": "uniform(0,0.5)", "rho_f": "normal(50,5)"}, samples=100, seed=7)
    c = sweep_table({"e": "uniform(0,0.5)", "rho_f": "normal(50,5)"}, samples=100, seed=8)
    np.testing.assert_array_equal(a["chief.e"], b["chief.e"])
    assert not np.array_equal(a["chief.e"], c["chief.e"])
    assert 0 <= a["chief.e"].min() and a["chief.e"].max() <= 0.5
    assert abs(a["deputy.final.rho_km"].mean() - 50) < 2
    both = sweep_table({"e": "0:0.1:3"}, j2="both")
    assert both["model.j2"].tolist() == [False, True] * 3


@pytest.mark.parametrize("argv, message", [
    (["--e", "0:0.5"], "expected START:STOP:COUNT"),
    (["--e", "uniform(0,0.5)"], "needs --samples"),
    (["--e", "0:0.5:3", "--samples", "5"], "not a grid"),
    (["--rho-f", "normal(5,-1)", "--samples", "5"], "std > 0"),
    (["--e", "0.1:1.2:2"], "scenario 1 (chief.e=1.2)"),
    (["--chunk", "0"], "--chunk: 0: must be >= 1"),
])
def test_bad_sweep_specifications_fail_before_any_compute(tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    code = main(["sweep", "--method", "mpsp", "--scenario", "thesis-mpsp-ecc", "--out", str(out),
                 *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1
    assert not glob.glob(str(out / "chunk-*"))


def test_cli_sweep_json_summary_csv_and_existing_directory(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", "--method", "mpsp", "--model", "kepler", "--scenario-file",
            str(_scenario_file(tmp_path)), "--e", "0:0.2:2", "--out", str(out), "--quiet",
            "--csv", "--json"]
    assert main(argv) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["summary"]["scenarios"] == 2 and record["summary"]["success_rate"] == 1.0
    assert (out / "_results.csv").read_text().startswith("scenario,chief.e,")
    meta = json.loads((out / "_metadata.json").read_text())
    assert meta["dtype"] == "float64" and meta["command_line"][:2] == ["sff-jax", "sweep"]
    assert main(argv) == 2 and "--resume" in capsys.readouterr().err


def test_a_sweep_directory_opens_in_pandas_polars_pyarrow_and_xarray(tmp_path, capsys):
    import pandas as pd
    import polars as pl
    import pyarrow.dataset as ds

    from sff_jax._batch.sweep import grid_dataset

    out = tmp_path / "grid"
    argv = ["sweep", "--method", "mpsp", "--model", "kepler", "--scenario-file",
            str(_scenario_file(tmp_path)), "--e", "0:0.3:2", "--rho-f", "5:20:2",
            "--theta0", "30", "--chunk", "3", "--out", str(out), "--quiet", "--csv", "--plot"]
    assert main(argv) == 0
    capsys.readouterr()
    names = sorted(p.name for p in out.iterdir())
    assert "_metadata.json" in names and "_results.csv" in names and "_sweep_maps.png" in names
    (out / ".chunk-00002.parquet.tmp").write_bytes(b"a write cut short")  # readers skip it
    rows = read_sweep(str(out))
    assert len(rows) == 4
    frame = pd.read_parquet(out).sort_values("scenario").reset_index(drop=True)
    pd.testing.assert_frame_equal(frame, rows)
    polars = pl.read_parquet(f"{out}/*.parquet").sort("scenario")
    assert polars.columns == list(rows.columns)
    np.testing.assert_array_equal(polars["effort"].to_numpy(), rows["effort"].to_numpy())
    table = ds.dataset(out).to_table()
    assert table.num_rows == 4
    units = {f.name: (f.metadata or {}).get(b"unit") for f in table.schema}
    assert units["effort"] == b"km2/s3" and units["deputy.final.rho_km"] == b"km"
    assert units["chief.e"] == b"" and units["terminal_position_error"] == b"km"
    assert table.schema.metadata[b"sff_jax.version"].decode() == sj.__version__

    grid = read_sweep(str(out), form="xarray")
    assert dict(grid.sizes) == {"chief.e": 2, "deputy.final.rho_km": 2}
    assert float(grid["deputy.initial.theta_deg"]) == 30.0  # held: a scalar coordinate
    assert grid["effort"].attrs["units"] == "km2/s3"
    assert grid["deputy.final.rho_km"].attrs["units"] == "km"
    for _, row in rows.iterrows():
        at = grid.sel({"chief.e": row["chief.e"], "deputy.final.rho_km":
                       row["deputy.final.rho_km"]})
        assert float(at["effort"]) == row["effort"] and int(at["scenario"]) == row["scenario"]
    with pytest.raises(SweepError, match="not a full grid"):
        grid_dataset(rows.iloc[:3])  # a chunk missing
    with pytest.raises(ValueError, match="form="):
        read_sweep(str(out), form="csv")

    # A directory of an older sff_jax (`metadata.json`) resumes, and its metadata moves over.
    os.replace(out / "_metadata.json", out / "metadata.json")
    argv[argv.index("--plot")] = "--resume"
    assert main(argv) == 0
    assert (out / "_metadata.json").exists() and not (out / "metadata.json").exists()
    pd.testing.assert_frame_equal(read_sweep(str(out)), rows)


def _scenario_file(tmp_path):
    path = tmp_path / "base.toml"
    path.write_text(sj.scenario_to_toml(BASE))
    return path


FOUR_DEVICES = """
import sys, jax
import sff_jax as sj
from sff_jax._batch.sweep import run_sweep, sweep_table
assert len(jax.devices()) == 4, jax.devices()
base = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=200.0)
run_sweep(base, sweep_table({"e": "0:0.3:3", "rho_f": "5:20:2"}), sys.argv[1], method="mpsp",
          chunk=4, model="kepler", progress=False)
"""


def test_forced_four_device_cpu_run_equals_one_device(tmp_path):
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} "
               "--xla_force_host_platform_device_count=4")
    subprocess.run([sys.executable, "-c", FOUR_DEVICES, str(tmp_path / "four")], env=env,
                   check=True, timeout=600)
    meta = json.loads((tmp_path / "four" / "_metadata.json").read_text())
    assert meta["devices"] == 4
    run_sweep(BASE, sweep_table({"e": "0:0.3:3", "rho_f": "5:20:2"}), str(tmp_path / "one"),
              method="mpsp", chunk=4, model="kepler", progress=False)
    four, one = read_sweep(str(tmp_path / "four")), read_sweep(str(tmp_path / "one"))
    assert (four["status"] == one["status"]).all()
    np.testing.assert_array_equal(four["iterations"], one["iterations"])
    np.testing.assert_allclose(four["effort"], one["effort"], rtol=1e-11)
    np.testing.assert_allclose(four["terminal_position_error"], one["terminal_position_error"],
                               atol=1e-11)


@pytest.mark.slow
def test_bench_json_has_the_documented_fields(capsys):
    assert main(["bench", "--methods", "mpsp,gmpsp", "--batch", "1", "--N", "200",
                 "--repeats", "3", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("device", "dtype", "versions", "cores", "xla_flags", "results"):
        assert key in report
    assert report["dtype"] == "float64" and len(report["results"]) == 2
    for row in report["results"]:
        for key in ("method", "batch", "N", "compile_s", "iteration_s_median", "solve_s_median",
                    "iterations", "effort", "terminal_position_error_max"):
            assert key in row
        assert row["solve_s_median"] > 0
        if row["method"] in ("mpsp", "gmpsp"):
            # The per-iteration time is a slope between two timings: at N = 200 on a loaded
            # machine it can be lost in the noise, and is then reported as null, not <= 0.
            assert row["iteration_s_median"] is None or row["iteration_s_median"] > 0
            assert row["terminal_position_error_max"] <= 1e-9
    # The headline ratio exists where both slopes do (noise can void a slope at N = 200; the
    # ratio itself is checked on known rows below).
    both = {(r["batch"], r["N"]) for r in report["results"] if r["method"] == "mpsp"
            and r["iteration_s_median"]} & {(r["batch"], r["N"]) for r in report["results"]
                                            if r["method"] == "gmpsp" and r["iteration_s_median"]}
    assert {(h["batch"], h["N"]) for h in report["gmpsp_over_mpsp"]} == both
    assert report["scaling"] == []  # one N: no exponent to fit
    assert main(["bench", "--batch", "0"]) == 2


def test_bench_scaling_exponent_and_headline_ratio_of_known_rows():
    """The N-scaling fit and the G-MPSP/MPSP ratio on rows whose answer is known: time ∝ N^1.5
    and ∝ N^1; G-MPSP twice MPSP-RK4 per iteration; a method with no slope gets no ratio."""
    rows = [{"method": "mpsp", "batch": 1, "N": n, "iteration_s_median": 1e-6 * n ** 1.5,
             "solve_s_median": 1e-5 * n} for n in (100, 400, 1600)]
    rows += [{"method": "gmpsp", "batch": 1, "N": n, "iteration_s_median": 2e-6 * n ** 1.5,
              "solve_s_median": 3e-5 * n} for n in (100, 400)]
    rows.append({"method": "gmpsp", "batch": 8, "N": 100, "iteration_s_median": None,
                 "solve_s_median": 1.0})
    fits = {(f["method"], f["quantity"]): f for f in scaling_exponents(rows)}
    assert fits[("mpsp", "iteration_s_median")]["exponent"] == pytest.approx(1.5, rel=1e-12)
    assert fits[("mpsp", "solve_s_median")]["exponent"] == pytest.approx(1.0, rel=1e-12)
    assert fits[("mpsp", "solve_s_median")]["N"] == [100, 400, 1600]
    assert fits[("gmpsp", "iteration_s_median")]["exponent"] == pytest.approx(1.5, rel=1e-12)
    assert not any(f["batch"] == 8 for f in fits.values())  # one N only
    ratios = headline_ratios(rows)
    assert [(h["batch"], h["N"]) for h in ratios] == [(1, 100), (1, 400)]
    assert all(h["gmpsp_over_mpsp_rk4"] == pytest.approx(2.0, rel=1e-12) for h in ratios)


def test_peer_ratios_per_scenario_and_per_core_of_known_rows():
    """A peer's re-solve per scenario over a JAX method's solve per scenario, at the same N
    and model; per core, the JAX row's time counts once per device it ran on; a peer run at
    several batches counts at its largest."""
    rows = [{"method": "fatrop", "batch": 1, "N": 2000, "model": "kepler", "devices": 1,
             "solve_s_median": 0.3},
            {"method": "ipopt", "batch": 4, "N": 2000, "model": "kepler", "devices": 1,
             "solve_s_median": 4.0},
            {"method": "ipopt", "batch": 1, "N": 2000, "model": "kepler", "devices": 1,
             "solve_s_median": 0.9},
            {"method": "mpsp", "batch": 1024, "N": 2000, "model": "kepler", "devices": 2,
             "solve_s_median": 2.048},
            {"method": "mpsp", "batch": 1, "N": 500, "model": "kepler", "devices": 1,
             "solve_s_median": 0.01}]
    ratios = {(h["peer"], h["method"], h["batch"]): h for h in peer_ratios(rows)}
    assert set(ratios) == {("fatrop", "mpsp", 1024), ("ipopt", "mpsp", 1024)}  # same N only
    fatrop = ratios[("fatrop", "mpsp", 1024)]
    assert fatrop["per_scenario"] == pytest.approx(0.3 / 0.002, rel=1e-12)
    assert fatrop["per_core"] == pytest.approx(0.3 / 0.004, rel=1e-12)
    assert ratios[("ipopt", "mpsp", 1024)]["per_scenario"] == pytest.approx(500.0, rel=1e-12)
    assert ratios[("ipopt", "mpsp", 1024)]["peer_batch"] == 4
    assert len(peer_ratios(rows)) == 2
    text = format_bench({"device": "cpu", "devices": 2, "dtype": "float64", "cores": 2,
                         "versions": {"jax": "x"}, "model": "kepler", "repeats": 1,
                         "results": [], "gmpsp_over_mpsp": [], "scaling": [],
                         "peer_ratios": peer_ratios(rows)})
    assert "fatrop re-solve / mpsp batch 1024 (2 cores), N 2000: 150.0x per scenario, " \
           "75.0x per core" in text


def test_bench_runs_a_peer_one_scenario_at_a_time_and_skips_large_batches(capsys):
    # the memory check sizes a peer for one scenario (it never holds a batch); batches over
    # PEER_MAX_BATCH are skipped, not refused
    import jax

    assert main(["bench", "--methods", "fatrop,ipopt", "--batch", "1024", "--N", "2000",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["results"] == []
    # the bench times compiles with the persistent cache off, and leaves it as it found it
    assert jax.config.jax_enable_compilation_cache


def test_axes_are_scenario_keys_and_the_short_flags_are_aliases():
    by_key = sweep_table({"chief.e": "0:0.2:3", "deputy.final.rho_km": "5:20:2",
                          "deputy.initial.m": "0.5", "weights.r": "1e8:1e9:2"})
    by_alias = sweep_table({"e": "0:0.2:3", "rho_f": "5:20:2", "deputy.initial.m": "0.5",
                            "weights.r": "1e8:1e9:2"})
    assert list(by_key) == ["scenario", "chief.e", "deputy.initial.m", "deputy.final.rho_km",
                            "weights.r"]
    for column in by_key:
        np.testing.assert_array_equal(by_key[column], by_alias[column])
    scenarios = table_scenarios(BASE, by_key)
    for k, s in enumerate(scenarios):
        assert s.chief.e == by_key["chief.e"][k] and s.initial.m == 0.5
        assert s.final.rho_km == by_key["deputy.final.rho_km"][k]
        assert s.r_weight == by_key["weights.r"][k]
    with pytest.raises(SweepError, match="unknown axis 'transfer.tf_s'"):
        sweep_table({"transfer.tf_s": "100:200:2"})
    with pytest.raises(SweepError, match="given twice"):
        sweep_table({"e": "0:0.1:2", "chief.e": "0.2"})


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("processes", [2, 3])
def test_multi_process_sweep_writes_exactly_the_rows_of_one_process(tmp_path, processes):
    """`sff-jax sweep --distributed` as P local processes of JAX's multi-controller runtime
    (a localhost coordinator, one CPU device each): the merged directory holds bit for bit the
    rows of a one-process run, each process wrote its own chunks (i mod P), and each
    process's progress counts its own scenarios."""
    argv = ["sweep", "--method", "mpsp", "--model", "kepler", "--scenario-file",
            str(_scenario_file(tmp_path)), "--e", "0:0.3:3", "--rho-f", "5:20:2",
            "--chunk", "2"]
    assert main([*argv, "--out", str(tmp_path / "one"), "--quiet"]) == 0
    port = _free_port()
    env = dict(os.environ, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}",
               JAX_NUM_PROCESSES=str(processes), JAX_PLATFORMS="cpu")
    out = tmp_path / "many"
    runs = [subprocess.Popen([sys.executable, "-m", "sff_jax", *argv, "--out", str(out),
                              "--distributed"], env=dict(env, JAX_PROCESS_ID=str(i)),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for i in range(processes)]
    results = [run.communicate(timeout=600) for run in runs]
    for run, (stdout, stderr) in zip(runs, results, strict=True):
        assert run.returncode == 0, stderr[-2000:]
        assert "6/6 converged" in stdout  # every process summarises the merged directory
    for i, (_, stderr) in enumerate(results):
        mine = [c for c in range(3) if c % processes == i]
        assert "\r" not in stderr  # not a terminal: the bar is written as lines
        bar = [line for line in stderr.splitlines() if "scenarios" in line]  # N/s or s/N
        assert bar and bar[-1].startswith(f"process {i}/{processes}:"), bar
        assert f" {2 * len(mine)}/{2 * len(mine)} [" in bar[-1], bar
    meta = json.loads((out / "_metadata.json").read_text())
    assert meta["process_count"] == processes and meta["process_index"] == 0
    one, many = read_sweep(str(tmp_path / "one")), read_sweep(str(out))
    assert one.equals(many)  # bitwise: the same compiled program on the same rows
    if processes != 2:
        return
    # A process killed mid-run: its chunk 1 absent and a partial file left. Rerunning the same
    # command with --resume on every process solves that chunk alone.
    os.remove(out / "chunk-00001.parquet")
    (out / ".chunk-00001.parquet.tmp").write_bytes(b"cut short")
    kept = {p.name: p.stat().st_mtime_ns for p in out.glob("chunk-*.parquet")}
    env["JAX_COORDINATOR_ADDRESS"] = f"127.0.0.1:{_free_port()}"  # a new job
    runs = [subprocess.Popen([sys.executable, "-m", "sff_jax", *argv, "--out", str(out),
                              "--distributed", "--resume", "--quiet"],
                             env=dict(env, JAX_PROCESS_ID=str(i)), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for i in range(processes)]
    for run in runs:
        _, stderr = run.communicate(timeout=600)
        assert run.returncode == 0, stderr[-2000:]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("chunk-*.parquet")
            if p.name in kept} == kept
    assert (out / "chunk-00001.parquet").exists()
    assert not (out / ".chunk-00001.parquet.tmp").exists()
    assert one.equals(read_sweep(str(out)))


SWEEPS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"
NOISE_ROWS = ("%rho_e", "truth terminal error [km]")
"""Summary rows at rounding level (~1e-13), whose digits change with the machine and the XLA
flags: the page's and the run's values must both be below 1e-11 (the page says so)."""


def _printed_sweeps(page: Path) -> list[tuple[list[str], list[str]]]:
    """Every `$ sff-jax sweep ...` in a ```text block of `page`: (its argv, the lines printed
    after it)."""
    found = []
    for block in re.findall(r"^```text\n(.*?)^```", page.read_text(encoding="utf-8"),
                            re.S | re.M):
        if block.startswith("$ sff-jax sweep"):
            text = block.replace("\\\n", " ")
            command, _, output = text.partition("\n")
            found.append((shlex.split(command)[3:], output.rstrip("\n").splitlines()))
    return found


def test_the_sweeps_page_prints_what_the_sweep_prints(tmp_path):
    """The page's printed sweep is this code's output, line for line (rounding-level rows
    apart, see `NOISE_ROWS`)."""
    printed = _printed_sweeps(SWEEPS_PAGE)
    assert len(printed) == 1
    argv, page_lines = printed[0]
    if "--plot" in argv:
        pytest.importorskip("matplotlib")
    done = subprocess.run([sys.executable, "-m", "sff_jax", "sweep", *argv, "--quiet"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    run_lines = done.stdout.rstrip("\n").splitlines()
    assert len(run_lines) == len(page_lines), done.stdout
    for page_line, run_line in zip(page_lines, run_lines, strict=True):
        label = next((r for r in NOISE_ROWS if page_line.startswith(r)), None)
        if label is None:
            assert run_line == page_line
            continue
        assert run_line.startswith(label)
        for text in (page_line, run_line):
            values = [float(v) for v in text[len(label):].split()]
            assert len(values) == 3 and max(map(abs, values)) < 1e-11, text
