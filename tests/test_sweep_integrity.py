"""A sweep directory never mixes sweeps: a resume continues only the same sweep, a new sweep
never reuses another's files, two writers are refused, damaged files are named and recomputed,
and a failed start leaves nothing in the way of the corrected rerun."""

import dataclasses
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import sff_jax as sj
from sff_jax._batch.sweep import SweepError, read_sweep, run_sweep, summary, sweep_table
from sff_jax._cli.main import EXIT_BAD_INPUT, EXIT_NOT_CONVERGED, EXIT_OK, main

BASE = sj.get_scenario("thesis-mpsp-ecc").replace(tf_s=100.0, dt_s=1.0)
AXES = {"e": "0:0.1:5"}
OPTIONS = dict(method="lqr", chunk=2, model="hcw", progress=False)


def _sweep(out, base=BASE, axes=AXES, **changes):
    return run_sweep(base, sweep_table(axes), str(out), **(OPTIONS | changes))


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """An uninterrupted sweep (3 chunks) and its table."""
    out = tmp_path_factory.mktemp("whole") / "s"
    _sweep(out)
    return out, read_sweep(str(out))


@pytest.mark.parametrize("changes, difference", [
    ({"base": BASE.replace(final=dataclasses.replace(BASE.final, rho_km=4.0))},
     "base scenario deputy.final.rho_km: 5.0 there, 4.0 here"),
    ({"base": BASE.replace(r_weight=2e9)}, "base scenario weights.r"),
    ({"base": BASE.replace(mu_km3_s2=398600.0)}, "base scenario model.mu_km3_s2"),
    ({"model": "kepler"}, "options.model: 'hcw' there, 'kepler' here"),
    ({"method": "sdre"}, "method: 'lqr' there, 'sdre' here"),
    ({"chunk": 4}, "chunk: 2 there, 4 here"),
    ({"axes": {"e": "0:0.1:6"}}, "table_digest"),
])
def test_resume_refuses_a_directory_of_another_sweep(whole, changes, difference):
    out, _ = whole
    with pytest.raises(SweepError, match="different sweep") as err:
        _sweep(out, resume=True, **changes)
    assert difference in str(err.value)


def test_resume_refuses_another_sff_jax_version(whole, monkeypatch):
    import sff_jax._batch.sweep_dir as sweep_dir

    real = sweep_dir._package_version
    monkeypatch.setattr(sweep_dir, "_package_version",
                        lambda name: "99.0" if name == "sff_jax" else real(name))
    with pytest.raises(SweepError, match="sff_jax: .* there, '99.0' here"):
        _sweep(whole[0], resume=True)


