/*
 * grabtwin_luff_drive: FMI 2.0 Co-Simulation FMU of the boom luffing drive
 * (mast cylinders) of a diaphragm-wall hydraulic grab.
 *
 * Circuit: proportional 4/3 directional valve, critically centred, with a
 * first-order spool lag; supply and tank pressure; ideal relief valves from
 * each chamber line to tank and ideal anti-cavitation make-up valves from
 * tank; `cylinders` differential cylinders in parallel. No cross-port
 * leakage (a differential cylinder's piston seal is taken as tight).
 *
 *   valve edges (x > 0):  supply -> piston side, rod side -> tank
 *   orifice law:          Q = valve_rated_flow x sqrt(dp / valve_rated_dp)
 *   areas:                A_p = pi/4 d_piston^2, A_r = pi/4 (d_piston^2 - d_rod^2)
 *   chamber volumes:      V_p = line_volume + cylinders A_p stroke
 *                         V_r = line_volume + cylinders A_r (stroke_max - stroke)
 *   piston side:  V_p/beta dp_p/dt = Q_valve,p - cylinders A_p stroke_rate
 *   rod side:     V_r/beta dp_r/dt = Q_valve,r + cylinders A_r stroke_rate
 *   force:        force = cylinders (p_p A_p - p_r A_r), positive extends
 *
 * Integration: spool exactly, pressures by backward Euler in sub-steps of at
 * most 0.25 ms with a safeguarded Newton solve; the stiffness numbers and the
 * reasoning are in ../common/hydraulics.h (the luff chambers of the sample
 * machine: C = 2.79e-3 / 1.16e9 = 2.4e-12 m^3/Pa, regularised orifice
 * conductance 3.2e-9 m^3/(s Pa), eigenvalue 1.3e3 1/s). The inputs are held
 * constant over a communication step; within the step the chamber volumes
 * follow stroke + stroke_rate (t - t_n), so that the volume change and the
 * displacement flow agree.
 */
#include "fmu_base.h"
#include "hydraulics.h"

#define MODEL_GUID "{99b89766-880b-4fa2-a1ab-953bdf9c9f0c}"

/* A stroke input this far (fraction of stroke_max_m) beyond the end stops is
 * taken as rounding at the stop and clamped; farther out it is an error in
 * the master's geometry, reported instead of hidden. */
#define STROKE_SLACK_FRACTION 0.01

typedef struct {
    /* parameters: [luff_drive] datasheet keys verbatim, plus stroke_max_m and
     * the start pressures */
    int cylinders;
    double piston_diameter_m;
    double rod_diameter_m;
    double line_volume_m3;
    double bulk_modulus_pa;
    double supply_pressure_pa;
    double tank_pressure_pa;
    double relief_pressure_pa;
    double valve_rated_flow_m3_s;
    double valve_rated_dp_pa;
    double valve_time_constant_s;
    double stroke_max_m;
    double p_piston_start;
    double p_rod_start;
    /* inputs */
    double valve_cmd;
    double stroke;
    double stroke_rate;
    /* states, which are also outputs */
    double spool;
    double p_piston;
    double p_rod;
    /* outputs */
    double force;
} model_t;

/* Value references as in modelDescription.xml. */
static const fmu_var_t REAL_VARS[] = {
    REAL_PARAM(1, piston_diameter_m, RULE_POSITIVE),
    REAL_PARAM(2, rod_diameter_m, RULE_POSITIVE),
    REAL_PARAM(3, line_volume_m3, RULE_POSITIVE),
    REAL_PARAM(4, bulk_modulus_pa, RULE_POSITIVE),
    REAL_PARAM(5, supply_pressure_pa, RULE_POSITIVE),
    REAL_PARAM(6, tank_pressure_pa, RULE_NON_NEGATIVE),
    REAL_PARAM(7, relief_pressure_pa, RULE_POSITIVE),
    REAL_PARAM(8, valve_rated_flow_m3_s, RULE_POSITIVE),
    REAL_PARAM(9, valve_rated_dp_pa, RULE_POSITIVE),
    REAL_PARAM(10, valve_time_constant_s, RULE_POSITIVE),
    REAL_PARAM(11, stroke_max_m, RULE_POSITIVE),
    REAL_PARAM(12, p_piston_start, RULE_FINITE),
    REAL_PARAM(13, p_rod_start, RULE_FINITE),
    REAL_INPUT(20, valve_cmd),
    REAL_INPUT(21, stroke),
    REAL_INPUT(22, stroke_rate),
    REAL_OUTPUT(30, force),
    REAL_OUTPUT(31, p_piston),
    REAL_OUTPUT(32, p_rod),
    REAL_OUTPUT(33, spool),
};
#define N_REAL_VARS FMU_COUNT(REAL_VARS)

static const fmu_var_t INTEGER_VARS[] = {
    INTEGER_PARAM(0, cylinders, RULE_AT_LEAST_ONE),
};
#define N_INTEGER_VARS FMU_COUNT(INTEGER_VARS)

/* Start values of modelDescription.xml: the example machine of
 * spec/datasheet.md (stroke_max_m from its geometry, luff 50..80 deg),
 * chambers at tank pressure. */
