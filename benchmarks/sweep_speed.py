"""Sweep throughput: a 16-point sweep (8 reduced volumes x prolate/oblate, 642 vertices) on 1
and 2 local processes and on a 2-worker Dask LocalCluster, plus the per-task overhead of each
path (trivial tasks).  python benchmarks/sweep_speed.py [--resolution 3]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from helfrich import sweep as S

V = [0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6]


def noop(x):
    return x


def timed_sweep(**kw):
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        S.sweep(d, V, shapes=("prolate", "oblate"), continuation=False, **kw)
        return time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--resolution", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    import distributed
    from concurrent.futures import ProcessPoolExecutor

    rows = {}
    rows["processes_1"] = timed_sweep(resolution=args.resolution, workers=1)
    rows["processes_2"] = timed_sweep(resolution=args.resolution, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        rows["dask_2"] = timed_sweep(resolution=args.resolution, scheduler=client)
        n = 200
        t = time.perf_counter()
        client.gather([client.submit(noop, i, pure=False) for i in range(n)])
        rows["dask_overhead_ms_per_task"] = 1e3 * (time.perf_counter() - t) / n
    with ProcessPoolExecutor(2) as pool:
        list(pool.map(noop, range(10)))  # start the workers
        t = time.perf_counter()
        list(f.result() for f in [pool.submit(noop, i) for i in range(200)])
        rows["processes_overhead_ms_per_task"] = 1e3 * (time.perf_counter() - t) / 200
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "sweep_speed.json").write_text(json.dumps(rows, indent=1))
    print("| run | 16-point sweep s | speed-up vs 1 process |")
    print("|---|---|---|")
    for k in ("processes_1", "processes_2", "dask_2"):
        print(f"| {k.replace('_', ' ')} | {rows[k]:.1f} | {rows['processes_1'] / rows[k]:.2f} |")
    print(f"\nper-task overhead (trivial task): local processes {rows['processes_overhead_ms_per_task']:.2f} ms, "
          f"Dask LocalCluster {rows['dask_overhead_ms_per_task']:.2f} ms")


if __name__ == "__main__":
    main()