def test_cli_resume_refuses_other_seed_or_samples(tmp_path, capsys):
    base = tmp_path / "base.toml"
    base.write_text(sj.scenario_to_toml(BASE))
    argv = ["sweep", "--method", "lqr", "--model", "hcw", "--scenario-file", str(base),
            "--e", "uniform(0,0.1)", "--out", str(tmp_path / "mc"), "--quiet"]
    assert main([*argv, "--samples", "3"]) == EXIT_OK
    capsys.readouterr()
    for extra, difference in ((["--samples", "3", "--seed", "1"], "inputs.seed: 0 there, 1 here"),
                              (["--samples", "4"], "inputs.samples: 3 there, 4 here")):
        assert main([*argv, *extra, "--resume"]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert "different sweep" in err and difference in err and err.count("\n") == 1


def test_a_new_sweep_never_reuses_stale_chunks(whole, tmp_path):
    out = tmp_path / "stale"
    _sweep(out)
    before = {p: p.read_bytes() for p in out.glob("chunk-*.parquet")}
    with pytest.raises(SweepError, match="already holds a sweep"):
        _sweep(out, model="kepler")
    os.remove(out / "_metadata.json")
    with pytest.raises(SweepError, match="3 chunk file.* and no _metadata.json"):
        _sweep(out)
    with pytest.raises(SweepError, match="no _metadata.json"):
        _sweep(out, resume=True)
    assert {p: p.read_bytes() for p in out.glob("chunk-*.parquet")} == before
    for path in before:
        os.remove(path)
    (out / "results.csv").write_text("scenario,e\n0,0.1\n")  # `--csv` of the earlier sweep
    with pytest.raises(SweepError, match="holds results.csv of an earlier sweep"):
        _sweep(out)


HOLD_LOCK = """
import sys, time
from sff_jax._batch.sweep_dir import DirectoryLock
lock = DirectoryLock(sys.argv[1]).acquire()
print("locked", flush=True)
time.sleep(600)
"""


def test_concurrent_sweeps_into_one_directory(tmp_path, capsys):
    """A second writer is refused while the first holds the lock; a lock left by a killed
    process is reported as stale and taken over; the lock is gone when the sweep ends."""
    out = tmp_path / "busy"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        base = tmp_path / "base.toml"
        base.write_text(sj.scenario_to_toml(BASE))
        argv = ["sweep", "--method", "lqr", "--model", "hcw", "--scenario-file", str(base),
                "--e", "0:0.1:3", "--out", str(out), "--quiet"]
        assert main(argv) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert f"being written by another sweep (process {holder.pid}" in err
        assert not list(out.glob("chunk-*")) and not (out / "_metadata.json").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=60)
    assert (out / ".lock-0").exists()  # what a killed process leaves
    assert main(argv) == EXIT_OK
    err = capsys.readouterr().err
    assert f"stale lock of process {holder.pid}" in err and "no longer running" in err
    assert not (out / ".lock-0").exists() and len(read_sweep(str(out))) == 3


def test_damaged_chunks_are_named_and_recomputed(whole, tmp_path, capsys):
    out = tmp_path / "damaged"
    _sweep(out)
    chunks = sorted(out.glob("chunk-*.parquet"))
    chunks[0].write_bytes(chunks[0].read_bytes()[:100])  # truncated
    chunks[1].write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 3000,
                                                                  dtype=np.uint8)))
    chunks[2].write_bytes(b"")  # empty
    with pytest.raises(SweepError, match="chunk-00000.parquet is damaged"):
        read_sweep(str(out))
    _sweep(out, resume=True)
    err = capsys.readouterr().err
    for path in chunks:
        assert f"{path} is damaged" in err and "recomputing it" in err
    assert read_sweep(str(out)).equals(whole[1])


@pytest.mark.parametrize("other", [{"axes": {"e": "0.2:0.3:5"}}, {"model": "kepler"}])
def test_a_chunk_of_another_sweep_is_recomputed(whole, tmp_path, capsys, other):
    """A chunk copied in from another sweep, with other inputs or with the same inputs solved
    on another model, is recognised by the identity tag each chunk carries."""
    out = tmp_path / "mixed"
    _sweep(out)
    _sweep(tmp_path / "other", **other)
    os.replace(tmp_path / "other" / "chunk-00001.parquet", out / "chunk-00001.parquet")
    _sweep(out, resume=True)
    assert "chunk-00001.parquet is damaged (written by another sweep" in \
        capsys.readouterr().err
    assert read_sweep(str(out)).equals(whole[1])


def test_damaged_metadata_is_refused_naming_the_file(tmp_path, capsys):
    out = tmp_path / "meta"
    _sweep(out)
    (out / "_metadata.json").write_text('{"identity": ')
    base = tmp_path / "base.toml"
    base.write_text(sj.scenario_to_toml(BASE))
    code = main(["sweep", "--method", "lqr", "--model", "hcw", "--scenario-file", str(base),
                 "--e", "0:0.1:5", "--chunk", "2", "--out", str(out), "--resume", "--quiet"])
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT and "_metadata.json is damaged" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_failed_start_leaves_no_directory(tmp_path, monkeypatch):
    import sff_jax._batch.sweep as sweep

    def broken(*args, **kwargs):
        raise RuntimeError("out of memory while setting up")

    out = tmp_path / "failed"
    monkeypatch.setattr(sweep, "table_params", broken)
    with pytest.raises(RuntimeError, match="setting up"):
        _sweep(out)
    assert not out.exists()
    monkeypatch.undo()
    _sweep(out)  # the corrected rerun, no --resume needed
    assert len(read_sweep(str(out))) == 5


