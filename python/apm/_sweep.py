"""``apm.sweep``: one scenario over controllers x a grid of configuration
values x seeds, as a pandas DataFrame, run in this process or on a Dask
cluster. pandas (and, for a cluster, dask.distributed) are imported on
the first call, not by ``import apm``: they are the ``sweep`` extra,
``pip install 'apm-shared-compliance[sweep]'``."""

from __future__ import annotations

import os

from . import _apm  # type: ignore[attr-defined]  # (the stubs are __init__.pyi's)
from ._errors import SweepError

EXTRA = "apm-shared-compliance[sweep]"

#: The columns before the grid keys and after the metrics.
_LEADING = ("run", "scenario", "controller", "seed")
_TRAILING = ("crashed", "rejected_steps", "nonfinite_commands", "sim_s", "error")

_DTYPES = {"int": "int64", "float": "float64", "bool": "bool", "str": "object"}


def _pandas():
    try:
        import pandas  # type: ignore[import-untyped]
    except ImportError as e:
        raise ImportError(
            f"apm.sweep needs pandas, which apm does not install by itself: "
            f"pip install '{EXTRA}' (pandas, pyarrow and dask[distributed])"
        ) from e
    return pandas


def _levels(key: str, levels) -> list:
    """A grid entry's levels: a list, tuple, range or 1-D array is the
    levels, anything else one level."""
    if isinstance(levels, (list, tuple, range)):
        return list(levels)
    if hasattr(levels, "ndim") and hasattr(levels, "tolist") and levels.ndim >= 1:
        return levels.tolist()
    return [levels]


def _seeds(seeds) -> list:
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__iter__"):
        raise SweepError(f"seeds must be an iterable of ints (range(20), [1, 2]), not {seeds!r}", "seeds",
                         value=seeds)
    out = []
    for s in seeds:
        if isinstance(s, bool) or not hasattr(s, "__index__"):
            raise SweepError(f"seed {s!r} is not an int", "seeds", value=s)
        s = s.__index__()
        if not 0 <= s < 2**64:
            raise SweepError(f"seed {s} is not in [0, 2**64)", "seeds", value=s)
        out.append(s)
    return out


def _run_chunk(chunk: tuple) -> tuple:
    """Runs one chunk of a plan's runs, in whatever process it was sent to
    (a Dask worker): ``(apm version, rows)``. The version lets the caller
    refuse rows of another build."""
    scenario, realism, runs = chunk
    return _apm.__version__, _apm.sweep_rows(scenario, realism, runs, 1)


