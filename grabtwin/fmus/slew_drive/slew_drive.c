/*
 * grabtwin_slew_drive: FMI 2.0 Co-Simulation FMU of the upper-carriage slew
 * drive of a diaphragm-wall hydraulic grab.
 *
 * Circuit: proportional 4/3 directional valve, critically centred, with a
 * first-order spool lag; supply and tank pressure; line A and line B, each of
 * volume line_volume_m3 with effective bulk modulus; ideal relief valves from
 * each line to tank and ideal anti-cavitation make-up valves from tank into
 * each line; cross-port leakage; `motors` hydraulic motors in parallel
 * driving the slew ring through gear_ratio.
 *
 *   valve edges (x > 0):  supply -> A, B -> tank; x < 0 the crossed pair
 *   orifice law:          Q = valve_rated_flow x sqrt(dp / valve_rated_dp)
 *   motor flow:           Q_A,out = Q_B,in = D_m omega,
 *                         D_m = motors motor_displacement_m3 gear_ratio / (2 pi)
 *   carriage torque:      torque = D_m mech_efficiency (p_a - p_b)
 *   line A:  V/beta dp_a/dt = Q_valve,A - D_m omega - leakage (p_a - p_b)
 *   line B:  V/beta dp_b/dt = Q_valve,B + D_m omega + leakage (p_a - p_b)
 *
 * mech_efficiency scales the torque in both directions of power flow (the
 * simple form the twin uses when the FMUs are off); the flow side is
 * lossless apart from the cross-port leakage.
 *
 * Integration: spool exactly, pressures by backward Euler in sub-steps of at
 * most 0.25 ms with a safeguarded Newton solve; the stiffness numbers and the
 * reasoning are in ../common/hydraulics.h. The inputs valve_cmd and omega are
 * held constant over a communication step (the co-simulation contract).
 */
#include "fmu_base.h"
#include "hydraulics.h"

#define MODEL_GUID "{baa0ebc3-1328-4c60-8200-f899d1601888}"

typedef struct {
    /* parameters: the [slew_drive] datasheet keys, verbatim */
    int motors;
    double motor_displacement_m3;
    double gear_ratio;
    double mech_efficiency;
    double line_volume_m3;
    double bulk_modulus_pa;
    double leakage_m3_s_pa;
    double supply_pressure_pa;
    double tank_pressure_pa;
    double relief_pressure_pa;
    double valve_rated_flow_m3_s;
    double valve_rated_dp_pa;
    double valve_time_constant_s;
    double p_a_start;
    double p_b_start;
    /* inputs */
    double valve_cmd;
    double omega;
    /* states, which are also outputs */
    double spool;
    double p_a;
    double p_b;
    /* outputs */
    double torque;
} model_t;

/* Value references as in modelDescription.xml. */
static const fmu_var_t REAL_VARS[] = {
    REAL_PARAM(1, motor_displacement_m3, RULE_POSITIVE),
    REAL_PARAM(2, gear_ratio, RULE_POSITIVE),
    REAL_PARAM(3, mech_efficiency, RULE_FRACTION),
    REAL_PARAM(4, line_volume_m3, RULE_POSITIVE),
    REAL_PARAM(5, bulk_modulus_pa, RULE_POSITIVE),
    REAL_PARAM(6, leakage_m3_s_pa, RULE_NON_NEGATIVE),
    REAL_PARAM(7, supply_pressure_pa, RULE_POSITIVE),
    REAL_PARAM(8, tank_pressure_pa, RULE_NON_NEGATIVE),
    REAL_PARAM(9, relief_pressure_pa, RULE_POSITIVE),
    REAL_PARAM(10, valve_rated_flow_m3_s, RULE_POSITIVE),
    REAL_PARAM(11, valve_rated_dp_pa, RULE_POSITIVE),
    REAL_PARAM(12, valve_time_constant_s, RULE_POSITIVE),
    REAL_PARAM(13, p_a_start, RULE_FINITE),
    REAL_PARAM(14, p_b_start, RULE_FINITE),
    REAL_INPUT(20, valve_cmd),
    REAL_INPUT(21, omega),
    REAL_OUTPUT(30, torque),
    REAL_OUTPUT(31, p_a),
    REAL_OUTPUT(32, p_b),
    REAL_OUTPUT(33, spool),
};
#define N_REAL_VARS FMU_COUNT(REAL_VARS)

static const fmu_var_t INTEGER_VARS[] = {
    INTEGER_PARAM(0, motors, RULE_AT_LEAST_ONE),
};
#define N_INTEGER_VARS FMU_COUNT(INTEGER_VARS)

