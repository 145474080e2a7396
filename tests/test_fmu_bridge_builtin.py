"""Our own drive FMUs (grabtwin.fmus, built from C) coupled through their mapping files.

With the actuator held still (rate 0) and the valve held open, no flow leaves
the lines but leakage, so the pressures must run to the supply and tank
pressures they are connected to; the only steady offset is the pressure drop
that the leakage flow needs across the valve edges (slew: ~12 kPa here; luff
has no leakage), far inside the 1 % band asserted. The effort must follow the
FMU's documented law from the very pressures it returns, which checks that
both come back in SI and consistently (relative 1e-12: only rounding).
"""

import math
from itertools import pairwise
from pathlib import Path

import pytest

import fmpy.fmi2

from grabtwin.fmu_bridge import FmuCoupling, FmuError, builtin_mapping_path, load_mapping
from grabtwin.io.datasheet import flat_values, load_datasheet

SAMPLE_DATASHEET = Path(__file__).parents[1] / "grabtwin" / "data" / "sample" / "sample-01-slew90-L05.toml"
DT = 1e-3
STEPS = 1000  # slew: 1 s, ~20 valve time constants; the lines settle in ~0.5 s here


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    # a fresh cache: the FMUs are compiled from the C sources once per test session
    return tmp_path_factory.mktemp("fmu_cache")


@pytest.fixture(scope="module")
def values():
    return flat_values(load_datasheet(SAMPLE_DATASHEET))


def run(coupling, steps, **inputs):
    t, history = 0.0, []
    for _ in range(steps):
        history.append(coupling.step(t, DT, **inputs))
        t += DT
    return history


