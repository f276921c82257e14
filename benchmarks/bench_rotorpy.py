"""tubefly's ``track`` flight against RotorPy's SE(3) circle, in the same run.

Prints the simulated seconds per wall second of each and their ratio (medians of
alternating runs; :mod:`tubefly.bench.rotorpy_circle` says what is flown). Needs the
``rotorpy`` extra:

    .venv/bin/python benchmarks/bench_rotorpy.py [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys

from tubefly.bench.rotorpy_circle import bench_rotorpy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each (medians)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if importlib.util.find_spec("rotorpy") is None:
        sys.exit("RotorPy is not installed: pip install 'tubefly[rotorpy]'")
    out = bench_rotorpy(args.repeats)
    if args.json:
        print(json.dumps(out))
        return
    rows = (
        ("RotorPy SE3Control, circle, 100 Hz", out["rotorpy_se3_circle_rtf"], "sim-s per wall-s"),
        ("tubefly track (CASC, 1 kHz physics)", out["flight_track_rtf"], "sim-s per wall-s"),
        ("ratio tubefly / RotorPy", out["track_over_rotorpy"], ""),
    )
    for label, value, unit in rows:
        print(f"{label:37s} {value:8.2f} {unit}")


if __name__ == "__main__":
    main()
