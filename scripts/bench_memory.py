"""Peak memory of a run against its length: a short and a long ``fb+ff-linear`` run side by side.

Each run is a fresh Python process (``avis simulate``'s code path: :func:`avis_mb.app.scenarios.simulate`
into a temporary folder, deleted afterwards) that reports its peak resident set size
(``resource.getrusage``, ``ru_maxrss``), wall time and the log's size.  Two ways are run:

- ``stream`` (the package): the floor as :class:`avis_mb.sim.disturbances.FloorStream`, the summary
  read from the log block by block (:func:`avis_mb.app.scenarios.summarize`);
- ``record`` (the earlier way, for comparison): the floor synthesised over the whole run
  (:func:`avis_mb.sim.disturbances.floor_motion`) and the whole log read back before the summary.

Goal: the long run's peak within 1.2 times the short run's.

    python scripts/bench_memory.py [--short 10] [--long 300] [--plant ideal] [--way stream record]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from avis_mb.app import scenarios
from avis_mb.app.scenarios import SimulationConfig, simulate

duration, plant, way, out = float(sys.argv[1]), sys.argv[2], sys.argv[3], Path(sys.argv[4])
if way == "record":  # the floor over the whole run and the whole log in memory, as before the stream
    from avis_mb.io.runlog import read_log
    from avis_mb.sim.disturbances import floor_motion

    scenarios.FloorStream = lambda spectrum, fs, seed: floor_motion(spectrum, int(round(duration * fs)), fs, seed)
    summarize = scenarios.summarize

    def whole_log_summary(path, *args, **kwargs):
        log = read_log(path)
        result = summarize(path, *args, **kwargs)
        del log
        return result

    scenarios.summarize = whole_log_summary
t0 = time.perf_counter()
simulate(SimulationConfig(scenario="fb+ff-linear", duration=duration, plant=plant), out, progress=False)
wall = time.perf_counter() - t0
print(json.dumps({"peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "wall_s": wall,
                  "log_mb": (out / "run.h5").stat().st_size / 1e6}))
"""


def measure(duration: float, plant: str, way: str) -> dict:
    """One run in a fresh process; its peak RSS [MB], wall time [s] and log size [MB]."""
    with tempfile.TemporaryDirectory(prefix="avis-bench-memory-") as tmp:
        res = subprocess.run([sys.executable, "-c", CHILD, str(duration), plant, way, str(Path(tmp) / "run")],
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise SystemExit(f"bench_memory: the {duration:g} s {way} run failed:\n{res.stderr[-2000:]}")
        return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    """Run the pairs and print the table; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", type=float, default=10.0, help="simulated seconds of the short run (default 10)")
    ap.add_argument("--long", type=float, default=300.0, help="simulated seconds of the long run (default 300)")
    ap.add_argument("--plant", default="ideal", choices=("ideal", "experiment"),
                    help="the simulated plant (default ideal)")
    ap.add_argument("--way", nargs="+", default=["stream", "record"], choices=("stream", "record"),
                    help="the ways to run: stream (the package's) and/or record (the earlier one) (default both)")
    args = ap.parse_args(argv)
    if not 0 < args.short < args.long:
        ap.error(f"need 0 < --short < --long, got {args.short:g} and {args.long:g}")
    print(f"fb+ff-linear on the {args.plant} plant, one process per run\n")
    print("| way | duration [s] | peak RSS [MB] | wall [s] | log [MB] | log per simulated s [MB] |")
    print("| --- | --- | --- | --- | --- | --- |")
    ratios = {}
    for way in args.way:
        peaks = []
        for duration in (args.short, args.long):
            m = measure(duration, args.plant, way)
            peaks.append(m["peak_rss_mb"])
            print(f"| {way} | {duration:g} | {m['peak_rss_mb']:.0f} | {m['wall_s']:.1f} | {m['log_mb']:.0f} | "
                  f"{m['log_mb'] / duration:.2f} |", flush=True)
        ratios[way] = peaks[1] / peaks[0]
    print()
    for way, ratio in ratios.items():
        print(f"{way}: peak RSS of {args.long:g} s / {args.short:g} s = {ratio:.3f} (goal < 1.2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