def _threads(client) -> int:
    """The cluster's worker threads (``Client.nthreads``: every worker,
    where ``scheduler_info`` lists only the first few)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:
        return 1


def sweep(scenario, controllers, grid, seeds, client=None, *, realism="lab", chunk_size=None, threads=None):
    """Every run of ``scenario`` for each controller x each combination of
    the grid's levels x each seed, one DataFrame row per run.

    ``controllers``: a registered name or a list of them. ``grid``: a dict
    ``{configuration key: levels}``, the keys dotted as ``apm config``
    prints them (``translational_admittance.params.stiffness``); a list
    (or tuple, range, 1-D array) is the key's levels, any other value one
    level; a vector key's levels are lists (``[[5, 5, 5], [25, 25, 25]]``).
    ``seeds``: an iterable of ints (``range(20)``). Everything is checked
    first (every name, every level built into every controller): a
    refusal is an ``apm.SweepError`` before anything runs or is submitted.

    Without ``client`` the runs go on ``threads`` threads of this process
    (default ``os.cpu_count()``); with a ``dask.distributed.Client``, on
    its cluster, as one task per chunk of ``chunk_size`` runs (default:
    about four chunks per worker thread). A row depends on its run alone, so the
    two give the same DataFrame, bit for bit.

    Columns: ``run``, ``scenario``, ``controller``, ``seed``, the grid keys
    (int64, float64, bool, or str for strings and arrays as TOML text), the
    scenario's metrics (float64, NaN where a run has none), ``crashed``,
    ``rejected_steps``, ``nonfinite_commands``, ``sim_s`` and ``error``
    (``None`` where the run ran)."""
    pd = _pandas()
    if isinstance(controllers, str):
        controllers = [controllers]
    elif not hasattr(controllers, "__iter__"):
        raise SweepError(f"controllers must be a name or a list of names, not {controllers!r}", "controllers",
                         value=controllers)
    else:
        controllers = list(controllers)
        for c in controllers:
            if not isinstance(c, str):
                raise SweepError(f"controller {c!r} is not a name (str)", "controllers", value=c)
    if not hasattr(grid, "items"):
        raise SweepError(f"grid must be a dict {{key: levels}}, not {type(grid).__name__}", "grid", value=grid)
    pairs = []
    for key, levels in grid.items():
        if not isinstance(key, str):
            raise SweepError(f"grid key {key!r} is not a str", "grid", value=key)
        pairs.append((key, _levels(key, levels)))
    if not isinstance(realism, str):
        raise SweepError(f"realism must be 'lab' or 'ideal', not {realism!r}", "realism", value=realism)
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(chunk_size, int)
                                   or chunk_size < 1):
        raise ValueError(f"chunk_size must be an int >= 1, not {chunk_size!r}")
    name, columns, runs = _apm.sweep_plan(scenario, controllers, pairs, _seeds(seeds), realism)
    for key, _, _ in columns:
        if key in _LEADING or key in _TRAILING:
            raise SweepError(f"grid key {key!r} is also a column of the result", "grid", key)

    if client is None:
        n = threads if threads is not None else (os.cpu_count() or 1)
        rows = _apm.sweep_rows(name, realism, runs, max(1, int(n)))
    else:
        size = chunk_size or max(1, -(-len(runs) // (4 * _threads(client))))
        chunks = [(name, realism, runs[i:i + size]) for i in range(0, len(runs), size)]
        futures = client.map(_run_chunk, chunks, pure=False)
        rows = []
        for version, part in client.gather(futures):
            if version != _apm.__version__:
                raise RuntimeError(f"a Dask worker runs apm {version}, this process {_apm.__version__}: "
                                   "the rows would not be this build's")
            rows.extend(part)
        rows.sort(key=lambda r: r[0])
        if [r[0] for r in rows] != list(range(len(runs))):
            raise RuntimeError("the cluster returned rows that are not one per run")
    return _frame(pd, name, columns, runs, rows)


def _frame(pd, scenario, columns, runs, rows):
    import numpy as np

    metrics = {}
    for r in rows:
        for m in r[1]:
            metrics.setdefault(m, None)
    data = {
        "run": np.array([r[0] for r in runs], dtype="int64"),
        "scenario": np.array([scenario] * len(runs), dtype="object"),
        "controller": np.array([r[1] for r in runs], dtype="object"),
    }
    seeds = [r[4] for r in runs]
    data["seed"] = np.array(seeds, dtype="int64" if max(seeds) < 2**63 else "uint64")
    for j, (key, kind, levels) in enumerate(columns):
        data[key] = np.array([levels[r[3][j]] for r in runs], dtype=_DTYPES[kind])
    nan = float("nan")
    for m in metrics:
        data[m] = np.array([r[1].get(m, nan) for r in rows], dtype="float64")
    data["crashed"] = np.array([r[2] for r in rows], dtype="bool")
    data["rejected_steps"] = np.array([r[3] for r in rows], dtype="int64")
    data["nonfinite_commands"] = np.array([r[4] for r in rows], dtype="int64")
    data["sim_s"] = np.array([r[5] for r in rows], dtype="float64")
    frame = pd.DataFrame(data)
    # Object, explicitly: pandas 3 would make a column of str and None a
    # string column of str and NaN.
    frame["error"] = pd.Series([r[6] for r in rows], dtype="object")
    return frame
