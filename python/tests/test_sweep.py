"""``apm.sweep`` (issue #25, part 3): the DataFrame of a sweep, run in this
process and on a real Dask ``LocalCluster`` of 2 worker processes on
loopback (the same rows, bit for bit, a worker killed mid-sweep
included), and its refusals before anything is submitted. The cluster
tests take some 20 s, most of it the 200-run sweeps themselves."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from distributed import Client, LocalCluster
from pandas.testing import assert_frame_equal

import apm

STIFFNESS = "translational_admittance.params.stiffness"
#: 2 controllers x 2 x 5 levels x 10 seeds: 200 runs.
GRID200 = {STIFFNESS: [[5.0, 5.0, 5.0], [25.0, 25.0, 25.0]],
           "force_estimator_alpha": [0.05, 0.1, 0.2, 0.5, 1.0]}
CONTROLLERS = ["paper-compliant", "paper-soft"]
SEEDS = range(1, 11)


def sweep200(**kw) -> pd.DataFrame:
    return apm.sweep("string-pull", CONTROLLERS, GRID200, SEEDS, **kw)


def new_cluster() -> LocalCluster:
    return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=":0", silence_logs=logging.ERROR)


@pytest.fixture(scope="module")
def local200() -> pd.DataFrame:
    return sweep200(threads=2)


@pytest.fixture(scope="module")
def client():
    with new_cluster() as cluster, Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        yield c


def bits(df: pd.DataFrame) -> dict:
    """The float64 columns as their bit patterns (NaN included)."""
    return {c: df[c].to_numpy().view(np.uint64).tolist() for c in df.columns if df[c].dtype == np.float64}


# --- in-process ----------------------------------------------------------

def test_a_local_sweep_is_one_typed_row_per_run_and_each_row_is_apm_scenario():
    grid = {"force_estimator_alpha": [0.1, 1], STIFFNESS: [[5, 5, 5], [25, 25, 25]], "mass_kg": 3.53}
    df = apm.sweep("string-pull", ["paper-compliant", "paper-soft"], grid, [3, 1], threads=2)
    assert len(df) == 2 * 2 * 2 * 1 * 2
    metrics = list(apm.scenario("string-pull", "paper-compliant", seed=1)["metrics"])
    lead = ["run", "scenario", "controller", "seed", "force_estimator_alpha", STIFFNESS, "mass_kg"]
    tail = ["crashed", "rejected_steps", "nonfinite_commands", "sim_s", "error"]
    assert list(df.columns[:7]) == lead and list(df.columns[-5:]) == tail
    assert sorted(df.columns[7:-5]) == sorted(metrics)
    assert df["run"].tolist() == list(range(16))
    # Controller, then the first key, the second, then the seeds.
    assert df["controller"].tolist() == ["paper-compliant"] * 8 + ["paper-soft"] * 8
    assert df["seed"].tolist() == [3, 1] * 8
    assert df["force_estimator_alpha"].tolist() == ([0.1] * 4 + [1.0] * 4) * 2
    assert df[STIFFNESS].tolist()[:4] == ["[5, 5, 5]", "[5, 5, 5]", "[25, 25, 25]", "[25, 25, 25]"]
    dtypes = {c: str(df[c].dtype) for c in df.columns}
    assert dtypes["run"] == dtypes["seed"] == dtypes["rejected_steps"] == dtypes["nonfinite_commands"] == "int64"
    assert dtypes["force_estimator_alpha"] == dtypes["mass_kg"] == dtypes["sim_s"] == "float64"
    assert all(dtypes[m] == "float64" for m in metrics)
    assert dtypes["crashed"] == "bool" and dtypes["error"] == "object"
    assert pd.api.types.is_string_dtype(df[STIFFNESS]) and pd.api.types.is_string_dtype(df["controller"])
    assert df["error"].isna().all() and (df["sim_s"] > 0).all()
    # Each row is apm.scenario with the row's configuration and seed,
    # bit for bit.
    for i in (0, 6, 13):
        row = df.iloc[i]
        k = [float(x) for x in row[STIFFNESS].strip("[]").split(",")]
        config = {"force_estimator_alpha": row["force_estimator_alpha"], "mass_kg": 3.53,
                  "translational_admittance": {"params": {"stiffness": k}}}
        one = apm.scenario("string-pull", row["controller"], seed=int(row["seed"]), config=config)
        # (JSON has null for a NaN metric.)
        want = {m: np.nan if v is None else v for m, v in one["metrics"].items()}
        assert all(row[m] == want[m] or (np.isnan(row[m]) and np.isnan(want[m])) for m in metrics), i
        assert (row["crashed"], row["rejected_steps"]) == (one["crashed"], one["rejected_steps"])
    # The grid's values are the ones flown: F / K_v, 3 N over a stiffness
    # of 5 against 25, within the estimator's bias.
    shift = df["steady_reference_shift_y_m"]
    assert abs(shift[1] / shift[3] - 5.0) < 0.5, (shift[1], shift[3])
    # The number of threads changes nothing.
    assert_frame_equal(apm.sweep("string-pull", ["paper-compliant", "paper-soft"], grid, [3, 1], threads=1), df,
                       check_exact=True)


def test_a_run_carries_its_levels_as_plain_python_values_not_text():
    """A run's levels are the grid's values (no ``KEY=VALUE`` text), they
    pickle, and a run sent through pickle gives the same row, bit for bit."""
    import pickle
    from apm import _apm
    grid = [("force_estimator_alpha", [0.1, 1]), (STIFFNESS, [[5, 5, 5]]), ("mass_kg", [3.53])]
    name, columns, runs = _apm.sweep_plan("string-pull", ["paper-soft"], grid, [2], "lab")
    assert len(runs) == 2
    index, controller, levels, picked, seed = runs[1]
    assert (index, controller, picked, seed) == (1, "paper-soft", [1, 0, 0], 2)
    assert levels == [("force_estimator_alpha", 1), (STIFFNESS, [5, 5, 5]), ("mass_kg", 3.53)]
    assert [type(v) for _, v in levels] == [int, list, float]
    back = pickle.loads(pickle.dumps(runs))
    assert back == runs
    here, there = _apm.sweep_rows(name, "lab", runs, 1), _apm.sweep_rows(name, "lab", back, 1)
    assert [r[0] for r in here] == [0, 1] and all(r[6] is None for r in here)
    assert [{m: np.float64(v).view(np.uint64) for m, v in r[1].items()} for r in here] == \
        [{m: np.float64(v).view(np.uint64) for m, v in r[1].items()} for r in there]
    with pytest.raises(TypeError):
        _apm.sweep_rows(name, "lab", [(0, "paper-soft", [("mass_kg", object())], [0], 1)], 1)


def test_a_run_refused_only_in_combination_is_a_row_with_its_error_and_nan_metrics(tmp_path):
    # mass_kg = 4 and max_thrust_n = 40 are each fine over the default;
    # together the hover thrust is outside the range.
    df = apm.sweep("string-pull", "paper-compliant", {"mass_kg": 4.0, "thrust.max_thrust_n": [40.0, 76.0]},
                   [1], threads=2)
    assert len(df) == 2
    bad, good = df.iloc[0], df.iloc[1]
    assert "hover thrust" in bad["error"] and np.isnan(bad["steady_displacement_y_m"]) and bad["sim_s"] == 0.0
    assert good["error"] is None and np.isfinite(good["steady_displacement_y_m"]) and good["sim_s"] == 30.0
    # The frame goes to Parquet (pyarrow, of the sweep extra) and back.
    df.to_parquet(tmp_path / "sweep.parquet")
    back = pd.read_parquet(tmp_path / "sweep.parquet")
    # (pandas reads a text column with nulls back as str and NaN.)
    assert back["error"][0] == df["error"][0] and pd.isna(back["error"][1])
    assert bits(back) == bits(df) and list(back.columns) == list(df.columns)


def test_grid_and_argument_refusals_are_sweep_errors_naming_the_key():
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", "paper-compliant", {"force_estimator_alpa": [0.1, 0.2]}, range(3))
    assert (e.value.field, e.value.key, e.value.value) == ("grid", "force_estimator_alpa", 0.1)
    assert e.value.message.startswith('grid["force_estimator_alpa"] = 0.1 for paper-compliant: config has no key')
    assert '"force_estimator_alpha"' in e.value.message and "--" not in e.value.message
    assert isinstance(e.value, apm.ApmError) and isinstance(e.value, ValueError)
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", "paper-compliant", {"force_estimator_alpha": [0.1, -0.5]}, range(3))
    assert (e.value.key, e.value.value) == ("force_estimator_alpha", -0.5)
    assert "is not in [0, 1]" in e.value.message
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", "paper-compliant", {"force_estimator_alpha": [0.1, "x"]}, range(3))
    assert (e.value.key, e.value.value) == ("force_estimator_alpha", "x")
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", "paper-compliant", {"mass_kg": [None]}, range(3))
    assert (e.value.key, e.value.message) == ("mass_kg", 'grid["mass_kg"] level 0: None is not a value '
                                                         "(leave the key out for its default)")
    cases = [(("string-pul", "paper-compliant", {}, [1]), "scenario"),
             (("string-pull", "paper-complaint", {}, [1]), "controllers"),
             (("string-pull", ["paper-soft", "paper-soft"], {}, [1]), "controllers"),
             (("string-pull", [], {}, [1]), "controllers"),
             (("string-pull", "paper-soft", {}, [1, 1]), "seeds"),
             (("string-pull", "paper-soft", {}, []), "seeds"),
             (("string-pull", "paper-soft", {}, [-1]), "seeds"),
             (("string-pull", "paper-soft", {}, 3), "seeds"),
             (("string-pull", "paper-soft", {"mass_kg": []}, [1]), "grid")]
    for args, field in cases:
        with pytest.raises(apm.SweepError) as e:
            apm.sweep(*args)
        assert e.value.field == field, (args, e.value.message)
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", "paper-soft", {}, [1], realism="real")
    assert e.value.field == "realism" and "unknown realism 'real'" in e.value.message
    # Picklable, as Dask ships exceptions.
    import pickle
    back = pickle.loads(pickle.dumps(e.value))
    assert (type(back), back.message, back.field, back.key) == (apm.SweepError, e.value.message, "realism", None)


class RecordingClient:
    """A stand-in for a dask Client that records every use of it."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __getattr__(self, name: str):
        self.calls.append(name)
        raise AssertionError(f"client.{name} used")


