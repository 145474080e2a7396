"""The bridge's contract under hostile input, through the Python API and the
command line (bad input: exit 2 and one line naming file, field and problem;
a failed run: exit 1 and one line; never a traceback).

Each case is one way a supplier's FMU, a mapping file or the machine can be
wrong: units the FMU defines itself, an actuator of the wrong kind, a missing
or undecodable file, an unknown builtin, an FMU that says why it failed, no C
compiler, a relative work directory.
"""

from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import pytest

from conftest import FIXTURES, SUPPLIER_SLEW_SCRIPT, package_fmu
from grabtwin import cli
from grabtwin.fmu_bridge import FmuCoupling, FmuError, FmuMappingError, builtin_mapping_path, load_mapping
from grabtwin.fmu_bridge import fastpath
from grabtwin.fmu_bridge.errors import FmuFileError
from grabtwin.fmus import build
from grabtwin.io.datasheet import flat_values, load_datasheet

SAMPLES = Path(__file__).parents[1] / "grabtwin" / "data" / "sample"
DATASHEET = SAMPLES / "sample-01-slew90-L05.toml"
LOG = SAMPLES / "sample-01-slew90-L05.csv"
DT = 1e-3
START = {"p_slew_a": 5.0e6, "p_slew_b": 4.0e6}



@pytest.fixture(scope="module")
def supplier_slew_fmu(tmp_path_factory) -> Path:
    return package_fmu("pythonfmu", SUPPLIER_SLEW_SCRIPT, tmp_path_factory.mktemp("supplier_slew"))


@pytest.fixture(scope="module")
def failing_fmu(tmp_path_factory) -> Path:
    return package_fmu("pythonfmu", FIXTURES / "failing_drive.py", tmp_path_factory.mktemp("failing"))


@pytest.fixture(scope="module")
def values():
    return flat_values(load_datasheet(DATASHEET))


SUPPLIER_MAPPING = """
[fmu]
path = "{fmu}"

[inputs]
valve = {{ variable = "u_valve", unit = "%" }}
rate = {{ variable = "w_carriage", unit = "{rate_unit}" }}

[outputs]
effort = {{ variable = "T_out", unit = "{effort_unit}" }}

[outputs.pressures]
p_slew_a = {{ variable = "pA", unit = "bar" }}
p_slew_b = {{ variable = "pB", unit = "bar" }}

[parameters]
n_mot = {{ key = "slew_drive.motors" }}
Disp_ccm = {{ key = "slew_drive.motor_displacement_m3", scale = 1e6 }}
i_gear = {{ key = "slew_drive.gear_ratio" }}
eta = {{ key = "slew_drive.mech_efficiency" }}
V_l = {{ key = "slew_drive.line_volume_m3", scale = 1e3 }}
beta_bar = {{ key = "slew_drive.bulk_modulus_pa", unit = "bar" }}
p_sup_bar = {{ key = "slew_drive.supply_pressure_pa", unit = "bar" }}
p_tank_bar = {{ key = "slew_drive.tank_pressure_pa", unit = "bar" }}
Kq_lps = {{ key = "slew_drive.valve_rated_flow_m3_s", scale = 1e3 }}
pA0_bar = {{ twin = "p_slew_a", unit = "bar" }}
pB0_bar = {{ twin = "p_slew_b", unit = "bar" }}
"""


def write_mapping(directory: Path, fmu: Path | None, text: str, name: str = "mapping.toml", **fields) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    if fmu is not None:
        shutil.copy(fmu, directory / fmu.name)
    fields.setdefault("rate_unit", "deg/s")
    fields.setdefault("effort_unit", "kN.m")
    path = directory / name
    path.write_text(text.format(fmu=fmu.name if fmu is not None else "", **fields), encoding="utf-8")
    return path


def declare_units(fmu: Path, dest: Path, units: dict[str, str], definitions: str) -> Path:
    """A copy of an FMI 2.0 FMU whose modelDescription declares `units`
    (variable -> unit) and holds the <UnitDefinitions> `definitions`."""
    def edit(xml: str) -> str:
        for variable, unit in units.items():
            xml, n = re.subn(rf'(name="{variable}"[^>]*>\s*<Real)', rf'\1 unit="{unit}"', xml)
            assert n == 1, variable
        first = min(xml.index(tag) for tag in ("<LogCategories", "<ModelVariables") if tag in xml)
        return xml[:first] + f"<UnitDefinitions>{definitions}</UnitDefinitions>\n\t" + xml[first:]

    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode("utf-8")).encode("utf-8")
            zout.writestr(item, data)
    return dest


