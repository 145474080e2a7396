"""Coupling supplier-style FMUs from other toolchains through a mapping file only.

The FMUs are made here by pythonfmu (FMI 2.0) and pythonfmu3 (FMI 3.0) from
the slaves in tests/fixtures/, in workshop units. Each test compares what the
bridge returns, in SI, against the slave's equations evaluated independently
in SI: the slaves integrate their pressures with one explicit Euler update per
step, so with constant inputs and no clipping the pressures are exact linear
ramps, and the only error is floating-point rounding (relative 1e-13 after a
few hundred steps; the tolerance 1e-9 leaves a wide margin and still catches
any wrong unit factor, which is at least 1e-3 off).
"""

import math
import re
import shutil
import zipfile
from pathlib import Path

import fmpy.fmi2
import fmpy.fmi3
import pytest

from conftest import FIXTURES, SUPPLIER_SLEW_SCRIPT, package_fmu
from grabtwin.fmu_bridge import FmuCoupling, FmuError, FmuMappingError, load_mapping
from grabtwin.io.datasheet import flat_values, load_datasheet

SAMPLE_DATASHEET = Path(__file__).parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
DT = 1e-3
RTOL = 1e-9


@pytest.fixture(scope="module")
def supplier_slew_fmu(tmp_path_factory) -> Path:
    return package_fmu("pythonfmu", SUPPLIER_SLEW_SCRIPT, tmp_path_factory.mktemp("supplier_slew"))


@pytest.fixture(scope="module")
def failing_fmu(tmp_path_factory) -> Path:
    return package_fmu("pythonfmu", FIXTURES / "failing_drive.py", tmp_path_factory.mktemp("failing"))


@pytest.fixture(scope="module")
def datasheet_values():
    return flat_values(load_datasheet(SAMPLE_DATASHEET))


SLEW_MAPPING = """
[fmu]
path = "{fmu}"

[inputs]
valve = {{ variable = "u_valve", unit = "%" }}
rate = {{ variable = "w_carriage", unit = "deg/s"{rate_sign} }}

[outputs]
effort = {{ variable = "T_out", unit = "kN.m"{effort_sign} }}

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
# the supplier's linear valve: l/s at 100 %
Kq_lps = {{ key = "slew_drive.valve_rated_flow_m3_s", scale = 1e3 }}
pA0_bar = {{ twin = "p_slew_a", unit = "bar" }}
pB0_bar = {{ twin = "p_slew_b", unit = "bar" }}
"""

START = {"p_slew_a": 5.0e6, "p_slew_b": 4.0e6}


def slew_mapping(tmp_path: Path, fmu: Path, *, reversed_rotation: bool = False, text: str = SLEW_MAPPING):
    sign = ", sign = -1" if reversed_rotation else ""
    # The mapping names the FMU relative to itself, as a supplier's would.
    local = tmp_path / "supplier" / fmu.name
    local.parent.mkdir(exist_ok=True)
    shutil.copy(fmu, local)
    path = tmp_path / "supplier" / "mapping.toml"
    path.write_text(text.format(fmu=fmu.name, rate_sign=sign, effort_sign=sign), encoding="utf-8")
    return load_mapping(path)


def slew_reference_si(v, u, omega, t, p_a0, p_b0):
    """The supplier slave's equations, written in SI from the datasheet values."""
    d = v["slew_drive.motor_displacement_m3"]
    n = v["slew_drive.motors"]
    gear = v["slew_drive.gear_ratio"]
    q_valve = v["slew_drive.valve_rated_flow_m3_s"] * u
    q_motor = n * d * gear * omega / (2 * math.pi)
    dp_dt = v["slew_drive.bulk_modulus_pa"] / v["slew_drive.line_volume_m3"] * (q_valve - q_motor)
    p_a = p_a0 + dp_dt * t
    p_b = p_b0 - dp_dt * t
    torque = n * v["slew_drive.mech_efficiency"] * gear * d / (2 * math.pi) * (p_a - p_b)
    return torque, p_a, p_b


