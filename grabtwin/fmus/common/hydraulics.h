/*
 * Valve-controlled two-chamber hydraulics shared by the slew and luff drive
 * FMUs: orifice law, ideal relief / anti-cavitation valves and the implicit
 * (backward Euler) pressure step.
 *
 * Integration scheme and why
 * --------------------------
 * States: spool position x and the two line (chamber) pressures p_0, p_1.
 *
 *  - Spool: dx/dt = (u - x)/tau with u held over the communication step is
 *    linear, so it is integrated exactly, x <- u + (x - u) exp(-h/tau).
 *
 *  - Pressures: C_i dp_i/dt = Q_valve_i(x, p_i) + q_act_i - q_leak_i
 *    with C_i = V_i / beta. This is stiff. Sample machine (type C, slew):
 *    C = 4.88e-3 m^3 / 7.67e8 Pa = 6.4e-12 m^3/Pa. The orifice conductance
 *    dQ/dp = K x / (2 sqrt(dp)) grows without bound as dp -> 0 (a line
 *    filling up to supply pressure); with the regularised root below it is
 *    capped at 1.25 K / sqrt(dp_lin) = 9.4e-9 m^3/(s Pa), an eigenvalue of
 *    1.5e3 1/s (datasheet example machine: 7.3e3 1/s, time constant
 *    0.14 ms). At the 1 ms communication step h * lambda is 1.5 to 7.3:
 *    explicit Euler would ring (> 1) or diverge (> 2). The relief and
 *    make-up valves, modelled as ideal (zero override, zero cracking
 *    pressure), are infinitely stiff. Backward Euler is L-stable, so it
 *    damps these modes at any step size instead of ringing (trapezoidal
 *    would ring at h * lambda >> 1), and it turns the ideal valves into a
 *    simple bound:
 *    each implicit step is a monotone box-constrained equation whose
 *    solution at a bound is the pressure held by the relief (upper) or the
 *    make-up check valve (lower) -- pressures cannot leave tank..relief.
 *    The slow modes that matter for the twin (hydraulic-mechanical
 *    resonance, 0.5-5 Hz) are resolved by sub-steps of at most
 *    HYD_MAX_SUBSTEP_S = 0.25 ms, where backward Euler's first-order error
 *    in a 3 Hz oscillation is (omega h)^2/2 = 1e-5 per sub-step in
 *    amplitude.
 *
 *  - Per chamber the implicit residual f(p) = C/h (p - p_old) - Q(p) is
 *    strictly increasing in p (C/h > 0 and every flow falls as the chamber
 *    pressure rises), so it is solved by Newton with its analytic
 *    derivative, safeguarded by bisection inside the bracket [tank,
 *    relief]: convergence is guaranteed, not hoped for. The only coupling
 *    between the chambers is the cross-port leakage g (p_0 - p_1); it is
 *    resolved by Gauss-Seidel sweeps whose contraction factor
 *    g / (C/h + g) < 1 (sample: 1.65e-12 / 2.6e-8 = 6e-5) makes them
 *    converge in two sweeps.
 */
#ifndef GRABTWIN_HYDRAULICS_H
#define GRABTWIN_HYDRAULICS_H

#include <math.h>

/* Longest internal sub-step; see the comment above. */
#define HYD_MAX_SUBSTEP_S 2.5e-4

/* Below this fraction of the valve's rated pressure drop the signed square
 * root is replaced by a cubic that keeps its value and slope at the joint
 * and has a finite slope through dp = 0. At 1 percent of rated (0.1 bar for
 * the sample valves) it only shapes the last 0.1 bar of a line filling to
 * supply or draining to tank, where the flow differs from the pure root by
 * at most 0.2 K sqrt(dp_lin) = 2 percent of the rated edge flow. */
#define HYD_DP_LIN_FRACTION 1.0e-2

#define HYD_MAX_NEWTON_ITERATIONS 100
#define HYD_MAX_SWEEPS 100

typedef struct {
    double k_orifice;  /* valve_rated_flow / sqrt(valve_rated_dp), m^3/(s sqrt(Pa)) */
    double dp_lin;     /* Pa, see HYD_DP_LIN_FRACTION */
    double p_supply;   /* Pa */
    double p_tank;     /* Pa */
    double p_relief;   /* Pa */
    double tolerance;  /* Pa, Newton step size at which a pressure counts as converged */
} hyd_circuit_t;

/* One chamber in one implicit sub-step. */
typedef struct {
    double cap_per_h;  /* V / (beta h), m^3/(Pa s) */
    double p_old;      /* Pa, at the start of the sub-step */
    double q_act;      /* m^3/s into the chamber from the actuator motion */
    double fill;       /* opening 0..1 of the metering edge supply -> chamber */
    double drain;      /* opening 0..1 of the metering edge chamber -> tank */
} hyd_chamber_t;

static hyd_circuit_t hyd_circuit(double rated_flow, double rated_dp, double p_supply,
                                 double p_tank, double p_relief)
{
    hyd_circuit_t c;
    c.k_orifice = rated_flow / sqrt(rated_dp);
    c.dp_lin = HYD_DP_LIN_FRACTION * rated_dp;
    c.p_supply = p_supply;
    c.p_tank = p_tank;
    c.p_relief = p_relief;
    c.tolerance = 1.0e-10 * (p_relief - p_tank);
    return c;
}

