"""Replay a bundled sample recording on PyBullet and on MuJoCo, then compare them.

    python examples/replay_both_engines.py [OUT_DIR]

Both engines load the same generated URDF. The replays are written as
machine logs (simulated-<engine>.csv); ``grabtwin.compare`` then pairs the
oscillation components of the two engines and writes compare.json and
spectra.png, as ``grabtwin compare`` does. OUT_DIR defaults to a temporary
directory, removed at the end.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

import grabtwin
from grabtwin.calibrate.main_job import sample_files


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    datasheet_path, log_path = sample_files("sample-01-slew90-L05")
    ds = grabtwin.load_datasheet(datasheet_path)
    log = grabtwin.read_log(log_path)

    replays = {}
    for engine in ("pybullet", "mujoco"):
        result = grabtwin.replay(ds, log, grabtwin.ReplayOptions(backend=engine))
        grabtwin.write_log(out / f"simulated-{engine}.csv", result.columns)
        replays[engine] = result
        print(f"{engine}: {result.simulated_time_s:.0f} s simulated in {result.wall_time_s:.2f} s "
              f"({result.segments} rope segment(s), dt {result.timestep_s * 1e3:g} ms)")
    grab = {e: np.stack([r.columns[c] for c in ("grab_x", "grab_y", "grab_z")]) for e, r in replays.items()}
    print(f"largest distance between the engines' grab positions: "
          f"{np.abs(grab['pybullet'] - grab['mujoco']).max() * 1e3:.3g} mm")

    comparison = grabtwin.compare(ds, log, out, tolerance=0.01)
    print(comparison.table())
    verdict = "passed" if comparison.passed else "FAILED"
    print(f"compare {verdict}: largest frequency deviation {comparison.max_frequency_deviation:.2e}; "
          f"wrote {comparison.json_path.name} and {comparison.plot_path.name} to {out}")
    if not comparison.passed:
        sys.exit(1)


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory(prefix="grabtwin-example-") as tmp:
            main(Path(tmp))