def open_slew(mapping, datasheet_values, tmp_path, **kwargs):
    kwargs.setdefault("twin_values", START)
    return FmuCoupling(
        mapping, datasheet_values=datasheet_values, step_size_s=DT, work_dir=tmp_path, **kwargs
    )


# -- FMI 2.0 supplier FMU ---------------------------------------------------


def test_supplier_fmu_through_mapping_gives_si_effort_and_pressures(supplier_slew_fmu, datasheet_values, tmp_path):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    u, omega = 0.2, 0.01  # 20 % valve, carriage turning slowly against the flow
    with open_slew(mapping, datasheet_values, tmp_path) as c:
        torque0, _, _ = slew_reference_si(datasheet_values, u, omega, 0.0, **_p0())
        assert c.initial.time_s == 0.0
        assert c.initial.effort == pytest.approx(torque0, rel=RTOL)
        assert c.initial.pressures == pytest.approx({"p_slew_a": 5.0e6, "p_slew_b": 4.0e6}, rel=RTOL)
        t = 0.0
        for _ in range(200):
            out = c.step(t, DT, rate=omega, valve=u)
            t += DT
        torque, p_a, p_b = slew_reference_si(datasheet_values, u, omega, t, **_p0())
        # the ramp moved the pressures by ~0.8 MPa: a real change, not the start values
        assert abs(p_a - 5.0e6) > 5e5
        assert out.time_s == pytest.approx(0.2, rel=1e-12)
        assert out.pressures["p_slew_a"] == pytest.approx(p_a, rel=RTOL)
        assert out.pressures["p_slew_b"] == pytest.approx(p_b, rel=RTOL)
        assert out.effort == pytest.approx(torque, rel=RTOL)
        assert set(out.pressures) == {"p_slew_a", "p_slew_b"}
    assert c.closed
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []  # extracted files removed


def _p0():
    return {"p_a0": START["p_slew_a"], "p_b0": START["p_slew_b"]}


def test_sign_reverses_rate_and_effort(supplier_slew_fmu, datasheet_values, tmp_path):
    # A supplier counting rotation clockwise: the FMU sees -omega and reports -torque.
    mapping = slew_mapping(tmp_path, supplier_slew_fmu, reversed_rotation=True)
    u, omega = 0.2, 0.01
    with open_slew(mapping, datasheet_values, tmp_path) as c:
        t = 0.0
        for _ in range(50):  # 50 ms: motor and valve flows add up, pB falls ~2 MPa, above tank
            out = c.step(t, DT, rate=omega, valve=u)
            t += DT
    torque, p_a, p_b = slew_reference_si(datasheet_values, u, -omega, t, **_p0())
    assert p_b > datasheet_values["slew_drive.tank_pressure_pa"]  # no clipping in the slave
    assert out.effort == pytest.approx(-torque, rel=RTOL)
    assert out.pressures["p_slew_a"] == pytest.approx(p_a, rel=RTOL)


def test_unmapped_signal_is_ignored_and_mapped_one_required(supplier_slew_fmu, datasheet_values, tmp_path,
                                                            exchange_path):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    with open_slew(mapping, datasheet_values, tmp_path) as a, open_slew(mapping, datasheet_values, tmp_path) as b:
        # position is not mapped: passing it changes nothing
        ra = a.step(0.0, DT, position=1.23, rate=0.0, valve=0.5)
        rb = b.step(0.0, DT, rate=0.0, valve=0.5)
        assert ra.effort == rb.effort and ra.pressures == rb.pressures
        with pytest.raises(ValueError, match="'rate'.*must be a finite number"):
            a.step(DT, DT, valve=0.5)
        with pytest.raises(ValueError, match="'valve'"):
            a.step(DT, DT, rate=0.0, valve=math.nan)
        # communication points must follow on: a skipped step is an error
        with pytest.raises(ValueError, match="FMU is at"):
            a.step(5 * DT, DT, rate=0.0, valve=0.5)
        a.step(DT, DT, rate=0.0, valve=0.5)  # the right one still works


