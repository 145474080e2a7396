"""A supplier's slew drive, packaged as an FMI 2.0 co-simulation FMU by pythonfmu
(examples/couple_supplier_fmu.py builds it; a copy of the test suite's
fixture tests/fixtures/supplier_slew.py).

Deliberately unlike our own FMU: other variable names, workshop units (bar,
litres, cm3/rev, %, deg/s, kN.m) and a linear valve (flow proportional to the
command, independent of the pressure drop), so that a mapping file has real
conversions to do. One explicit Euler update per communication step:

    n_rev   = w_carriage / 360 * i_gear                  motor speed, rev/s
    Q_motor = n_mot * Disp_ccm * 1e-3 * n_rev            l/s
    Q_valve = Kq_lps * u_valve / 100                     l/s into port A
    pA += beta_bar / V_l * (Q_valve - Q_motor) * dt      bar, clipped to [p_tank, p_sup]
    pB += beta_bar / V_l * (Q_motor - Q_valve) * dt
    T_out = n_mot * eta * i_gear * Disp_ccm*1e-6 / (2 pi) * (pA - pB)*1e5 / 1e3   kN.m
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class SupplierSlew(Fmi2Slave):
    author = "Supplier GmbH (example)"
    description = "Linear slew drive in workshop units"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.n_mot = 1
        self.Disp_ccm = 100.0
        self.i_gear = 100.0
        self.eta = 1.0
        self.V_l = 5.0
        self.beta_bar = 10000.0
        self.p_sup_bar = 300.0
        self.p_tank_bar = 0.0
        self.Kq_lps = 1.0
        self.pA0_bar = 0.0
        self.pB0_bar = 0.0
        self.u_valve = 0.0
        self.w_carriage = 0.0
        self.pA = 0.0
        self.pB = 0.0
        self.T_out = 0.0
        for name in ("n_mot",):
            self.register_variable(Integer(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in ("Disp_ccm", "i_gear", "eta", "V_l", "beta_bar", "p_sup_bar", "p_tank_bar",
                     "Kq_lps", "pA0_bar", "pB0_bar"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in ("u_valve", "w_carriage"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("T_out", "pA", "pB"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))

    def _torque(self):
        motor_nm_per_pa = self.Disp_ccm * 1e-6 / (2.0 * math.pi)
        return self.n_mot * self.eta * self.i_gear * motor_nm_per_pa * (self.pA - self.pB) * 1e5 / 1e3

    def exit_initialization_mode(self):
        if self.Disp_ccm <= 0.0 or self.V_l <= 0.0:
            self.log(f"Disp_ccm={self.Disp_ccm} and V_l={self.V_l} must be positive", status=Fmi2Status.error)
            raise ValueError("bad supplier parameters")
        self.pA = self.pA0_bar
        self.pB = self.pB0_bar
        self.T_out = self._torque()

    def do_step(self, current_time, step_size):
        n_rev = self.w_carriage / 360.0 * self.i_gear
        q_motor = self.n_mot * self.Disp_ccm * 1e-3 * n_rev
        q_valve = self.Kq_lps * self.u_valve / 100.0
        gain = self.beta_bar / self.V_l * step_size
        lo, hi = self.p_tank_bar, self.p_sup_bar
        self.pA = min(max(self.pA + gain * (q_valve - q_motor), lo), hi)
        self.pB = min(max(self.pB + gain * (q_motor - q_valve), lo), hi)
        self.T_out = self._torque()
        return True