static void model_set_defaults(model_t *m)
{
    m->cylinders = 2;
    m->piston_diameter_m = 0.22;
    m->rod_diameter_m = 0.15;
    m->line_volume_m3 = 4.0e-3;
    m->bulk_modulus_pa = 1.0e9;
    m->supply_pressure_pa = 3.0e7;
    m->tank_pressure_pa = 5.0e5;
    m->relief_pressure_pa = 3.2e7;
    m->valve_rated_flow_m3_s = 2.0e-3;
    m->valve_rated_dp_pa = 1.0e6;
    m->valve_time_constant_s = 0.05;
    m->stroke_max_m = 0.634;
    m->p_piston_start = 5.0e5;
    m->p_rod_start = 5.0e5;
    m->valve_cmd = 0.0;
    m->stroke = 0.0;
    m->stroke_rate = 0.0;
}

static double piston_area(const model_t *m)
{
    return 0.25 * M_PI * m->piston_diameter_m * m->piston_diameter_m;
}

static double annulus_area(const model_t *m)
{
    return 0.25 * M_PI * (m->piston_diameter_m * m->piston_diameter_m - m->rod_diameter_m * m->rod_diameter_m);
}

static void update_outputs(model_t *m)
{
    m->force = (double)m->cylinders * (m->p_piston * piston_area(m) - m->p_rod * annulus_area(m));
}

static void model_initialize(model_t *m)
{
    m->spool = 0.0; /* valve centred at start */
    m->p_piston = m->p_piston_start;
    m->p_rod = m->p_rod_start;
    update_outputs(m);
}

static int model_validate(const model_t *m, const fmu_log_t *log)
{
    static const char *const starts[] = {"p_piston_start", "p_rod_start"};
    const double values[] = {m->p_piston_start, m->p_rod_start};
    int problems = 0;
    if (!(m->rod_diameter_m < m->piston_diameter_m)) {
        fmu_log_error(log, "parameter rod_diameter_m = %g m must be smaller than piston_diameter_m = %g m "
                      "(the rod-side annulus would have no area)", m->rod_diameter_m, m->piston_diameter_m);
        ++problems;
    }
    problems += hyd_validate_pressures(log, m->supply_pressure_pa, m->tank_pressure_pa, m->relief_pressure_pa,
                                       starts, values, 2);
    return problems;
}

static int model_do_step(model_t *m, double h, const fmu_log_t *log)
{
    double n_real = ceil(h / HYD_MAX_SUBSTEP_S - 1.0e-9);
    double slack = STROKE_SLACK_FRACTION * m->stroke_max_m;
    int n, k;
    double hs, u, decay, a_p, a_r, nc, beta_h;
    double p[2], dp[2] = {0.0, 0.0};
    hyd_circuit_t circuit;
    hyd_chamber_t ch[2];

    if (n_real > 1.0e9) {
        fmu_log_error(log, "fmi2DoStep: step size %g s needs more than 1e9 internal sub-steps", h);
        return -1;
    }
    if (m->stroke < -slack || m->stroke > m->stroke_max_m + slack) {
        fmu_log_error(log, "fmi2DoStep: input stroke = %g m lies outside 0 .. stroke_max_m = %g m "
                      "(more than %g m beyond an end stop)", m->stroke, m->stroke_max_m, slack);
        return -1;
    }
    n = n_real < 1.0 ? 1 : (int)n_real;
    hs = h / n;
    u = hyd_clamp(m->valve_cmd, -1.0, 1.0); /* the lever saturates at full stroke */
    decay = exp(-hs / m->valve_time_constant_s);
    a_p = piston_area(m);
    a_r = annulus_area(m);
    nc = (double)m->cylinders;
    beta_h = m->bulk_modulus_pa * hs;
    circuit = hyd_circuit(m->valve_rated_flow_m3_s, m->valve_rated_dp_pa, m->supply_pressure_pa,
                          m->tank_pressure_pa, m->relief_pressure_pa);
    p[0] = m->p_piston;
    p[1] = m->p_rod;

    for (k = 0; k < n; ++k) {
        /* Chamber volumes at the end of the sub-step (backward Euler). */
        double s = hyd_clamp(m->stroke + m->stroke_rate * hs * (k + 1), 0.0, m->stroke_max_m);
        m->spool = u + (m->spool - u) * decay;
        ch[0].cap_per_h = (m->line_volume_m3 + nc * a_p * s) / beta_h;
        ch[0].p_old = p[0];
        ch[0].q_act = -nc * a_p * m->stroke_rate;
        ch[1].cap_per_h = (m->line_volume_m3 + nc * a_r * (m->stroke_max_m - s)) / beta_h;
        ch[1].p_old = p[1];
        ch[1].q_act = nc * a_r * m->stroke_rate;
        hyd_valve_edges(m->spool, &ch[0], &ch[1]);
        if (hyd_implicit_step(&circuit, ch, 0.0, p, dp) != 0) {
            fmu_log_error(log, "fmi2DoStep: implicit pressure step did not converge (sub-step %d of %d, "
                          "p_piston = %g Pa, p_rod = %g Pa, spool = %g, stroke_rate = %g m/s)",
                          k + 1, n, p[0], p[1], m->spool, m->stroke_rate);
            return -1;
        }
    }
    m->p_piston = p[0];
    m->p_rod = p[1];
    update_outputs(m);
    if (!(fmu_is_finite(m->p_piston) && fmu_is_finite(m->p_rod) && fmu_is_finite(m->spool) &&
          fmu_is_finite(m->force))) {
        fmu_log_error(log, "fmi2DoStep: non-finite result (p_piston = %g, p_rod = %g, spool = %g, force = %g)",
                      m->p_piston, m->p_rod, m->spool, m->force);
        return -1;
    }
    return 0;
}

#include "fmu_fmi2_cs.h"