static double hyd_clamp(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* Signed square root, regularised as a cubic s (5 y - y^3) / 4 with
 * y = dp / dp_lin, s = sqrt(dp_lin) for |dp| < dp_lin: value and slope
 * match sqrt at |y| = 1, slope 5 / (4 s) at 0. */
static double hyd_signed_sqrt(double dp, double dp_lin, double *slope)
{
    double a = fabs(dp);
    if (a >= dp_lin) {
        double r = sqrt(a);
        *slope = 0.5 / r;
        return dp >= 0.0 ? r : -r;
    } else {
        double s = sqrt(dp_lin);
        double y = dp / dp_lin;
        *slope = (5.0 - 3.0 * y * y) / (4.0 * s);
        return s * y * (5.0 - y * y) / 4.0;
    }
}

/* Flow through the valve into the chamber at pressure p and its derivative
 * with respect to p (<= 0). */
static double hyd_valve_flow(const hyd_circuit_t *c, const hyd_chamber_t *ch, double p,
                             double *dq_dp)
{
    double s_in, s_out;
    double r_in = hyd_signed_sqrt(c->p_supply - p, c->dp_lin, &s_in);
    double r_out = hyd_signed_sqrt(p - c->p_tank, c->dp_lin, &s_out);
    *dq_dp = -c->k_orifice * (ch->fill * s_in + ch->drain * s_out);
    return c->k_orifice * (ch->fill * r_in - ch->drain * r_out);
}

/* Implicit residual of one chamber, with leakage conductance g to a
 * neighbour held at p_other. Strictly increasing in p. */
static double hyd_residual(const hyd_circuit_t *c, const hyd_chamber_t *ch, double g,
                           double p_other, double p, double *df_dp)
{
    double dq_dp;
    double q = hyd_valve_flow(c, ch, p, &dq_dp);
    *df_dp = ch->cap_per_h - dq_dp + g;
    return ch->cap_per_h * (p - ch->p_old) - q - ch->q_act + g * (p - p_other);
}

/* Solves one chamber's implicit equation on [tank, relief] from the guess
 * p_guess. A solution at a bound is the ideal relief (upper) or make-up
 * (lower) valve holding the pressure. Returns 0 on success, -1 if the
 * safeguarded iteration did not converge (only possible with non-finite
 * numbers, which the caller reports). */
static int hyd_solve_chamber(const hyd_circuit_t *c, const hyd_chamber_t *ch, double g,
                             double p_other, double p_guess, double *p_out)
{
    double lo = c->p_tank, hi = c->p_relief, df, df_bound;
    double p = p_guess < lo ? lo : (p_guess > hi ? hi : p_guess);
    double f = hyd_residual(c, ch, g, p_other, p, &df);
    int it;

    if (!isfinite(f)) {
        return -1;
    }
    if (f == 0.0) {
        *p_out = p;
        return 0;
    }
    /* f is increasing: the sign at the guess tells on which side the root
     * lies, and the far bound tells whether a valve clamps it. */
    if (f < 0.0) {
        double f_hi = hyd_residual(c, ch, g, p_other, hi, &df_bound);
        if (f_hi <= 0.0) {
            *p_out = hi;
            return 0;
        }
        lo = p;
    } else {
        double f_lo = hyd_residual(c, ch, g, p_other, lo, &df_bound);
        if (f_lo >= 0.0) {
            *p_out = lo;
            return 0;
        }
        hi = p;
    }
    for (it = 0; it < HYD_MAX_NEWTON_ITERATIONS; ++it) {
        double step = f / df;
        double p_next = p - step;
        if (fabs(step) <= c->tolerance) {
            /* Converged; the last Newton step is taken, not bisected away,
             * even where rounding puts it a hair outside the bracket. */
            *p_out = hyd_clamp(p_next, lo, hi);
            return 0;
        }
        if (!(p_next > lo && p_next < hi)) {
            p_next = 0.5 * (lo + hi); /* Newton left the bracket: bisect */
        }
        if (hi - lo <= c->tolerance) {
            *p_out = p_next;
            return 0;
        }
        p = p_next;
        f = hyd_residual(c, ch, g, p_other, p, &df);
        if (!isfinite(f)) {
            return -1;
        }
        if (f == 0.0) {
            *p_out = p;
            return 0;
        }
        if (f < 0.0) {
            lo = p;
        } else {
            hi = p;
        }
    }
    return -1;
}

/* One backward-Euler sub-step of both chambers, coupled by leakage g from
 * chamber 0 to chamber 1. p[] holds the pressures at the start of the
 * sub-step on entry (equal to ch[i].p_old) and at its end on return.
 * Returns 0 on success, -1 on a failed solve. */
static int hyd_implicit_step(const hyd_circuit_t *c, const hyd_chamber_t ch[2], double g,
                             double p[2])
{
    double p0 = p[0], p1 = p[1];
    int sweep;
    for (sweep = 0; sweep < HYD_MAX_SWEEPS; ++sweep) {
        double n0, n1;
        if (hyd_solve_chamber(c, &ch[0], g, p1, p0, &n0) != 0) {
            return -1;
        }
        if (hyd_solve_chamber(c, &ch[1], g, n0, p1, &n1) != 0) {
            return -1;
        }
        if (g == 0.0 || (fabs(n0 - p0) <= c->tolerance && fabs(n1 - p1) <= c->tolerance)) {
            p[0] = n0;
            p[1] = n1;
            return 0;
        }
        p0 = n0;
        p1 = n1;
    }
    return -1;
}

/* Metering-edge openings of a critically centred 4/3 valve: x > 0 opens
 * supply -> chamber 0 and chamber 1 -> tank, x < 0 the crossed pair. */
static void hyd_valve_edges(double spool, hyd_chamber_t *ch0, hyd_chamber_t *ch1)
{
    double pos = spool > 0.0 ? spool : 0.0;
    double neg = spool < 0.0 ? -spool : 0.0;
    ch0->fill = pos;
    ch0->drain = neg;
    ch1->fill = neg;
    ch1->drain = pos;
}

#endif /* GRABTWIN_HYDRAULICS_H */
