"""``grabtwin estimate``: the command over grabtwin.assist.estimate."""

from __future__ import annotations

import json
import os
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser(
        "estimate", help="the grab's swing read from the pressures and joints (the soft sensor)",
        description="Estimate the grab's swing (swing_tangential, swing_radial [m], as spec/live-stream.md "
                    "defines them) from the log's pressures, joint angles and rates and levers only, causally, "
                    "sample by sample as it runs live; never from grab_x/y/z. Writes OUT (machine-log format: "
                    "the log's time and joints, est_swing_tangential, est_swing_radial, est_freq_*, "
                    "est_amplitude_*) and, where the log has grab_x/y, OUT's .json beside it: the error per "
                    "phase of the log (RMS, phase, amplitude ratio) against the recorded swing.")
    p.add_argument("datasheet", help="machine datasheet (TOML; a calibrated one: its frequencies carry the estimate)")
    p.add_argument("log", help="machine log (CSV or Parquet)")
    p.add_argument("--out", type=Path, required=True, metavar="OUT.csv",
                   help="the estimate (CSV, or Parquet by the .parquet suffix)")
    p.add_argument("--modes", type=Path, default=None, metavar="DIR",
                   help="a frequency map written by grabtwin modes (default: built from the datasheet)")
    p.add_argument("--commission", type=Path, action="append", default=[], metavar="LOG",
                   help="a commissioning log of this machine (repeatable; not the log estimated): per plane the "
                        "length its free swing adds to the twin's pendulum corrects the swing frequency at every "
                        "cable length (grabtwin.assist.sensor_commissioning; read on its grab sensors where it "
                        "has them, else on its pressures)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when the error exceeds the tolerances (needs grab_x/y in the log)")
    p.set_defaults(func=cmd_estimate)


def cmd_estimate(args) -> int:
    from grabtwin.assist.estimate import estimate_log, swing_errors
    from grabtwin.assist.sensor_commissioning import commission_sensor
    from grabtwin.cli_args import EXIT_FAILED, EXIT_OK, BadInput
    from grabtwin.io.datasheet import load_datasheet
    from grabtwin.io.machine_log import read_log, write_log
    from grabtwin.twin.swing_modes import SwingFrequencyMap

    if args.out.suffix.lower() not in (".csv", ".parquet"):
        raise BadInput(f"--out {args.out}: the estimate is a machine log, .csv or .parquet")
    ds = load_datasheet(args.datasheet)
    log = read_log(args.log)
    has_truth = log.has("grab_x") and log.has("grab_y")
    if args.check and not has_truth:
        raise BadInput(f"{args.log}: --check needs the grab's sensors (columns grab_x, grab_y)")
    frequency_map = None if args.modes is None else SwingFrequencyMap.load(args.modes)
    commissioning = None
    if args.commission:
        try:
            commissioning = commission_sensor(ds, [read_log(path) for path in args.commission], frequency_map)
        except ValueError as exc:
            raise BadInput(str(exc)) from None
        print(f"commissioned on {len(args.commission)} log(s): {commissioning.summary()}")
    estimate = estimate_log(ds, log, frequency_map=frequency_map, commissioning=commissioning)
    columns = {"time": estimate["time"]}
    for name in ("slew_angle", "luff_angle", "cable_length"):
        columns[name] = log[name]
    columns.update({k: v for k, v in estimate.items() if k != "time"})
    write_log(args.out, columns, comments=(f"swing estimated by grabtwin from {args.log} (no grab sensor read)",
                                           f"datasheet: {args.datasheet}"))
    print(f"wrote {args.out}: {len(columns['time'])} samples")
    if not has_truth:
        return EXIT_OK
    errors = swing_errors(ds, log, estimate)
    report = args.out.with_suffix(".json")
    tmp = report.with_name(report.name + ".tmp")
    tmp.write_text(json.dumps({"log": str(args.log), "datasheet": str(args.datasheet),
                               "commissioning": None if commissioning is None else commissioning.as_dict(), **errors},
                              indent=2))
    os.replace(tmp, report)
    print(f"{'plane':<11} {'phase':<11} {'rms err':>8} {'phase':>8} {'amp':>6}")
    for plane, phases in errors["phases"].items():
        for phase, e in phases.items():
            print(f"{plane:<11} {phase:<11} {100 * e['rms_fraction']:7.1f}% {e['phase_deg']:+7.1f}° "
                  f"{e['amplitude_ratio']:6.3f}")
    failed = [f"{k}.{m} {c['value']:.3g} > {c['limit']:g}" for k, checks in errors["tolerances"].items()
              for m, c in checks.items() if not c["ok"]]
    print(f"wrote {report}; " + ("within the tolerances" if not failed else "beyond: " + ", ".join(failed)))
    return EXIT_FAILED if args.check and failed else EXIT_OK
