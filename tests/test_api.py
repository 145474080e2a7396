"""The Python API (``import grabtwin``): what it exposes, that importing it
stays cheap, and calibrate / compare / validate called without argv.

The calibration here is as tiny as in tests/test_calibrate_cli.py (one
factor, 3 design points, 2 refinement evaluations, in this process).
"""

from __future__ import annotations

import ast
import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SAMPLE_DIR

import grabtwin

DS = SAMPLE_DIR / "sample-01-slew90-L05.toml"
LOG = SAMPLE_DIR / "sample-01-slew90-L05.csv"
ONE_FACTOR = """
[factors."grab.com_below_attachment_m"]
low = 0.8
high = 1.6
relative = true
"""
PACKAGE = Path(grabtwin.__file__).parent

# The documented objects, by the module that defines them.
DOCUMENTED = {
    "load_datasheet": "grabtwin.io.datasheet", "read_log": "grabtwin.io.machine_log",
    "write_log": "grabtwin.io.machine_log", "mechanical_model": "grabtwin.model.parameters",
    "write_urdf": "grabtwin.model.urdf", "ModelOptions": "grabtwin.model.parameters",
    "Twin": "grabtwin.twin.machine", "replay": "grabtwin.twin.replay", "ReplayOptions": "grabtwin.twin.replay",
    "ReplayResult": "grabtwin.twin.replay", "SteppingCore": "grabtwin.twin.core",
    "compare": "grabtwin.validation.api", "validate": "grabtwin.validation.api",
    "run_live": "grabtwin.live.runtime", "LiveOptions": "grabtwin.live.runtime",
    "stream_log": "grabtwin.live.stream", "SwingFrequencyMap": "grabtwin.twin.swing_modes",
    "linear_swing_modes": "grabtwin.twin.swing_modes", "ModeValues": "grabtwin.twin.swing_modes",
    "SwingEstimator": "grabtwin.assist.estimator", "EstimatorSettings": "grabtwin.assist.estimator",
    "estimate_log": "grabtwin.assist.estimate", "swing_errors": "grabtwin.assist.estimate",
    "commission_sensor": "grabtwin.assist.sensor_commissioning",
    "SensorCommissioning": "grabtwin.assist.sensor_commissioning",
}


