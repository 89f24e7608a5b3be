#!/usr/bin/env python3
"""The cost of one ``Controller.step`` and one ``Controller.step_arrays``
call from Python, beside the Rust step alone (``apm bench-step``).

Each call is timed on its own with ``time.perf_counter_ns`` (the median
cost of an empty timing pair is subtracted), after 2,000 warm-up calls, on
1,024 varied frames around hover cycled through; the Rust figures are
``apm bench-step --json``'s for the same controller (its own 1,024 varied
frames, the same kind). A benchmark, not a test: the numbers depend on the
machine and its load.

    python/.venv/bin/python python/benches/bench_step.py [--calls N]
        [--controllers a,b | --all] [--apm target/release/apm] [--json]

Run it from anywhere but python/ (python/apm would shadow the installed
package).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import apm

ROOT = Path(__file__).resolve().parents[2]


def frames(n: int = 1024, seed: int = 0x5EED) -> list[dict]:
    rng = random.Random(seed)
    s = lambda a: rng.uniform(-a, a)  # noqa: E731
    out = []
    for _ in range(n):
        roll, pitch, yaw = s(0.15), s(0.15), s(0.5)
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
             cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
        out.append({
            "dt": 0.01,
            "state": {"p": [s(0.3), s(0.3), 1.0 + s(0.3)], "v": [s(0.5), s(0.5), s(0.3)], "q": q,
                      "omega": [s(0.5), s(0.5), s(0.5)]},
            "accel_body": [s(1.5), s(1.5), 9.81 + s(1.5)],
            "reference": {"p": [0.0, 0.0, 1.0], "v": [0.0, 0.0, 0.0], "a": [0.0, 0.0, 0.0], "yaw": 0.0},
            "ee_desired": {"z_e": 0.175 + s(0.03), "theta_e": s(0.5), "psi_e": s(0.5)},
        })
    return out


def as_arrays(f: dict) -> tuple:
    st, r, e = f["state"], f["reference"], f["ee_desired"]
    a = lambda x: np.array(x, dtype=np.float64)  # noqa: E731
    return (a(st["p"]), a(st["v"]), a(st["q"]), a(st["omega"]), a(f["accel_body"]),
            a(r["p"]), a(r["v"]), a(r["a"]), r["yaw"], a([e["z_e"], e["theta_e"], e["psi_e"]]))


def timer_overhead_ns() -> float:
    clock = time.perf_counter_ns
    pairs = []
    for _ in range(20_000):
        t = clock()
        pairs.append(clock() - t)
    pairs.sort()
    return float(pairs[len(pairs) // 2])


def stats(ns: list[float]) -> dict:
    ns = sorted(ns)
    pick = lambda p: ns[min(len(ns) - 1, round((len(ns) - 1) * p))]  # noqa: E731
    return {"median_ns": pick(0.5), "p99_ns": pick(0.99), "max_ns": ns[-1]}


def bench(name: str, calls: int, overhead: float) -> dict:
    fs = frames()
    arrays = [as_arrays(f) for f in fs]
    clock = time.perf_counter_ns
    rows = {}
    for kind in ("step", "step_arrays"):
        c = apm.Controller(name)
        call = c.step if kind == "step" else None
        times = [0.0] * calls
        for i in range(2000):
            if call:
                call(fs[i % len(fs)])
            else:
                c.step_arrays(*arrays[i % len(fs)])
        for i in range(calls):
            k = i % len(fs)
            if call:
                f = fs[k]
                t = clock()
                call(f)
                times[i] = max(0.0, clock() - t - overhead)
            else:
                p, v, q, w, acc, rp, rv, ra, yaw, ee = arrays[k]
                t = clock()
                c.step_arrays(p, v, q, w, acc, rp, rv, ra, yaw, ee)
                times[i] = max(0.0, clock() - t - overhead)
        rows[kind] = stats(times)
    return rows


def rust_step(apm_bin: str, names: list[str], calls: int) -> dict:
    out = subprocess.run([apm_bin, "bench-step", "--json", "--steps", str(calls), "--controllers",
                          ",".join(names)], capture_output=True, text=True, check=True).stdout
    return {r["controller"]: r for r in json.loads(out)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--controllers", default="paper-compliant")
    ap.add_argument("--all", action="store_true", help="every registered controller")
    ap.add_argument("--apm", default=str(ROOT / "target" / "release" / "apm"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    names = sorted(apm.controllers()) if args.all else args.controllers.split(",")
    overhead = timer_overhead_ns()
    rust = rust_step(args.apm, names, args.calls)
    result = []
    for name in names:
        print(f"bench_step: {name}", file=sys.stderr)
        rows = bench(name, args.calls, overhead)
        r = rust.get(name, {})
        result.append({"controller": name, **{f"{k}_{m}": v for k, s in rows.items() for m, v in s.items()},
                       "rust_median_ns": r.get("median_ns"), "rust_p99_ns": r.get("p99_ns")})
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{args.calls} calls each; timer overhead {overhead:.0f} ns subtracted; ns per call")
    head = ["controller", "step med", "p99", "max", "arrays med", "p99", "max", "rust med", "p99"]
    print(("{:<20}" + " {:>10}" * 8).format(*head))
    for r in result:
        print(("{:<20}" + " {:>10.0f}" * 8).format(
            r["controller"], r["step_median_ns"], r["step_p99_ns"], r["step_max_ns"],
            r["step_arrays_median_ns"], r["step_arrays_p99_ns"], r["step_arrays_max_ns"],
            r["rust_median_ns"] or math.nan, r["rust_p99_ns"] or math.nan))
    return 0


if __name__ == "__main__":
    sys.exit(main())