@pytest.mark.parametrize("valve", [0.5, -0.5])
def test_slew_drive_pressures_run_to_supply_and_tank(cache_dir, values, tmp_path, valve):
    mapping = load_mapping(builtin_mapping_path("slew_drive"))
    start = {"p_slew_a": 5.0e6, "p_slew_b": 5.0e6}
    with FmuCoupling(mapping, datasheet_values=values, twin_values=start, step_size_s=DT,
                     cache_dir=cache_dir, work_dir=tmp_path) as c:
        assert c.initial.pressures == {"p_slew_a": 5.0e6, "p_slew_b": 5.0e6}
        assert c.initial.effort == 0.0
        history = run(c, STEPS, position=0.3, rate=0.0, valve=valve)
    supply = values["slew_drive.supply_pressure_pa"]
    tank = values["slew_drive.tank_pressure_pa"]
    band = 0.01 * (supply - tank)
    high, low = ("p_slew_a", "p_slew_b") if valve > 0 else ("p_slew_b", "p_slew_a")
    final = history[-1].pressures
    assert final[high] == pytest.approx(supply, abs=band)
    assert final[low] == pytest.approx(tank, abs=band)
    highs = [h.pressures[high] for h in history]
    lows = [h.pressures[low] for h in history]
    assert all(math.isfinite(p) for p in highs + lows)
    # the pressurised side rises monotonically (no overshoot beyond rounding); the
    # other side drops to tank and then creeps up by the leakage flow's edge drop
    assert all(b >= a - 1.0 for a, b in pairwise(highs))
    assert all(tank - 1.0 <= p <= 5.0e6 + 1.0 for p in lows)
    d_m = (values["slew_drive.motors"] * values["slew_drive.motor_displacement_m3"]
           * values["slew_drive.gear_ratio"] / (2 * math.pi))
    eta = values["slew_drive.mech_efficiency"]
    for h in history[:: STEPS // 10]:
        dp = h.pressures["p_slew_a"] - h.pressures["p_slew_b"]
        assert h.effort == pytest.approx(d_m * eta * dp, rel=1e-12)
    assert math.copysign(1.0, history[-1].effort) == math.copysign(1.0, valve)
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


def test_luff_drive_pressures_run_to_supply_and_tank(cache_dir, values, tmp_path):
    from grabtwin.fmus.parameters import stroke_max_m

    ds = load_datasheet(SAMPLE_DATASHEET)
    mapping = load_mapping(builtin_mapping_path("luff_drive"))
    twin = {"luff_stroke_max_m": stroke_max_m(ds), "p_luff_piston": 6.0e6, "p_luff_rod": 3.0e6}
    with FmuCoupling(mapping, datasheet_values=values, twin_values=twin, step_size_s=DT,
                     cache_dir=cache_dir, work_dir=tmp_path) as c:
        # 2.5 s: the piston side (the larger volume, the smaller valve) settles in ~1.8 s
        history = run(c, 2500, position=0.5 * twin["luff_stroke_max_m"], rate=0.0, valve=0.5)
    supply = values["luff_drive.supply_pressure_pa"]
    tank = values["luff_drive.tank_pressure_pa"]
    final = history[-1].pressures
    assert final["p_luff_piston"] == pytest.approx(supply, abs=0.01 * (supply - tank))
    assert final["p_luff_rod"] == pytest.approx(tank, abs=0.01 * (supply - tank))
    d, r = values["luff_drive.piston_diameter_m"], values["luff_drive.rod_diameter_m"]
    a_p, a_r = math.pi / 4 * d**2, math.pi / 4 * (d**2 - r**2)
    n = values["luff_drive.cylinders"]
    for h in history[::250]:
        expected = n * (h.pressures["p_luff_piston"] * a_p - h.pressures["p_luff_rod"] * a_r)
        assert h.effort == pytest.approx(expected, rel=1e-12)
    assert history[-1].effort > 0  # piston side pressurised: the cylinders push the boom up


def test_invalid_parameter_is_reported_by_the_fmu_and_the_instance_freed(cache_dir, values, tmp_path, monkeypatch):
    freed = []
    original = fmpy.fmi2.FMU2Slave.freeInstance
    monkeypatch.setattr(fmpy.fmi2.FMU2Slave, "freeInstance", lambda self: (freed.append(1), original(self)))
    mapping = load_mapping(builtin_mapping_path("slew_drive"))
    bad = dict(values, **{"slew_drive.bulk_modulus_pa": -1.0e9})
    with pytest.raises(FmuError, match="initialisation failed: fmi2ExitInitializationMode returned Error") as info:
        FmuCoupling(mapping, datasheet_values=bad, twin_values={"p_slew_a": 1e6, "p_slew_b": 1e6},
                    step_size_s=DT, cache_dir=cache_dir, work_dir=tmp_path)
    assert any("bulk_modulus_pa" in m for m in info.value.log_messages), info.value.log_messages
    assert freed == [1]
    assert list(tmp_path.glob("grabtwin-fmu-*")) == []


def test_single_call_exchange_gives_the_same_steps_as_three_ctypes_calls(monkeypatch):
    """The compiled exchange (grabtwin/fmu_bridge/exchange.c) is an
    optimisation only: the same inputs give bit-identical outputs to the
    plain set/doStep/get path, which is used where no compiler is found."""
    import grabtwin.fmu_bridge.coupling as coupling_module
    from grabtwin.fmu_bridge.fastpath import fmi2_exchange

    assert fmi2_exchange() is not None  # gcc is here: the fast path must build
    values = flat_values(load_datasheet(SAMPLE_DATASHEET))
    mapping = load_mapping(builtin_mapping_path("slew_drive"))

    def run():
        with FmuCoupling(mapping, datasheet_values=values, step_size_s=1e-3,
                         twin_values={"p_slew_a": 5e6, "p_slew_b": 5e6}) as c:
            fast = c._fast is not None
            outs = [(c.advance(k * 1e-3, 1e-3, rate=0.01 * k, valve=0.3), *c.pressure_values) for k in range(200)]
        return fast, outs

    fast, with_exchange = run()
    monkeypatch.setattr(coupling_module, "fmi2_exchange", lambda: None)
    plain, without = run()
    assert fast and not plain
    assert with_exchange == without
