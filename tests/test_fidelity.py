"""FID = sum_i P_i (1 - df_i)^2: properties from its definition."""

from __future__ import annotations

import numpy as np
import pytest

from grabtwin.calibrate.fidelity import (
    ComponentMatch,
    FidelityError,
    FidelityResult,
    default_weights,
    fidelity,
)
from grabtwin.spectra import Component


def comp(f_hz, amp=1.0):
    return Component(frequency_hz=f_hz, amplitude=amp, damping_ratio=0.01, snr_db=40.0)


REAL = {
    "slew_dp": [comp(0.154, 2.3e6), comp(0.462, 3.6e5), comp(0.769, 1.6e5)],
    "luff_piston": [comp(0.157, 3.4e5), comp(0.311, 9.6e3)],
}


def shifted(comps, factor):
    return {s: [comp(c.frequency_hz * factor, c.amplitude) for c in cs] for s, cs in comps.items()}


def test_identical_components_give_one():
    res = fidelity(REAL, REAL)
    assert isinstance(res, FidelityResult)
    assert res.fid == pytest.approx(1.0, abs=1e-12)
    assert all(
        isinstance(m, ComponentMatch) and m.df == 0.0 and m.f_sim_hz == m.f_real_hz for m in res.matches
    )
    assert len(res.matches) == 5


def test_weights_normalise_and_fid_is_in_unit_interval():
    rng = np.random.default_rng(0)
    for _ in range(50):
        sim = {
            s: [comp(c.frequency_hz * rng.uniform(0.3, 2.5)) for c in cs[: rng.integers(0, len(cs) + 1)]]
            for s, cs in REAL.items()
        }
        res = fidelity(REAL, sim)
        assert sum(m.weight for m in res.matches) == pytest.approx(1.0, abs=1e-12)
        assert 0.0 <= res.fid <= 1.0
        assert res.fid == pytest.approx(sum(m.weight * (1 - m.df) ** 2 for m in res.matches), abs=1e-12)


def test_unmatched_real_component_lowers_fid_by_its_weight():
    sim = {"slew_dp": REAL["slew_dp"][:2], "luff_piston": REAL["luff_piston"]}
    res = fidelity(REAL, sim)
    lost = [m for m in res.matches if m.f_sim_hz is None]
    assert len(lost) == 1 and lost[0].f_real_hz == 0.769 and lost[0].df == 1.0
    assert res.fid == pytest.approx(1.0 - lost[0].weight, abs=1e-12)
    # A whole signal missing from the simulation: all its weight is lost.
    res = fidelity(REAL, {"slew_dp": REAL["slew_dp"]})
    assert res.fid == pytest.approx(0.5, abs=1e-12)  # default: equal share per signal


@pytest.mark.parametrize("index", range(3))
def test_ten_percent_offset_lowers_fid_by_w_times_0p19(index):
    sim = {s: list(cs) for s, cs in REAL.items()}
    c = sim["slew_dp"][index]
    sim["slew_dp"][index] = comp(c.frequency_hz * 1.1, c.amplitude)
    res = fidelity(REAL, sim)
    w = next(m.weight for m in res.matches if m.f_real_hz == c.frequency_hz)
    assert res.fid == pytest.approx(1.0 - w * (1.0 - 0.9**2), abs=1e-12)
    # Same loss for a -10 % offset: df is symmetric in the relative error.
    sim["slew_dp"][index] = comp(c.frequency_hz * 0.9, c.amplitude)
    assert fidelity(REAL, sim).fid == pytest.approx(1.0 - w * 0.19, abs=1e-12)


def test_df_saturates_at_one():
    res = fidelity({"a": [comp(0.1)]}, {"a": [comp(0.35)]})
    assert res.matches[0].df == 1.0 and res.fid == 0.0


def test_default_weights_are_power_shares_per_signal():
    w = default_weights(REAL)
    a = np.array([c.amplitude for c in REAL["slew_dp"]]) ** 2
    assert w["slew_dp"] == pytest.approx(list(a / a.sum()))
    res = fidelity(REAL, REAL)
    per_signal = {s: sum(m.weight for m in res.matches if m.signal == s) for s in REAL}
    assert per_signal == pytest.approx({"slew_dp": 0.5, "luff_piston": 0.5})
    # The swing dominates: > 95 % of each signal's weight with these amplitudes.
    assert res.matches[0].weight > 0.95 * 0.5