def test_a_bad_grid_key_is_refused_before_the_client_is_used():
    c = RecordingClient()
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", CONTROLLERS, {**GRID200, "force_alpha": [0.1]}, SEEDS, client=c)
    assert e.value.key == "force_alpha"
    assert c.calls == []


class InlineClient:
    """A stand-in for a dask Client of `n` one-thread workers that runs
    each mapped task here, in order, and records the chunk counts."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.mapped: list[int] = []

    def nthreads(self) -> dict:
        return {f"tcp://127.0.0.1:{9000 + i}": 1 for i in range(self.n)}

    def map(self, f, items, pure=True):
        assert pure is False and f is apm._sweep._run_chunk
        self.mapped.append(len(items))
        return [f(x) for x in reversed(items)][::-1]

    def gather(self, futures):
        return futures


def test_the_default_chunks_are_about_four_per_worker_thread():
    grid = {"force_estimator_alpha": [0.1, 0.2], "mass_kg": [3.5, 3.6]}
    local = apm.sweep("string-pull", ["paper-compliant", "paper-soft"], grid, [3, 1], threads=2)
    for n, chunks in ((1, 4), (2, 8), (64, 16)):
        c = InlineClient(n)
        df = apm.sweep("string-pull", ["paper-compliant", "paper-soft"], grid, [3, 1], client=c)
        assert c.mapped == [chunks], (n, c.mapped)
        assert_frame_equal(df, local, check_exact=True)
    c = InlineClient(2)
    apm.sweep("string-pull", ["paper-compliant", "paper-soft"], grid, [3, 1], client=c, chunk_size=5)
    assert c.mapped == [4]


def test_import_apm_imports_neither_pandas_nor_dask():
    code = ("import sys, apm; print(sorted(m for m in ('pandas', 'dask', 'distributed', 'pyarrow') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(sysconfig.get_paths()["purelib"]).parent).stdout.strip()
    assert out == "[]"


def test_without_pandas_sweep_is_an_import_error_naming_the_extra():
    code = ("import sys; sys.modules['pandas'] = None\nimport apm\n"
            "try:\n    apm.sweep('string-pull', 'paper-soft', {}, [1])\n"
            "except ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(sysconfig.get_paths()["purelib"]).parent).stdout
    assert "pip install 'apm-shared-compliance[sweep]'" in out, out


def test_the_wheel_declares_the_sweep_extra():
    from importlib.metadata import metadata
    meta = metadata("apm-shared-compliance")
    assert "sweep" in meta.get_all("Provides-Extra")
    requires = [r.replace('"', "'") for r in meta.get_all("Requires-Dist")]
    for name in ("pandas", "pyarrow", "dask[distributed]"):
        assert any(r.startswith(name) and "extra == 'sweep'" in r for r in requires), (name, requires)
    # Not core dependencies.
    assert not any(r.startswith(("pandas", "pyarrow", "dask")) and "extra ==" not in r for r in requires)


APM_BIN = os.environ.get("APM_BIN", str(Path(__file__).resolve().parents[2] / "target" / "release" / "apm"))


def test_the_rows_are_apm_sweeps_parquet_rows(tmp_path):
    """apm.sweep against the command line's `apm sweep --grid --out` (the
    CLI half of the issue) for the same grid file: the same columns, the
    same rows, every float to the bit (crashed runs' NaNs included)."""
    (tmp_path / "grid.toml").write_text(
        'scenario = "string-pull"\ncontrollers = ["paper-compliant", "paper-soft"]\nseeds = [3, 1]\n'
        '[grid]\nforce_estimator_alpha = [0.1, 1]\n'
        '"translational_admittance.params.stiffness" = [[5, 5, 5], [25, 25, 25]]\n')
    proc = subprocess.run([APM_BIN, "sweep", "--grid", str(tmp_path / "grid.toml"), "--out",
                           str(tmp_path / "cli.parquet"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{APM_BIN} sweep (the command line's half of issue #25 part 3): {proc.stderr}"
    cli = pd.read_parquet(tmp_path / "cli.parquet")
    # A TOML table's keys come sorted: the dict in that order.
    mine = apm.sweep("string-pull", ["paper-compliant", "paper-soft"],
                     {"force_estimator_alpha": [0.1, 1], STIFFNESS: [[5, 5, 5], [25, 25, 25]]}, [3, 1], threads=2)
    assert list(cli.columns) == list(mine.columns)
    assert mine["crashed"].any() and not mine["crashed"].all()
    assert bits(cli) == bits(mine)
    # (Parquet gives a text column with nulls back as str and NaN.)
    assert cli["error"].isna().tolist() == mine["error"].isna().tolist()
    rest = [c for c in mine.columns if c != "error" and mine[c].dtype != np.float64]
    for c in rest:
        assert cli[c].tolist() == mine[c].tolist(), c


# --- on a Dask cluster ----------------------------------------------------

def scheduler_state(dask_scheduler) -> tuple:
    return len(dask_scheduler.tasks), dask_scheduler.transition_counter


def test_a_bad_grid_key_submits_nothing_to_the_cluster(client):
    # No task of an earlier sweep left (their release is asynchronous).
    deadline = time.monotonic() + 30
    while client.run_on_scheduler(scheduler_state)[0]:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    before = client.run_on_scheduler(scheduler_state)
    with pytest.raises(apm.SweepError) as e:
        apm.sweep("string-pull", CONTROLLERS, {**GRID200, "force_estimator_alpha": [0.1, 2.0]}, SEEDS,
                  client=client)
    assert (e.value.key, e.value.value) == ("force_estimator_alpha", 2.0)
    assert client.run_on_scheduler(scheduler_state) == before


def test_a_200_run_sweep_on_two_worker_processes_equals_the_local_one(client, local200):
    pids = client.run(os.getpid)
    assert len(pids) == 2 and os.getpid() not in pids.values()
    df = sweep200(client=client)
    assert len(df) == 200 and df["error"].isna().all()
    assert_frame_equal(df, local200, check_exact=True)
    assert bits(df) == bits(local200)
    # Chunks of 7 runs (not a divisor of 200): the same rows.
    assert_frame_equal(sweep200(client=client, chunk_size=7), local200, check_exact=True)


def test_a_worker_killed_mid_sweep_loses_no_row(local200):
    with new_cluster() as cluster, Client(cluster) as c:
        c.wait_for_workers(2, timeout=120)
        # Each worker has imported apm (so the kill lands in a sweep, not
        # in a worker's start).
        c.run(lambda: __import__("apm").__version__)
        before = c.run(os.getpid)
        out: dict = {}

        def run() -> None:
            try:
                out["df"] = sweep200(client=c, chunk_size=5)
            except BaseException as e:  # noqa: BLE001 - re-raised below
                out["error"] = e

        def finished(dask_scheduler) -> int:
            """Chunks of the sweep whose rows the cluster holds."""
            return sum(ts.state == "memory" and str(ts.key).startswith("_run_chunk")
                       for ts in dask_scheduler.tasks.values())

        def held_by(address, dask_scheduler) -> int:
            """Chunks the worker is running or holds the rows of: lost with
            it, so run again."""
            ws = dask_scheduler.workers[address]
            return len(ws.processing) + len(ws.has_what)

        t = threading.Thread(target=run)
        t.start()
        deadline = time.monotonic() + 120
        while c.run_on_scheduler(finished) < 2:
            assert t.is_alive() and time.monotonic() < deadline, out
            time.sleep(0.01)
        address, victim = sorted(before.items())[0]
        held = c.run_on_scheduler(held_by, address)
        os.kill(victim, signal.SIGKILL)
        done_at_kill = c.run_on_scheduler(finished)
        alive_at_kill = t.is_alive()
        t.join(300)
        assert not t.is_alive()
        if "error" in out:
            raise out["error"]
        # The kill came mid-sweep: results had arrived, not all of the 40
        # chunks' (and the sweep was still waiting for them).
        assert alive_at_kill and 2 <= done_at_kill < 40, done_at_kill
        # The victim took work with it, which Dask ran again.
        assert held >= 1, held
        df = out["df"]
        assert len(df) == 200 and df["run"].tolist() == list(range(200))
        assert_frame_equal(df, local200, check_exact=True)
        # The nanny restarted the worker: a new process in the victim's
        # place.
        c.wait_for_workers(2, timeout=120)
        after = c.run(os.getpid)
        assert victim not in after.values() and len(after) == 2