def test_a_failure_while_launching_a_chunk_keeps_the_chunk_already_solved(tmp_path,
                                                                           monkeypatch, whole):
    """The sweep writes chunk k while chunk k + 1 solves: a failure launching k + 1 (here the
    second chunk's set-up) still writes chunk k, and `resume` finishes the sweep."""
    import sff_jax._batch.sweep as sweep

    real, calls = sweep.table_params, []

    def fails_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise MemoryError("host memory ran out building chunk 1")
        return real(*args, **kwargs)

    out = tmp_path / "cut"
    monkeypatch.setattr(sweep, "table_params", fails_second)
    with pytest.raises(MemoryError):
        _sweep(out)
    assert sorted(p.name for p in out.glob("chunk-*.parquet")) == ["chunk-00000.parquet"]
    monkeypatch.undo()
    _sweep(out, resume=True)
    assert read_sweep(str(out)).equals(whole[1])


def test_chunk_larger_than_the_sweep_is_cut_to_it(tmp_path):
    record = _sweep(tmp_path / "big", axes={"e": "0:0.1:2"}, chunk=1_000_000_000)
    assert record["chunk"] == 2 and record["chunks"] == 1
    meta = json.loads((tmp_path / "big" / "_metadata.json").read_text())
    assert meta["identity"]["chunk"] == 2 and len(read_sweep(str(tmp_path / "big"))) == 2


def test_summary_quantiles_leave_out_rows_that_did_not_converge():
    df = pd.DataFrame({
        "converged": [True, True, True, False],
        "rho_error_pct": [1e-12, 2e-12, 3e-12, -48.0], "effort": [1.0, 2.0, 3.0, 1e9],
        "delta_v": [0.1, 0.2, 0.3, 99.0], "terminal_position_error": [1e-13, 2e-13, 3e-13, 9.0],
    })
    stats = summary(df)
    assert stats["left_out"] == 1 and stats["converged"] == 3
    assert stats["rho_error_pct"]["q50"] == 2e-12 and stats["effort"]["q95"] <= 3.0
    assert stats["rho_error_pct"]["count"] == 3


def test_sweep_exit_status_and_rendezvous_rows(tmp_path, capsys):
    """A rendezvous row (ρ_f = 0) converges and counts as converged; rows stopped by
    --max-iter give exit status 3 and are left out of the quantiles."""
    base = tmp_path / "base.toml"
    base.write_text(sj.scenario_to_toml(BASE))
    argv = ["sweep", "--method", "mpsp", "--scheme", "euler", "--model", "kepler",
            "--scenario-file", str(base), "--rho-f", "0:5:2", "--quiet", "--json"]
    assert main([*argv, "--out", str(tmp_path / "ok")]) == EXIT_OK
    stats = json.loads(capsys.readouterr().out)["summary"]
    assert stats["converged"] == 2 and stats["left_out"] == 0
    assert stats["rho_error_pct"]["count"] == 1  # %ρ_e is undefined for the rendezvous row
    df = read_sweep(str(tmp_path / "ok"))
    assert np.isnan(df["rho_error_pct"][0])
    assert df["predicted_terminal_position_error"].max() <= 1e-9
    assert main([*argv[:-1], "--out", str(tmp_path / "cut"), "--max-iter", "1"]) == \
        EXIT_NOT_CONVERGED
    out = capsys.readouterr().out
    assert "0/2 converged" in out and "2 not converged left out" in out