def test_missing_run_time_values_are_named(supplier_slew_fmu, datasheet_values, tmp_path):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    with pytest.raises(FmuMappingError, match=r"mapping\.toml: \[parameters\] pB0_bar: twin value 'p_slew_b' not supplied; supplied: p_slew_a"):
        open_slew(mapping, datasheet_values, tmp_path, twin_values={"p_slew_a": 1e6})
    values = dict(datasheet_values)
    del values["slew_drive.gear_ratio"]
    with pytest.raises(FmuMappingError, match=r"\[parameters\] i_gear: datasheet key 'slew_drive.gear_ratio' not supplied"):
        open_slew(mapping, values, tmp_path)
    values["slew_drive.gear_ratio"] = "fast"
    with pytest.raises(FmuMappingError, match="not a number"):
        open_slew(mapping, values, tmp_path)
    values = dict(datasheet_values, **{"slew_drive.motors": 2.5})
    with pytest.raises(FmuMappingError, match=r"n_mot: FMU variable is Integer .* not a whole number"):
        open_slew(mapping, values, tmp_path)
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []  # nothing extracted for a mapping error


# -- mapping vs modelDescription ----------------------------------------------


def test_missing_variable_lists_close_names(supplier_slew_fmu, datasheet_values, tmp_path):
    text = SLEW_MAPPING.replace('variable = "pB"', 'variable = "p_B"')
    mapping = slew_mapping(tmp_path, supplier_slew_fmu, text=text)
    with pytest.raises(FmuMappingError) as info:
        open_slew(mapping, datasheet_values, tmp_path)
    message = str(info.value)
    assert "mapping.toml: [outputs.pressures] p_slew_b: FMU has no variable 'p_B'" in message
    assert "close names:" in message and "pB" in message
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


def test_output_mapped_as_input_is_a_causality_error(supplier_slew_fmu, datasheet_values, tmp_path):
    text = SLEW_MAPPING.replace('variable = "w_carriage"', 'variable = "T_out"')
    mapping = slew_mapping(tmp_path, supplier_slew_fmu, text=text)
    with pytest.raises(FmuMappingError, match=r"\[inputs\] rate: FMU variable 'T_out' has causality 'output'"):
        open_slew(mapping, datasheet_values, tmp_path)
    mapping = slew_mapping(tmp_path, supplier_slew_fmu, text=SLEW_MAPPING + "pB = 3\n")
    with pytest.raises(FmuMappingError, match=r"\[parameters\] pB: .*causality 'output'.*cannot be set"):
        open_slew(mapping, datasheet_values, tmp_path)


# -- broken FMUs ----------------------------------------------------------------


def _rewrite_model_description(src: Path, dest: Path, edit) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = edit(data.decode("utf-8")).encode("utf-8")
            zout.writestr(item, data)
    return dest


def test_model_exchange_only_fmu_is_refused(supplier_slew_fmu, datasheet_values, tmp_path):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    me_only = mapping.fmu_path
    _rewrite_model_description(
        supplier_slew_fmu, me_only,
        lambda xml: re.sub(r"<CoSimulation[^>]*/>", '<ModelExchange modelIdentifier="SupplierSlew"/>', xml),
    )
    with pytest.raises(FmuError, match="no co-simulation interface \\(only model exchange\\)") as info:
        open_slew(mapping, datasheet_values, tmp_path)
    assert info.value.fmu_path == me_only
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


@pytest.mark.parametrize("content, problem", [
    (b"this is not a zip archive", "not a zip archive"),
    (None, "no modelDescription.xml"),
])
def test_corrupt_archive_names_the_file(supplier_slew_fmu, datasheet_values, tmp_path, content, problem):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    if content is None:
        with zipfile.ZipFile(mapping.fmu_path, "w") as zf:
            zf.writestr("README.txt", "an archive, but no FMU")
    else:
        mapping.fmu_path.write_bytes(content)
    with pytest.raises(FmuError, match=problem) as info:
        open_slew(mapping, datasheet_values, tmp_path)
    assert str(mapping.fmu_path) in str(info.value)
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