def run_cli(tmp_path: Path, capsys, *extra: str) -> tuple[int, str]:
    code = cli.main(["simulate", str(DATASHEET), str(LOG), "--out", str(tmp_path / "out.csv"),
                     "--hydraulics", "slew", *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture(params=["compiled", "ctypes"])
def exchange_path(request, monkeypatch):
    """Both exchange paths (the compiled single call and plain ctypes)."""
    import grabtwin.fmu_bridge.coupling as coupling_module

    if request.param == "ctypes":
        monkeypatch.setattr(coupling_module, "fmi2_exchange", lambda: None)
        monkeypatch.setattr(coupling_module, "fmi3_exchange", lambda: None)
    return request.param


# -- the FMU's own unit definitions ---------------------------------------------

MN_M = '<Unit name="MN.m"><BaseUnit kg="1" m="2" s="-2" factor="1e6"/></Unit>'
BAR_GAUGE = '<Unit name="bar_g"><BaseUnit kg="1" m="-1" s="-2" factor="1e5" offset="101325"/></Unit>'


def test_declared_base_unit_factor_and_offset_are_honoured(supplier_slew_fmu, values, tmp_path, exchange_path):
    """T_out declared in MN.m (factor 1e6) and mapped as N.m is converted by
    the FMU's factor, not taken as N.m (10^6 off); pA declared in bar gauge
    (factor 1e5, offset 101325 Pa) and mapped as bar gets the offset added."""
    plain = load_mapping(write_mapping(tmp_path / "plain", supplier_slew_fmu, SUPPLIER_MAPPING))
    declared_fmu = declare_units(supplier_slew_fmu, tmp_path / "Declared.fmu", {"T_out": "MN.m", "pA": "bar_g"},
                                 MN_M + BAR_GAUGE)
    declared = load_mapping(write_mapping(tmp_path / "declared", declared_fmu, SUPPLIER_MAPPING,
                                          effort_unit="N.m"))
    with FmuCoupling(plain, datasheet_values=values, twin_values=START, step_size_s=DT, work_dir=tmp_path) as a, \
            FmuCoupling(declared, datasheet_values=values, twin_values=START, step_size_s=DT,
                        work_dir=tmp_path) as b:
        assert (b._fast is not None) == (exchange_path == "compiled")
        for k in range(50):
            ea = a.advance(k * DT, DT, rate=0.01, valve=0.2)
            eb = b.advance(k * DT, DT, rate=0.01, valve=0.2)
        # the FMU's raw T_out is the same number: kN.m makes it x1e3, MN.m x1e6
        assert abs(ea) > 1e3 and eb == pytest.approx(ea * 1e3, rel=1e-14)
        pa, pb = a.pressures(), b.pressures()
        assert pb["p_slew_b"] == pa["p_slew_b"]
        assert pb["p_slew_a"] == pytest.approx(pa["p_slew_a"] + 101325.0, rel=1e-14)


def test_declared_offset_converts_parameters_too(supplier_slew_fmu, values, tmp_path, exchange_path):
    """pA0 and pA both in bar gauge: the start pressure goes in as
    (p - 101325) / 1e5 and comes back as it was given."""
    fmu = declare_units(supplier_slew_fmu, tmp_path / "Gauge.fmu", {"pA": "bar_g", "pA0_bar": "bar_g"}, BAR_GAUGE)
    mapping = load_mapping(write_mapping(tmp_path / "m", fmu, SUPPLIER_MAPPING))
    with FmuCoupling(mapping, datasheet_values=values, twin_values=START, step_size_s=DT, work_dir=tmp_path) as c:
        assert c.initial.pressures["p_slew_a"] == pytest.approx(START["p_slew_a"], rel=1e-15)
        assert c.initial.pressures["p_slew_b"] == START["p_slew_b"]


def test_declared_unit_of_other_dimensions_is_refused(supplier_slew_fmu, values, tmp_path):
    mega_newton = '<Unit name="MN"><BaseUnit kg="1" m="1" s="-2" factor="1e6"/></Unit>'
    fmu = declare_units(supplier_slew_fmu, tmp_path / "Force.fmu", {"T_out": "MN"}, mega_newton)
    mapping = load_mapping(write_mapping(tmp_path / "m", fmu, SUPPLIER_MAPPING, effort_unit="N.m"))
    with pytest.raises(FmuMappingError) as info:
        FmuCoupling(mapping, datasheet_values=values, twin_values=START, step_size_s=DT, work_dir=tmp_path)
    message = str(info.value)
    assert "mapping.toml: [outputs] effort.unit: mapping says 'N.m' (torque, kg.m2.s-2)" in message
    assert "declares 'T_out' in 'MN' (force, kg.m.s-2)" in message
    assert "rotational actuator, whose effort is a torque" in message
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


# -- an actuator of the wrong kind ------------------------------------------------

LINEAR_ON_SLEW = """
[fmu]
builtin = "luff_drive"
[inputs]
valve = { variable = "valve_cmd", unit = "1" }
rate = { variable = "stroke_rate", unit = "rad/s" }
[outputs]
effort = { variable = "force", unit = "N.m" }
[outputs.pressures]
p_slew_a = { variable = "p_piston", unit = "Pa" }
p_slew_b = { variable = "p_rod", unit = "Pa" }
"""


def test_linear_fmu_on_the_slew_is_refused_by_its_declared_units(values, tmp_path, capsys):
    """Our luff FMU (a cylinder: m/s in, N out) mapped as the slew drive in
    rotational units: the FMU's declared dimensions give it away."""
    path = tmp_path / "linear_on_slew.toml"
    path.write_text(LINEAR_ON_SLEW, encoding="utf-8")
    with pytest.raises(FmuMappingError, match=r"\[inputs\] rate\.unit: mapping says 'rad/s' \(angular rate, "
                                              r"s-1\.rad\) but the FMU declares 'stroke_rate' in 'm/s' "
                                              r"\(speed, m\.s-1\); the mapping drives a rotational actuator"):
        FmuCoupling(load_mapping(path), datasheet_values=values, step_size_s=DT, work_dir=tmp_path)
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 2
    assert str(path) in one_line(err) and "[inputs] rate.unit" in err


def test_linear_units_on_slew_pressures_are_refused(supplier_slew_fmu, tmp_path, capsys):
    """A mapping whose effort is a force (linear) but whose pressures are the
    slew drive's: refused at reading, whether or not the FMU declares units."""
    path = write_mapping(tmp_path / "m", supplier_slew_fmu, SUPPLIER_MAPPING, rate_unit="mm/s", effort_unit="kN")
    with pytest.raises(FmuMappingError, match=r"\[outputs\] effort: unit 'kN' is a force \(linear actuator\) but the "
                                              r"pressures \(p_slew_a, p_slew_b\) are the slew drive's, a rotational"):
        load_mapping(path)
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 2 and str(path) in one_line(err) and "[outputs] effort" in err


def test_coupling_refuses_a_mapping_of_the_other_joint_kind(values, tmp_path):
    mapping = load_mapping(builtin_mapping_path("slew_drive"))
    with pytest.raises(FmuMappingError, match="rotational actuator, but it is coupled here on a linear one"):
        FmuCoupling(mapping, datasheet_values=values, twin_values=START, step_size_s=DT, joint="linear")


def test_pressures_of_two_drives_are_refused(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(LINEAR_ON_SLEW.replace("p_slew_b", "p_luff_rod"), encoding="utf-8")
    with pytest.raises(FmuMappingError, match=r"\[outputs\.pressures\]: maps pressures of both"):
        load_mapping(path)


# -- files that are not there, or not text, or not ours ----------------------------


def test_missing_fmu_file_is_bad_input(tmp_path, capsys):
    path = write_mapping(tmp_path / "m", None, SUPPLIER_MAPPING.replace('path = "{fmu}"', 'path = "absent.fmu"'))
    mapping = load_mapping(path)
    with pytest.raises(FmuFileError) as info:
        FmuCoupling(mapping, datasheet_values={}, step_size_s=DT)
    assert isinstance(info.value, ValueError) and isinstance(info.value, FmuError)
    assert info.value.fmu_path == tmp_path / "m" / "absent.fmu"
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 2
    line = one_line(err)
    assert "absent.fmu: no such FMU file (named by [fmu] path in " in line and str(path) in line


def test_mapping_file_that_is_not_utf8_is_named(tmp_path, capsys):
    path = tmp_path / "latin1.toml"
    path.write_bytes(builtin_mapping_path("slew_drive").read_bytes().replace(b"# Mapping", b"# Mapp\xe9ng", 1))
    with pytest.raises(FmuMappingError, match=rf"{re.escape(str(path))}: line 1: not UTF-8 text \(byte 0xe9"):
        load_mapping(path)
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 2 and one_line(err).startswith(f"grabtwin simulate: error: {path}: line 1: not UTF-8")


def test_unknown_builtin_is_bad_input(tmp_path, capsys):
    path = tmp_path / "nope.toml"
    path.write_text(builtin_mapping_path("slew_drive").read_text().replace('"slew_drive"', '"nope"'))
    with pytest.raises(FmuMappingError, match=r"nope\.toml: \[fmu\] builtin: no builtin FMU 'nope'; "
                                              r"grabtwin's own are: slew_drive, luff_drive"):
        load_mapping(path)
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 2 and "[fmu] builtin" in one_line(err)


# -- the FMU says why --------------------------------------------------------------


def test_do_step_failure_says_why_on_its_first_line(failing_fmu, tmp_path, exchange_path):
    text = '[fmu]\npath = "{fmu}"\n[inputs]\nvalve = {{ variable = "cmd", unit = "%" }}\n' \
           '[outputs]\neffort = {{ variable = "torque", unit = "N.m" }}\n'
    c = FmuCoupling(load_mapping(write_mapping(tmp_path / "m", failing_fmu, text)), datasheet_values={},
                    step_size_s=DT, work_dir=tmp_path)
    c.advance(0.0, DT, valve=0.5)
    with pytest.raises(FmuError) as info:
        c.advance(DT, DT, valve=1.5)
    first = str(info.value).splitlines()[0]
    assert first.endswith("fmi2DoStep returned Discard at t=0.001 s; "
                          "the FMU says: valve command 150 percent exceeds the rated range")
    assert info.value.reason == "valve command 150 percent exceeds the rated range"


def test_fmu_reason_reaches_the_command_line(tmp_path, capsys):
    """A mapping that hands our slew FMU a negative bulk modulus: the FMU
    refuses initialisation and says which parameter and why."""
    text = builtin_mapping_path("slew_drive").read_text()
    text = text.replace('bulk_modulus_pa = { key = "slew_drive.bulk_modulus_pa" }', "bulk_modulus_pa = -1.0")
    path = tmp_path / "bad_parameter.toml"
    path.write_text(text, encoding="utf-8")
    code, err = run_cli(tmp_path, capsys, "--slew-mapping", str(path))
    assert code == 1
    assert one_line(err).endswith("initialisation failed: fmi2ExitInitializationMode returned Error; "
                                  "the FMU says: parameter bulk_modulus_pa = -1 is invalid: it must be finite and > 0")


# -- no C compiler -------------------------------------------------------------------


@pytest.fixture
def no_compiler(tmp_path, monkeypatch):
    """A PATH without gcc; the loaded exchange library forgotten before and after."""
    empty = tmp_path / "no-compiler-bin"
    empty.mkdir()
    fastpath.clear_cache()
    monkeypatch.setenv("PATH", str(empty))
    yield
    monkeypatch.undo()
    fastpath.clear_cache()


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory) -> Path:
    """A cache with both FMUs and the exchange library, built with gcc."""
    cache = tmp_path_factory.mktemp("built-cache")
    for name in build.FMU_NAMES:
        build.build_fmu(name, cache)
    mp = pytest.MonkeyPatch()
    mp.setenv("GRABTWIN_CACHE_DIR", str(cache))
    fastpath.clear_cache()
    assert fastpath.fmi2_exchange() is not None and fastpath.fmi3_exchange() is not None
    mp.undo()
    fastpath.clear_cache()
    return cache


def test_built_cache_needs_no_compiler(built_cache, values, monkeypatch, no_compiler, tmp_path, capsys):
    assert shutil.which("gcc") is None
    monkeypatch.setattr(build, "_compile", lambda *a, **k: pytest.fail("compiled without a compiler"))
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(built_cache))
    for name in build.FMU_NAMES:
        path = build.build_fmu(name, built_cache)
        assert path.parent == built_cache / "fmus"
        assert path.name.startswith(f"{name}-{build.source_key(name)}-")
    # the single-call exchange is found in the cache too
    assert fastpath.fmi2_exchange() is not None and fastpath.fmi3_exchange() is not None
    with FmuCoupling(load_mapping(builtin_mapping_path("slew_drive")), datasheet_values=values,
                     twin_values=START, step_size_s=DT) as c:
        assert c._fast is not None
        c.advance(0.0, DT, rate=0.0, valve=0.5)
    code, err = run_cli(tmp_path, capsys)
    assert code == 0, err


def test_no_compiler_and_no_cache_is_one_clear_line(values, monkeypatch, no_compiler, tmp_path, capsys):
    empty_cache = tmp_path / "empty-cache"
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(empty_cache))
    with pytest.raises(build.FmuBuildError, match=r"no build of FMU 'slew_drive' for these sources in .*"
                                                  r"empty-cache/fmus, and none can be made: C compiler 'gcc' "
                                                  r"not found on PATH"):
        build.build_fmu("slew_drive")
    assert fastpath.fmi2_exchange() is None  # the bridge itself needs no compiler
    with pytest.raises(FmuError, match="builtin FMU 'slew_drive' \\(named by \\[fmu\\] builtin\\) is not available"):
        FmuCoupling(load_mapping(builtin_mapping_path("slew_drive")), datasheet_values=values,
                    twin_values=START, step_size_s=DT)
    code, err = run_cli(tmp_path, capsys)
    assert code == 1
    line = one_line(err)
    assert "gcc" in line and str(empty_cache / "fmus") in line and "GRABTWIN_CACHE_DIR" in line


