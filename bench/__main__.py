"""``python -m bench [--quick]``: run every benchmark, print one JSON object.

Each module in ``BENCHMARKS`` has ``run(quick: bool) -> dict`` returning its keys (named by
the issues). ``--quick`` runs the same benchmarks on less data, with the same keys.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time

BENCHMARKS = ("bench.simulation", "bench.estimators", "bench.recording", "bench.live",
              "bench.ground_estimate", "bench.rerun", "bench.replay", "bench.web", "bench.hil",
              "bench.batch", "bench.hostile", "bench.cli")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="less data, same keys")
    parser.add_argument("--only", action="append", metavar="MODULE",
                        help="run only these benchmark modules (e.g. bench.simulation)")
    args = parser.parse_args(argv)
    # the machine's load beside the figures: a ratio is measured in one run, and a busy
    # machine shows in both its terms, but not equally
    results: dict[str, object] = {"quick": args.quick,
                                  "load_average_1min_start": round(os.getloadavg()[0], 2)}
    started = time.perf_counter()
    for name in args.only or BENCHMARKS:
        module = importlib.import_module(name)
        t0 = time.perf_counter()
        results.update(module.run(args.quick))
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    results["bench_elapsed_s"] = round(time.perf_counter() - started, 1)
    results["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    json.dump(results, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
