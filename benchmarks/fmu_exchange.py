"""Cost of one mechanics-FMU exchange (FmuCoupling.advance: inputs in, doStep,
outputs out) as the twin pays it, per drive FMU, through the compiled
single-call exchange (grabtwin/fmu_bridge/exchange.c) and through the plain
ctypes calls used where no compiler is found.

The inputs are those a full-hydraulics replay of the log gave each FMU, so
the FMUs do the work they do in the twin (valve moving, pressures
oscillating). Both paths run interleaved, median of --repeats, one core.

    python benchmarks/fmu_exchange.py [--repeats 7] [--log NAME] [--backend mujoco]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time
from pathlib import Path
from unittest import mock

import grabtwin.fmu_bridge.coupling as coupling_module
from grabtwin.fmu_bridge import FmuCoupling
from grabtwin.io.datasheet import load_datasheet
from grabtwin.io.machine_log import read_log
from grabtwin.twin import replay as replay_module

SAMPLES = Path(__file__).resolve().parents[1] / "grabtwin" / "data" / "sample"


def record_inputs(ds, log, backend: str):
    """Per FMU (model identifier): the coupling's opening arguments and every advance() call."""
    opened, calls = {}, {}
    original_init, original_advance = FmuCoupling.__init__, FmuCoupling.advance

    def init(self, mapping, **kwargs):
        original_init(self, mapping, **kwargs)
        opened[self.bound.model_identifier] = (mapping, kwargs)

    def advance(self, t, dt, **signals):
        calls.setdefault(self.bound.model_identifier, []).append((t, dt, signals))
        return original_advance(self, t, dt, **signals)

    with mock.patch.object(FmuCoupling, "__init__", init), mock.patch.object(FmuCoupling, "advance", advance):
        replay_module.replay(ds, log, replay_module.ReplayOptions(backend=backend, hydraulics="full"))
    return opened, calls


def time_exchanges(mapping, kwargs, calls, compiled: bool) -> float:
    """Microseconds per advance() over the recorded calls."""
    patch = contextlib.nullcontext() if compiled else mock.patch.object(coupling_module, "fmi2_exchange", lambda: None)
    with patch, FmuCoupling(mapping, **kwargs) as c:
        if compiled != (c._fast is not None):
            raise SystemExit("the compiled exchange could not be built here (no gcc?)")
        advance = c.advance
        start = time.perf_counter()
        for t, dt, signals in calls:
            advance(t, dt, **signals)
        return (time.perf_counter() - start) / len(calls) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--log", default="sample-01-slew90-L05")
    ap.add_argument("--backend", default="mujoco", choices=["pybullet", "mujoco"])
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    ds = load_datasheet(SAMPLES / f"{args.log}.toml")
    log = read_log(SAMPLES / f"{args.log}.csv")
    opened, calls = record_inputs(ds, log, args.backend)
    results = {(name, path): [] for name in opened for path in ("compiled", "ctypes")}
    for _ in range(args.repeats):
        for (name, path), values in results.items():
            mapping, kwargs = opened[name]
            values.append(time_exchanges(mapping, kwargs, calls[name], path == "compiled"))
    steps = len(next(iter(calls.values())))
    print(f"log {args.log}, inputs of a full replay on {args.backend} ({steps} exchanges per FMU), "
          f"one core, median of {args.repeats}")
    print("| FMU | exchange | us per exchange | min | max |")
    print("|---|---|---|---|---|")
    for (name, path), values in results.items():
        print(f"| {name} | {path} | {statistics.median(values):.2f} | {min(values):.2f} | {max(values):.2f} |")


if __name__ == "__main__":
    main()