def test_swing_band_gives_the_swing_its_share():
    real = {"p": [comp(0.15, 1.0), comp(2.0, 3.0)]}  # a strong hydraulic mode
    plain = default_weights(real)["p"]
    assert plain[1] > plain[0]
    banded = default_weights(real, swing_band_hz=(0.1, 0.4))["p"]
    assert banded == pytest.approx([0.8, 0.2])
    # Components on one side of the band only: the whole share goes to them.
    assert default_weights({"p": [comp(0.15), comp(0.2, 2.0)]}, swing_band_hz=(0.1, 0.4))[
        "p"
    ] == pytest.approx([0.2, 0.8])
    res = fidelity(real, {"p": [comp(0.15 * 1.1), comp(2.0)]}, swing_band_hz=(0.1, 0.4))
    assert res.fid == pytest.approx(1.0 - 0.8 * 0.19, abs=1e-12)


def test_explicit_weights_dict_and_callable():
    weights = {"slew_dp": [1.0, 1.0, 0.0], "luff_piston": [2.0, 0.0]}
    sim = shifted(REAL, 1.1)
    res = fidelity(REAL, sim, weights=weights)
    assert [m.weight for m in res.matches] == pytest.approx([0.25, 0.25, 0.0, 0.5, 0.0])
    assert res.fid == pytest.approx(0.81, abs=1e-12)
    res = fidelity(REAL, REAL, weights=lambda signal, c: 1.0 if c.frequency_hz < 0.2 else 0.0)
    assert [m.weight for m in res.matches] == pytest.approx([0.5, 0.0, 0.0, 0.5, 0.0])


def test_matching_is_one_to_one_and_maximises_fid():
    # One simulated component between a strong and a weak recorded one: it
    # pairs with the strong one, although it is nearer the weak one.
    real = {"a": [comp(0.150, 3.0), comp(0.170, 1.0)]}
    sim = {"a": [comp(0.161)]}
    res = fidelity(real, sim)
    strong, weak = res.matches
    assert strong.f_sim_hz == 0.161 and weak.f_sim_hz is None
    assert res.fid == pytest.approx(0.9 * (1 - 0.011 / 0.150) ** 2, abs=1e-12)
    # Two simulated components swapped in order are still paired correctly.
    real = {"a": [comp(0.15), comp(0.45)]}
    res = fidelity(real, {"a": [comp(0.46), comp(0.16)]})
    assert [m.f_sim_hz for m in res.matches] == [0.16, 0.46]
    # Extra simulated components do not lower FID.
    assert fidelity(real, {"a": [comp(0.15), comp(0.3), comp(0.45), comp(1.2)]}).fid == pytest.approx(1.0)


def test_matching_stays_within_a_signal():
    real = {"a": [comp(0.15)], "b": [comp(0.30)]}
    res = fidelity(real, {"a": [comp(0.30)], "b": [comp(0.15)]})
    assert res.fid == pytest.approx(0.5 * 0.0 + 0.5 * 0.25)


def test_bad_input_is_reported():
    with pytest.raises(FidelityError, match="no weight"):
        fidelity({"a": []}, {"a": [comp(0.1)]})
    with pytest.raises(FidelityError, match=r"weights\['slew_dp'\]: expected 3 weights"):
        fidelity(REAL, REAL, weights={"slew_dp": [1.0], "luff_piston": [1.0, 1.0]})
    with pytest.raises(FidelityError, match="no entry for signal 'luff_piston'"):
        fidelity(REAL, REAL, weights={"slew_dp": [1.0, 1.0, 1.0]})
    with pytest.raises(FidelityError, match="finite and >= 0"):
        fidelity(REAL, REAL, weights=lambda s, c: -1.0)
    with pytest.raises(FidelityError, match="cannot be combined"):
        fidelity(REAL, REAL, weights=lambda s, c: 1.0, swing_band_hz=(0.1, 0.4))
    with pytest.raises(FidelityError, match=r"sim\['a'\]\[0\]: frequency_hz must be positive"):
        fidelity({"a": [comp(0.1)]}, {"a": [comp(0.0)]})
    with pytest.raises(FidelityError, match="swing_band_hz must be"):
        fidelity(REAL, REAL, swing_band_hz=(0.4, 0.1))


def test_a_weak_simulated_artefact_cannot_stand_in_for_the_recorded_swing():
    """The simulated swing is 15 % off; a weak simulated component (1 % of
    the power) happens to sit on the recorded swing. It must not count as
    the swing's match: the strong one does, and FID shows the 15 %."""
    from grabtwin.spectra.components import Component

    real = {"slew_dp": [Component(0.154, 1.0, 0.01, 40.0)]}
    sim = {"slew_dp": [Component(0.178, 1.0, 0.01, 40.0), Component(0.154, 0.1, 0.01, 20.0)]}
    result = fidelity(real, sim)
    assert result.matches[0].f_sim_hz == 0.178
    assert result.fid == pytest.approx((1 - (0.178 - 0.154) / 0.154) ** 2, rel=1e-12)
