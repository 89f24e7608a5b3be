#!/usr/bin/env python3
"""Runs per second of ``apm.sweep``: in this process on ``--threads``
threads against a Dask ``LocalCluster`` of ``--workers`` worker processes
(one thread each) on loopback, for the same sweep (string-pull, 2
controllers x 2 stiffnesses x 5 estimator gains x ``--seeds`` seeds: 200
runs by default). Each figure is the median of ``--repeats`` timed sweeps
after one untimed warm-up (the cluster is started, and its workers have
imported apm, before the first); the cluster's DataFrame is checked equal
to the local one, bit for bit. A benchmark, not a test: the numbers depend
on the machine and its load.

    python/.venv/bin/python python/benches/bench_sweep.py [--seeds N]
        [--threads T] [--workers W] [--repeats R] [--chunk-size C] [--json]

Run it from anywhere but python/ (python/apm would shadow the installed
package). Needs the sweep extra: pip install 'apm-shared-compliance[sweep]'.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import sys
import time

import apm

GRID = {"translational_admittance.params.stiffness": [[5.0, 5.0, 5.0], [25.0, 25.0, 25.0]],
        "force_estimator_alpha": [0.05, 0.1, 0.2, 0.5, 1.0]}
CONTROLLERS = ["paper-compliant", "paper-soft"]


def timed(repeats: int, call) -> tuple[list[float], object]:
    out = call()  # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = call()
        times.append(time.perf_counter() - t)
    return times, out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per combination (20 runs each)")
    ap.add_argument("--threads", type=int, default=2, help="threads of the local sweep")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the LocalCluster")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--chunk-size", type=int, default=None, help="runs per Dask task (default: apm.sweep's)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from distributed import Client, LocalCluster
    from pandas.testing import assert_frame_equal

    seeds = range(1, args.seeds + 1)
    runs = len(CONTROLLERS) * 2 * 5 * args.seeds

    def local():
        return apm.sweep("string-pull", CONTROLLERS, GRID, seeds, threads=args.threads)

    print(f"bench_sweep: {runs} runs locally on {args.threads} threads", file=sys.stderr)
    local_times, local_df = timed(args.repeats, local)
    print(f"bench_sweep: {runs} runs on a LocalCluster of {args.workers} workers", file=sys.stderr)
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        client.wait_for_workers(args.workers)
        client.run(lambda: __import__("apm").__version__)
        cluster_times, cluster_df = timed(args.repeats, lambda: apm.sweep(
            "string-pull", CONTROLLERS, GRID, seeds, client=client, chunk_size=args.chunk_size))
    assert_frame_equal(cluster_df, local_df, check_exact=True)
    result = {
        "runs": runs,
        "repeats": args.repeats,
        "local_threads": args.threads,
        "cluster_workers": args.workers,
        "local_median_s": statistics.median(local_times),
        "cluster_median_s": statistics.median(cluster_times),
    }
    result["local_runs_per_s"] = runs / result["local_median_s"]
    result["cluster_runs_per_s"] = runs / result["cluster_median_s"]
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{runs} runs, median of {args.repeats}; the cluster's rows equal the local ones bit for bit")
    print(f"{'':<36} {'s':>8} {'runs/s':>8}")
    print(f"{f'local, {args.threads} threads':<36} {result['local_median_s']:>8.2f} "
          f"{result['local_runs_per_s']:>8.1f}")
    print(f"{f'LocalCluster, {args.workers} workers x 1 thread':<36} {result['cluster_median_s']:>8.2f} "
          f"{result['cluster_runs_per_s']:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