def _python(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return proc.stdout.strip()


def test_importing_grabtwin_loads_no_engine_and_no_subsystem():
    loaded = json.loads(_python(
        "import json, sys, grabtwin; print(json.dumps(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('grabtwin', 'pybullet', 'mujoco', 'numpy', 'scipy', 'jax'))))"))
    assert loaded == ["grabtwin", "grabtwin.calibrate"]  # the package's __init__ is a docstring


def test_every_exported_name_resolves_without_loading_an_engine():
    out = _python(
        "import sys, grabtwin\n"
        "for name in grabtwin.__all__: getattr(grabtwin, name)\n"
        "print(sorted(m for m in ('pybullet', 'mujoco', 'grabtwin.cli') if m in sys.modules))")
    assert out == "[]"


def test_all_names_the_documented_objects():
    assert set(DOCUMENTED) | {"calibrate"} <= set(grabtwin.__all__)
    assert grabtwin.__all__ == sorted(grabtwin.__all__)
    for name, module in DOCUMENTED.items():
        obj = getattr(grabtwin, name)
        assert obj is getattr(sys.modules[module], name), name
    assert "load_datasheet" in dir(grabtwin)
    with pytest.raises(AttributeError, match="no_such_thing"):
        grabtwin.no_such_thing  # noqa: B018


def test_type_checkers_see_every_exported_name():
    """The TYPE_CHECKING imports of grabtwin/__init__.py (what IDEs and type
    checkers read) name exactly the lazily exported objects."""
    tree = ast.parse((PACKAGE / "__init__.py").read_text(encoding="utf-8"))
    (block,) = [n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING"]
    seen = {}
    for node in block.body:
        for alias in node.names:
            seen[alias.asname or alias.name] = node.module
    assert seen == grabtwin._EXPORTS
    assert set(grabtwin.__all__) == set(seen) | {"calibrate"}


def test_calibrate_is_the_package_and_callable():
    import grabtwin.calibrate.api as api
    from grabtwin.calibrate import objective

    assert grabtwin.calibrate is sys.modules["grabtwin.calibrate"]
    assert grabtwin.calibrate.objective is objective
    assert callable(grabtwin.calibrate)
    assert inspect.signature(grabtwin.calibrate) == inspect.signature(api.calibrate)
    assert "out" in inspect.signature(grabtwin.calibrate).parameters


def test_no_command_module_imports_grabtwin_cli():
    """The import circle is gone: the subsystems' command modules take
    their helpers from grabtwin.cli_args."""
    commands = ["calibrate/command.py", "validation/commands.py", "live/command.py", "live/stream.py",
                "cli_args.py", "calibrate/api.py", "validation/api.py"]
    for rel in commands:
        tree = ast.parse((PACKAGE / rel).read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n == "grabtwin.cli" or n.startswith("grabtwin.cli.") for n in names), rel
    # ... and registering and running their parsers does not load it either.
    out = _python(
        "import argparse, sys\n"
        "from grabtwin.calibrate import command as c\n"
        "from grabtwin.validation import commands as v\n"
        "from grabtwin.live import command as l, stream as s\n"
        "p = argparse.ArgumentParser(); sub = p.add_subparsers()\n"
        "for m in (c, v, l, s): m.register(sub)\n"
        "p.parse_args(['calibrate', 'a.toml', 'b.csv', '--out', 'x'])\n"
        "print('grabtwin.cli' in sys.modules)")
    assert out == "False"


# --- calibrate ----------------------------------------------------------------------
def test_calibrate_without_argv_returns_a_typed_result(tmp_path):
    factors = tmp_path / "factors.toml"
    factors.write_text(ONE_FACTOR)
    plans, evaluations = [], []
    result = grabtwin.calibrate(DS, [LOG], tmp_path / "cal", factors=factors, runs=3, refine=2, workers=1,
                                on_start=plans.append, progress=evaluations.append)
    assert isinstance(result, grabtwin.CalibrationResult)
    assert result.out_dir == tmp_path / "cal"
    assert result.datasheet_path == tmp_path / "cal" / "calibrated.toml"
    assert result.result == json.loads(result.result_path.read_text())
    assert result.fid == result.result["fid"] and result.fid_initial == result.result["fid_initial"]
    assert result.fid >= result.fid_initial > 0.8
    assert set(result.parameters) == set(result.initial_parameters) == {"grab.com_below_attachment_m"}
    assert result.parameters == result.result["parameters"]["calibrated"]
    assert result.datasheet == grabtwin.load_datasheet(result.datasheet_path)
    assert result.datasheet.grab.com_below_attachment_m == pytest.approx(
        result.parameters["grab.com_below_attachment_m"])
    assert result.store_path.is_file()
    (plan,) = plans
    assert plan.design_runs == 3 and plan.refine_budget == 2 and plan.executor == "1 worker"
    assert plan.logs == ("sample-01-slew90-L05.csv",) and plan.resumed_runs == 0
    assert len(evaluations) == result.result["runs"] == result.result["timing"]["runs_executed_now"]
    assert "calibrated FID" in result.summary()

    # A Datasheet object works as well as its path, and the same inputs resume.
    again = grabtwin.calibrate(grabtwin.load_datasheet(DS), LOG, tmp_path / "cal", factors=factors, runs=3,
                               refine=2, workers=1)
    assert again.result["timing"]["runs_executed_now"] == 0
    assert again.parameters == result.parameters


@pytest.mark.parametrize("kwargs, message", [
    ({"runs": 0}, "runs must be >= 1 (got 0)"),
    ({"refine": -1}, "refine must be >= 0 (got -1)"),
    ({"levels": 2}, "levels applies to design factorial only"),
    ({"design": "factorial", "runs": 5}, "(use levels)"),
    ({"design": "sobol"}, "design must be one of lhs, factorial"),
    ({"backend": "ode"}, "backend must be one of pybullet, mujoco (got 'ode')"),
    ({"slew_mapping": "supplier.toml"},
     "slew_mapping supplier.toml: hydraulics none does not simulate the slew drive as an FMU"),
    ({"hydraulics": "slew", "luff_mapping": "supplier.toml"},
     "luff_mapping supplier.toml: hydraulics slew does not simulate the luff drive as an FMU"),
])
def test_calibrate_refuses_bad_arguments_by_their_keyword(kwargs, message, tmp_path):
    with pytest.raises(grabtwin.CalibrateInputError) as info:
        grabtwin.calibrate(DS, [LOG], tmp_path / "cal", **kwargs)
    assert message in str(info.value)
    assert "--" not in str(info.value)  # the keywords, not the command's options
    assert not (tmp_path / "cal").exists()


def test_calibrate_refuses_a_store_of_other_inputs_until_fresh(tmp_path):
    factors = tmp_path / "factors.toml"
    factors.write_text(ONE_FACTOR)
    args = dict(factors=factors, runs=2, refine=0, workers=1)
    grabtwin.calibrate(DS, [LOG], tmp_path / "cal", **args)
    with pytest.raises(grabtwin.CalibrateInputError, match="Call again with fresh=True"):
        grabtwin.calibrate(DS, [LOG], tmp_path / "cal", seed=1, **args)
    fresh = grabtwin.calibrate(DS, [LOG], tmp_path / "cal", seed=1, fresh=True, **args)
    assert fresh.result["runs"] == fresh.result["timing"]["runs_executed_now"] == 3


# --- compare and validate -------------------------------------------------------------
def test_compare_without_argv(tmp_path):
    result = grabtwin.compare(DS, LOG, tmp_path / "cmp")
    assert isinstance(result, grabtwin.CompareResult)
    assert result.passed and result.failures == []
    assert result.max_frequency_deviation < 1e-3
    assert set(result.replays) == {"pybullet", "mujoco"}
    assert result.json_path == tmp_path / "cmp" / "compare.json" and result.plot_path.is_file()
    assert result.data == json.loads(result.json_path.read_text())
    assert result.data["log"] == str(LOG)
    assert "swing mode 1" in result.table()

    # Loaded inputs, no output directory: nothing written.
    quiet = grabtwin.compare(grabtwin.load_datasheet(DS), grabtwin.read_log(LOG))
    assert quiet.json_path is None and quiet.plot_path is None and quiet.out_dir is None
    assert quiet.data["comparison"] == result.data["comparison"]


@pytest.mark.parametrize("kwargs, message", [
    ({"tolerance": 0.0}, "tolerance must be a relative deviation between 0 and 1"),
    ({"tolerance": 1.5}, "tolerance must be a relative deviation between 0 and 1"),
    ({"luff_mapping": "x.toml"}, "luff_mapping x.toml: hydraulics none does not simulate the luff drive"),
])
def test_compare_refuses_bad_arguments(kwargs, message):
    with pytest.raises(ValueError) as info:
        grabtwin.compare(DS, LOG, **kwargs)
    assert message in str(info.value)


def test_validate_without_argv(tmp_path):
    seen = []
    result = grabtwin.validate(tmp_path / "report", cases=["static_luff_pressure"], progress=seen.append)
    assert isinstance(result, grabtwin.ValidationResult)
    assert result.passed and result.failures == [] and result.errors == []
    assert [c.case.name for c in seen] == ["static_luff_pressure"]
    assert result.data == json.loads(result.json_path.read_text())
    assert result.markdown_path.read_text().startswith("# grabtwin validation report")
    assert len(result.rows) == 3 and "static" in result.table()
    with pytest.raises(ValueError, match="unknown validation case 'no_such_case'"):
        grabtwin.validate(cases=["no_such_case"])