def test_missing_fmu_file_names_the_mapping(supplier_slew_fmu, datasheet_values, tmp_path):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    mapping.fmu_path.unlink()
    with pytest.raises(FmuError, match=r"no such FMU file \(named by \[fmu\] path in .*mapping\.toml\)"):
        open_slew(mapping, datasheet_values, tmp_path)


@pytest.fixture
def instance_counter(monkeypatch):
    """Counts instantiations and frees of FMI 2.0 and 3.0 instances."""
    counts = {"instantiate": 0, "free": 0}
    for cls in (fmpy.fmi2.FMU2Slave, fmpy.fmi3.FMU3Slave):
        original_inst, original_free = cls.instantiate, cls.freeInstance

        def instantiate(self, *a, _orig=original_inst, **k):
            counts["instantiate"] += 1
            return _orig(self, *a, **k)

        def free(self, *a, _orig=original_free, **k):
            counts["free"] += 1
            return _orig(self, *a, **k)

        monkeypatch.setattr(cls, "instantiate", instantiate)
        monkeypatch.setattr(cls, "freeInstance", free)
    return counts


FAILING_MAPPING = """
[fmu]
path = "{fmu}"
[inputs]
valve = {{ variable = "cmd", unit = "%" }}
[outputs]
effort = {{ variable = "torque", unit = "N.m" }}
"""


@pytest.fixture(params=["compiled", "ctypes"])
def exchange_path(request, monkeypatch):
    """Both ways the bridge exchanges with an FMI 2.0 / 3.0 FMU: the compiled
    single call (grabtwin/fmu_bridge/exchange.c) and the plain ctypes calls
    used where no compiler is found. Failures must read the same through either."""
    import grabtwin.fmu_bridge.coupling as coupling_module

    if request.param == "ctypes":
        monkeypatch.setattr(coupling_module, "fmi2_exchange", lambda: None)
        monkeypatch.setattr(coupling_module, "fmi3_exchange", lambda: None)
    return request.param


@pytest.mark.parametrize("valve, status, logged, freed", [
    # the slave returns False: pythonfmu reports Discard; terminated and freed
    (1.5, "Discard", "valve command 150 percent exceeds the rated range", 1),
    # the slave raises: pythonfmu reports Fatal, after which FMI allows no call
    # at all, not even fmi2FreeInstance; only the extracted files go
    (-1.5, "Fatal", "ValueError('valve command -150 percent is below the rated range')", 0),
])
def test_do_step_failure_raises_with_fmu_log(failing_fmu, tmp_path, instance_counter, exchange_path, valve, status,
                                            logged, freed):
    mapping = slew_mapping(tmp_path, failing_fmu, text=FAILING_MAPPING)
    c = FmuCoupling(mapping, datasheet_values={}, step_size_s=DT, work_dir=tmp_path)
    assert (c._fast is not None) == (exchange_path == "compiled")
    out = c.step(0.0, DT, valve=0.5)
    assert out.effort == pytest.approx(50.0 * DT, rel=RTOL)  # 50 % integrated over one step
    with pytest.raises(FmuError) as info:
        c.step(DT, DT, valve=valve)
    err = info.value
    assert f"fmi2DoStep returned {status} at t=0.001 s" in str(err)
    assert any(logged in m for m in err.log_messages), err.log_messages
    assert logged in str(err)
    assert err.fmu_path == mapping.fmu_path
    assert c.closed and instance_counter == {"instantiate": 1, "free": freed}
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []
    with pytest.raises(RuntimeError, match="closed"):
        c.step(2 * DT, DT, valve=0.0)
    c.close()  # idempotent after a failure