/* Start values of modelDescription.xml: the example machine of
 * spec/datasheet.md, lines at tank pressure. */
static void model_set_defaults(model_t *m)
{
    m->motors = 2;
    m->motor_displacement_m3 = 1.8e-4;
    m->gear_ratio = 190.0;
    m->mech_efficiency = 0.92;
    m->line_volume_m3 = 6.0e-3;
    m->bulk_modulus_pa = 1.0e9;
    m->leakage_m3_s_pa = 2.0e-12;
    m->supply_pressure_pa = 3.0e7;
    m->tank_pressure_pa = 5.0e5;
    m->relief_pressure_pa = 3.2e7;
    m->valve_rated_flow_m3_s = 3.5e-3;
    m->valve_rated_dp_pa = 1.0e6;
    m->valve_time_constant_s = 0.05;
    m->p_a_start = 5.0e5;
    m->p_b_start = 5.0e5;
    m->valve_cmd = 0.0;
    m->omega = 0.0;
}

/* Displacement per radian of carriage rotation, m^3/rad. */
static double displacement_per_rad(const model_t *m)
{
    return (double)m->motors * m->motor_displacement_m3 * m->gear_ratio / (2.0 * M_PI);
}

static void update_outputs(model_t *m)
{
    m->torque = displacement_per_rad(m) * m->mech_efficiency * (m->p_a - m->p_b);
}

static void model_initialize(model_t *m)
{
    m->spool = 0.0; /* valve centred at start */
    m->p_a = m->p_a_start;
    m->p_b = m->p_b_start;
    update_outputs(m);
}

static int model_validate(const model_t *m, const fmu_log_t *log)
{
    static const char *const starts[] = {"p_a_start", "p_b_start"};
    const double values[] = {m->p_a_start, m->p_b_start};
    return hyd_validate_pressures(log, m->supply_pressure_pa, m->tank_pressure_pa, m->relief_pressure_pa,
                                  starts, values, 2);
}

static int model_do_step(model_t *m, double h, const fmu_log_t *log)
{
    double n_real = ceil(h / HYD_MAX_SUBSTEP_S - 1.0e-9);
    int n, k;
    double hs, u, decay, q_motor, cap_per_h;
    double p[2], dp[2] = {0.0, 0.0};
    hyd_circuit_t circuit;
    hyd_chamber_t ch[2];

    if (n_real > 1.0e9) {
        fmu_log_error(log, "fmi2DoStep: step size %g s needs more than 1e9 internal sub-steps", h);
        return -1;
    }
    n = n_real < 1.0 ? 1 : (int)n_real;
    hs = h / n;
    /* The lever saturates at full stroke; a controller may ask for more. */
    u = hyd_clamp(m->valve_cmd, -1.0, 1.0);
    decay = exp(-hs / m->valve_time_constant_s);
    q_motor = displacement_per_rad(m) * m->omega;
    cap_per_h = m->line_volume_m3 / (m->bulk_modulus_pa * hs);
    circuit = hyd_circuit(m->valve_rated_flow_m3_s, m->valve_rated_dp_pa, m->supply_pressure_pa,
                          m->tank_pressure_pa, m->relief_pressure_pa);
    p[0] = m->p_a;
    p[1] = m->p_b;

    for (k = 0; k < n; ++k) {
        m->spool = u + (m->spool - u) * decay;
        ch[0].cap_per_h = cap_per_h;
        ch[0].p_old = p[0];
        ch[0].q_act = -q_motor;
        ch[1].cap_per_h = cap_per_h;
        ch[1].p_old = p[1];
        ch[1].q_act = q_motor;
        hyd_valve_edges(m->spool, &ch[0], &ch[1]);
        if (hyd_implicit_step(&circuit, ch, m->leakage_m3_s_pa, p, dp) != 0) {
            fmu_log_error(log, "fmi2DoStep: implicit pressure step did not converge (sub-step %d of %d, "
                          "p_a = %g Pa, p_b = %g Pa, spool = %g, omega = %g rad/s)",
                          k + 1, n, p[0], p[1], m->spool, m->omega);
            return -1;
        }
    }
    m->p_a = p[0];
    m->p_b = p[1];
    update_outputs(m);
    if (!(fmu_is_finite(m->p_a) && fmu_is_finite(m->p_b) && fmu_is_finite(m->spool) &&
          fmu_is_finite(m->torque))) {
        fmu_log_error(log, "fmi2DoStep: non-finite result (p_a = %g, p_b = %g, spool = %g, torque = %g)",
                      m->p_a, m->p_b, m->spool, m->torque);
        return -1;
    }
    return 0;
}

#include "fmu_fmi2_cs.h"