def test_supplier_fmu_needs_no_compiler(supplier_slew_fmu, values, no_compiler, tmp_path, monkeypatch):
    monkeypatch.setenv("GRABTWIN_CACHE_DIR", str(tmp_path / "empty-cache"))
    mapping = load_mapping(write_mapping(tmp_path / "m", supplier_slew_fmu, SUPPLIER_MAPPING))
    with FmuCoupling(mapping, datasheet_values=values, twin_values=START, step_size_s=DT) as c:
        assert c._fast is None  # the plain ctypes path
        c.advance(0.0, DT, rate=0.01, valve=0.2)


# -- a relative work directory ---------------------------------------------------------


def test_relative_work_dir(supplier_slew_fmu, values, tmp_path, monkeypatch):
    mapping = load_mapping(write_mapping(tmp_path / "m", supplier_slew_fmu, SUPPLIER_MAPPING))
    monkeypatch.chdir(tmp_path)
    Path("work").mkdir()
    with FmuCoupling(mapping, datasheet_values=values, twin_values=START, step_size_s=DT, work_dir="work") as c:
        assert list(Path("work").glob("grabtwin-fmu-*"))
        c.advance(0.0, DT, rate=0.01, valve=0.2)
        monkeypatch.chdir("/")  # the coupling does not depend on the current directory afterwards
        c.advance(DT, DT, rate=0.01, valve=0.2)
    assert list((tmp_path / "work").iterdir()) == []