def test_non_finite_output_is_refused_and_the_instance_freed(failing_fmu, tmp_path, instance_counter, exchange_path):
    mapping = slew_mapping(tmp_path, failing_fmu, text=FAILING_MAPPING)
    c = FmuCoupling(mapping, datasheet_values={}, step_size_s=DT, work_dir=tmp_path)
    c.advance(0.0, DT, valve=0.5)
    with pytest.raises(FmuError, match=r"non-finite output at t=0\.002 s: \{'torque': nan\}"):
        c.advance(DT, DT, valve=0.42)
    # the FMU reported OK, so it is terminated and freed like after a Discard
    assert c.closed and instance_counter == {"instantiate": 1, "free": 1}
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


def test_initialisation_failure_raises_with_fmu_log(supplier_slew_fmu, datasheet_values, tmp_path, instance_counter):
    mapping = slew_mapping(tmp_path, supplier_slew_fmu)
    values = dict(datasheet_values, **{"slew_drive.motor_displacement_m3": -1e-4})
    with pytest.raises(FmuError, match="initialisation failed: fmi2ExitInitializationMode returned Fatal") as info:
        open_slew(mapping, values, tmp_path)
    # the supplier's own message, from the FMU's logger
    assert any("Disp_ccm=-100.0" in m and "must be positive" in m for m in info.value.log_messages)
    # pythonfmu reports the slave's exception as Fatal: no FMI call may follow, so
    # the instance is abandoned, not freed (an Error is freed: see test_fmu_bridge_builtin)
    assert instance_counter == {"instantiate": 1, "free": 0}
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


# -- FMI 3.0 ------------------------------------------------------------------------

LUFF3_MAPPING = """
[fmu]
path = "{fmu}"
[inputs]
valve = {{ variable = "u", unit = "1" }}
position = {{ variable = "x_mm", unit = "mm" }}
rate = {{ variable = "v_mm_s", unit = "mm/s" }}
[outputs]
effort = {{ variable = "F_kN", unit = "kN" }}
[outputs.pressures]
p_luff_piston = {{ variable = "p1", unit = "bar" }}
p_luff_rod = {{ variable = "p2", unit = "bar" }}
[parameters]
A1_cm2 = 380.0
A2_cm2 = 230.0
V0_l = {{ key = "luff_drive.line_volume_m3", scale = 1e3 }}
beta_bar = {{ key = "luff_drive.bulk_modulus_pa", unit = "bar" }}
Kq_lps = {{ key = "luff_drive.valve_rated_flow_m3_s", scale = 1e3 }}
x_max_mm = {{ twin = "luff_stroke_max_m", unit = "mm" }}
p1_0 = {{ twin = "p_luff_piston", unit = "bar" }}
p2_0 = {{ twin = "p_luff_rod", unit = "bar" }}
"""


@pytest.fixture(scope="module")
def luff3_fmu(tmp_path_factory) -> Path:
    return package_fmu("pythonfmu3", FIXTURES / "supplier_luff3.py", tmp_path_factory.mktemp("luff3"))


def test_fmi3_supplier_fmu(luff3_fmu, datasheet_values, tmp_path, instance_counter, exchange_path):
    mapping = slew_mapping(tmp_path, luff3_fmu, text=LUFF3_MAPPING)
    assert mapping.joint == "linear"
    twin = {"luff_stroke_max_m": 1.8, "p_luff_piston": 8.0e6, "p_luff_rod": 2.0e6}
    u, x, v = 0.3, 0.6, 0.02  # valve, stroke (m), stroke rate (m/s), held constant
    with FmuCoupling(mapping, datasheet_values=datasheet_values, twin_values=twin,
                     step_size_s=DT, work_dir=tmp_path) as c:
        assert c.bound.fmi_major == "3"
        assert (c._fast is not None) == (exchange_path == "compiled")
        t = 0.0
        for _ in range(150):
            out = c.step(t, DT, position=x, rate=v, valve=u)
            t += DT
    # the slave's equations in SI
    a1, a2 = 380e-4, 230e-4
    v0 = datasheet_values["luff_drive.line_volume_m3"]
    beta = datasheet_values["luff_drive.bulk_modulus_pa"]
    kq = datasheet_values["luff_drive.valve_rated_flow_m3_s"]
    p1 = 8.0e6 + beta / (v0 + a1 * x) * (kq * u - a1 * v) * t
    p2 = 2.0e6 + beta / (v0 + a2 * (1.8 - x)) * (a2 * v - kq * u) * t
    assert abs(p1 - 8.0e6) > 1e5  # a real change
    assert out.pressures["p_luff_piston"] == pytest.approx(p1, rel=RTOL)
    assert out.pressures["p_luff_rod"] == pytest.approx(p2, rel=RTOL)
    assert out.effort == pytest.approx(p1 * a1 - p2 * a2, rel=RTOL)
    assert instance_counter == {"instantiate": 1, "free": 1}