def _cli_sweep(tmp_path, out, *axis_args, resume=False):
    """`sff-jax sweep` of LQR on HCW over BASE (N = 100), chunks of 2: its exit status."""
    base = tmp_path / "base.toml"
    base.write_text(sj.scenario_to_toml(BASE))
    return main(["sweep", "--method", "lqr", "--model", "hcw", "--scenario-file", str(base),
                 *axis_args, "--chunk", "2", "--out", str(out), "--quiet",
                 *(["--resume"] if resume else [])])


def test_resume_into_a_missing_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "typo" / "s"
    assert _cli_sweep(tmp_path, out, "--e", "0:0.1:5", resume=True) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist, so there is nothing to resume" in err
    assert not (tmp_path / "typo").exists()


def test_a_failed_start_removes_the_parents_it_created(tmp_path, monkeypatch):
    import sff_jax._batch.sweep as sweep

    def broken(*args, **kwargs):
        raise KeyboardInterrupt  # as a Ctrl-C while the first chunk is set up

    (tmp_path / "kept").mkdir()
    monkeypatch.setattr(sweep, "table_params", broken)
    with pytest.raises(KeyboardInterrupt):
        _sweep(tmp_path / "kept" / "a" / "b")
    assert sorted(os.listdir(tmp_path)) == ["kept"] and not os.listdir(tmp_path / "kept")


def test_resume_keeps_the_first_record_and_compares_the_sweep_not_its_spelling(tmp_path,
                                                                              capsys):
    """`_metadata.json` keeps the first run's record (command line, start, device) and adds
    each resume's; `--axis chief.e=0.0:0.10:5` is the sweep `--e 0:0.1:5` started, so its
    resume is accepted, and a different grid is still refused."""
    out = tmp_path / "s"
    assert _cli_sweep(tmp_path, out, "--e", "0:0.1:5") == EXIT_OK
    first = json.loads((out / "_metadata.json").read_text())
    os.remove(out / "chunk-00001.parquet")
    assert _cli_sweep(tmp_path, out, "--e", "0:0.1:5", "--csv", resume=True) == EXIT_OK
    meta = json.loads((out / "_metadata.json").read_text())
    assert meta["command_line"] == first["command_line"]
    assert meta["started"] == first["started"] and meta["device"] == first["device"]
    assert len(meta["resumes"]) == 1 and "--csv" in meta["resumes"][0]["command_line"]
    os.remove(out / "chunk-00002.parquet")
    assert _cli_sweep(tmp_path, out, "--axis", "chief.e=0.0:0.10:5", "--seed", "3",
                      resume=True) == EXIT_OK  # no draws: the seed changes no row
    assert _cli_sweep(tmp_path, out, "--axis", "chief.e= 0 : .1 : 5", resume=True) == EXIT_OK
    capsys.readouterr()
    meta = json.loads((out / "_metadata.json").read_text())
    assert meta["command_line"] == first["command_line"] and len(meta["resumes"]) == 3
    given = [r["command_line"][r["command_line"].index("--axis") + 1]
             for r in meta["resumes"][1:]]
    assert given == ["chief.e=0.0:0.10:5", "chief.e= 0 : .1 : 5"]
    assert len(read_sweep(str(out))) == 5
    assert _cli_sweep(tmp_path, out, "--e", "0:0.1:6", resume=True) == EXIT_BAD_INPUT
    assert "different sweep" in capsys.readouterr().err


def test_read_sweep_refuses_missing_chunks_naming_them(whole, tmp_path):
    pytest.importorskip("xarray")
    out = tmp_path / "cut"
    out.mkdir()
    for name in os.listdir(whole[0]):
        if not name.startswith("."):
            (out / name).write_bytes((whole[0] / name).read_bytes())
    os.remove(out / "chunk-00001.parquet")
    for form in ("pandas", "xarray"):
        with pytest.raises(SweepError, match=r"1 of its chunks are missing "
                                             r"\(chunk-00001.parquet\)"):
            read_sweep(str(out), form=form)