# -- FMI 3.0 failures, through both exchange paths ----------------------------------------

FAILING3 = '''
from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Status, Fmi3StepResult


class Failing3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.u = 0.0
        self.F = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent))
        self.register_variable(Float64("u", causality=Fmi3Causality.input))
        self.register_variable(Float64("F", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        if self.u > 1.0:
            self.log(f"command {self.u:g} is beyond the stop", status=Fmi3Status.error)
            return False
        if self.u < -1.0:
            return Fmi3StepResult(terminateSimulation=True)
        self.F += self.u * step_size
        return True
'''


@pytest.fixture(scope="module")
def failing3_fmu(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("failing3")
    script = work / "failing3.py"
    script.write_text(FAILING3)
    return package_fmu("pythonfmu3", script, work / "out")


@pytest.mark.parametrize("valve, message", [
    (1.5, "fmi3DoStep returned Discard at t=0.001 s; the FMU says: command 1.5 is beyond the stop"),
    (-1.5, "fmi3DoStep at t=0.001 s: the FMU requested termination"),
])
def test_fmi3_step_failures_read_the_same_through_both_paths(failing3_fmu, tmp_path, exchange_path, valve,
                                                             message):
    text = '[fmu]\npath = "{fmu}"\n[inputs]\nvalve = {{ variable = "u", unit = "1" }}\n' \
           '[outputs]\neffort = {{ variable = "F", unit = "N" }}\n'
    c = FmuCoupling(load_mapping(write_mapping(tmp_path / "m", failing3_fmu, text)), datasheet_values={},
                    step_size_s=DT, work_dir=tmp_path)
    assert (c._fast is not None) == (exchange_path == "compiled")
    assert c.advance(0.0, DT, valve=0.5) == pytest.approx(0.5 * DT, rel=1e-15)
    with pytest.raises(FmuError) as info:
        c.advance(DT, DT, valve=valve)
    assert str(info.value).splitlines()[0].endswith(message)
    assert c.closed and list(tmp_path.glob("grabtwin-fmu-*")) == []