def test_fmi3_declared_unit_must_match_mapping(luff3_fmu, datasheet_values, tmp_path):
    # The FMU declares p1 in bar; a mapping that says Pa would be off by 1e5.
    text = LUFF3_MAPPING.replace('{{ variable = "p1", unit = "bar" }}', '{{ variable = "p1", unit = "Pa" }}')
    mapping = slew_mapping(tmp_path, luff3_fmu, text=text)
    twin = {"luff_stroke_max_m": 1.8, "p_luff_piston": 8.0e6, "p_luff_rod": 2.0e6}
    with pytest.raises(FmuMappingError, match=r"p_luff_piston\.unit: mapping says 'Pa' but the FMU declares 'p1' in 'bar'"):
        FmuCoupling(mapping, datasheet_values=datasheet_values, twin_values=twin, step_size_s=DT, work_dir=tmp_path)
    # a parameter handed SI into a variable declared in mm
    text = LUFF3_MAPPING.replace('{{ twin = "luff_stroke_max_m", unit = "mm" }}', '{{ twin = "luff_stroke_max_m" }}')
    mapping = slew_mapping(tmp_path, luff3_fmu, text=text)
    with pytest.raises(FmuMappingError, match=r"x_max_mm: the FMU declares 'x_max_mm' in 'mm' but the mapping hands it SI"):
        FmuCoupling(mapping, datasheet_values=datasheet_values, twin_values=twin, step_size_s=DT, work_dir=tmp_path)


def test_fmi3_single_call_exchange_is_bit_identical_to_ctypes_calls(luff3_fmu, datasheet_values, tmp_path,
                                                                   monkeypatch):
    """The compiled FMI 3.0 exchange (fmi3SetFloat64, fmi3DoStep with its
    out-arguments, fmi3GetFloat64 in one call) gives the very bits the plain
    ctypes path gives, over varying inputs, with unit factors on every value."""
    import grabtwin.fmu_bridge.coupling as coupling_module
    from grabtwin.fmu_bridge.fastpath import fmi3_exchange

    assert fmi3_exchange() is not None  # gcc is here: the fast path must build
    mapping = slew_mapping(tmp_path, luff3_fmu, text=LUFF3_MAPPING)
    twin = {"luff_stroke_max_m": 1.8, "p_luff_piston": 8.0e6, "p_luff_rod": 2.0e6}

    def run():
        with FmuCoupling(mapping, datasheet_values=datasheet_values, twin_values=twin,
                         step_size_s=DT, work_dir=tmp_path) as c:
            fast = c._fast is not None
            outs = [(c.advance(k * DT, DT, position=0.6 + 1e-4 * k, rate=0.02 - 1e-4 * k,
                               valve=0.3 * math.sin(0.05 * k)), *c.pressure_values) for k in range(300)]
        return fast, outs

    fast, with_exchange = run()
    monkeypatch.setattr(coupling_module, "fmi3_exchange", lambda: None)
    plain, without = run()
    assert fast and not plain
    assert with_exchange == without
    assert len(set(with_exchange)) == len(with_exchange)  # the outputs really moved
