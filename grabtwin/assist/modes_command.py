"""``grabtwin modes``: the command over grabtwin.assist.mode_survey.survey."""

from __future__ import annotations

import math
from pathlib import Path


def register(sub) -> None:
    from grabtwin.assist.mode_survey import (
        BACKEND_CHOICES,
        DEFAULT_CABLE_POINTS,
        DEFAULT_LUFF_POINTS,
        HYDRAULICS_CHOICES,
    )

    p = sub.add_parser(
        "modes", help="swing frequency map: the swing modes over cable length x luff",
        description="The twin's swing modes over the operating range, measured on its own free swing: for "
                    "each grid point and mode (tangential_1, radial_1, tangential_2, radial_2) the frequency, "
                    "the damping ratio and the pressure amplitude per metre of grab swing (Δp_slew, "
                    "p_luff_piston), checked against the linear model. Writes DIR/modes.csv and "
                    "modes.parquet (SI: m, rad, Hz, Pa/m), modes.json (deviations, interpolation error), "
                    "frequency.png and pressure_gain.png. Load a map with "
                    "grabtwin.SwingFrequencyMap.load(DIR).")
    p.add_argument("datasheet", help="machine datasheet (TOML)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--cable-length", default=None, metavar="MIN:MAX:N",
                   help="paid-out cable lengths in metres, N log-spaced points (default: the datasheet's "
                        f"[cable] length_min_m:length_max_m:{DEFAULT_CABLE_POINTS})")
    p.add_argument("--luff", default=None, metavar="MIN:MAX:N",
                   help="luff angles in DEGREES (as the datasheet's [boom] luff_min_deg/luff_max_deg), N evenly "
                        f"spaced points; the files hold them in radians (default: the datasheet's "
                        f"luff_min_deg:luff_max_deg:{DEFAULT_LUFF_POINTS})")
    p.add_argument("--backend", choices=BACKEND_CHOICES, default="pybullet",
                   help="engine whose free swing is measured; both: side by side (default pybullet)")
    p.add_argument("--hydraulics", choices=HYDRAULICS_CHOICES, default="none",
                   help="drives: ideal, or both as FMUs (full; slower) (default none)")
    p.set_defaults(func=cmd_modes)


def cmd_modes(args) -> int:
    from grabtwin.assist.mode_survey import check_grid, default_axes, parse_axis, summary_table, survey
    from grabtwin.cli_args import BadInput
    from grabtwin.io.datasheet import load_datasheet

    ds = load_datasheet(args.datasheet)
    cable, luff = default_axes(ds)
    try:
        if args.cable_length is not None:
            cable = parse_axis(args.cable_length, option="--cable-length", unit="m")
        if args.luff is not None:
            luff = parse_axis(args.luff, option="--luff", unit="deg", scale=math.pi / 180.0)
        check_grid(ds, cable, luff, cable_option="--cable-length", luff_option="--luff")
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    backends = ("pybullet", "mujoco") if args.backend == "both" else (args.backend,)
    result = survey(ds, args.out, cable=cable, luff=luff, backends=backends, hydraulics=args.hydraulics)
    print(summary_table(result))
    print(f"{len(result.files)} files in {args.out} ({result.wall_s:.1f} s)")
    return 0
