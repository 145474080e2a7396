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
 *    0.14 ms). At a 1 ms communication step h * lambda is 1.5 to 7.3 (at
 *    the twin's default 2 ms, twice that): explicit Euler would ring (> 1)
 *    or diverge (> 2). The relief and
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
 *    converge in one or two sweeps, with an error bound that says when to
 *    stop.
 */
#ifndef GRABTWIN_HYDRAULICS_H
#define GRABTWIN_HYDRAULICS_H

#include <math.h>

#include "fmu_base.h"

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
    double tolerance;  /* Pa, distance from the solution at which a pressure counts as converged */
    double curvature;  /* 1 / Pa^1.5, bound on |d^2/dp^2| of the regularised root (see hyd_signed_sqrt) */
} hyd_circuit_t;

/* One chamber in one implicit sub-step. */
typedef struct {
    double cap_per_h;  /* V / (beta h), m^3/(Pa s) */
    double p_old;      /* Pa, at the start of the sub-step */
    double q_act;      /* m^3/s into the chamber from the actuator motion */
    double fill;       /* opening 0..1 of the metering edge supply -> chamber */
    double drain;      /* opening 0..1 of the metering edge chamber -> tank */
} hyd_chamber_t;

/* The parameter rules every valve circuit shares: supply and relief above
 * tank, and each start pressure where the relief and make-up valves can hold
 * it (only checked once the bounds themselves are sound). `starts` names
 * `n` start-pressure parameters, `values` their values. Returns the number
 * of problems, each logged by parameter name. */
static int hyd_validate_pressures(const fmu_log_t *log, double p_supply, double p_tank, double p_relief,
                                  const char *const *starts, const double *values, int n)
{
    int problems = 0, i;
    if (!(p_supply > p_tank)) {
        fmu_log_error(log, "parameter supply_pressure_pa = %g Pa must exceed tank_pressure_pa = %g Pa",
                      p_supply, p_tank);
        ++problems;
    }
    if (!(p_relief > p_tank)) {
        fmu_log_error(log, "parameter relief_pressure_pa = %g Pa must exceed tank_pressure_pa = %g Pa",
                      p_relief, p_tank);
        ++problems;
    }
    if (problems > 0) {
        return problems;
    }
    for (i = 0; i < n; ++i) {
        if (values[i] < p_tank || values[i] > p_relief) {
            fmu_log_error(log, "parameter %s = %g Pa lies outside tank_pressure_pa .. relief_pressure_pa "
                          "= %g .. %g Pa, which the relief and make-up valves cannot leave",
                          starts[i], values[i], p_tank, p_relief);
            ++problems;
        }
    }
    return problems;
}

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
    /* |r''| is 1/(4 dp^1.5) <= 1/(4 dp_lin^1.5) on the root and at most
     * 1.5/dp_lin^1.5 on the cubic, s (-6 y) / (4 dp_lin^2). */
    c.curvature = 1.5 / (c.dp_lin * sqrt(c.dp_lin));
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
 * with respect to p (<= 0). A critically centred spool opens at most one
 * edge per chamber, so a closed edge is skipped rather than weighted by 0:
 * that halves the square roots of the implicit solve. */
static double hyd_valve_flow(const hyd_circuit_t *c, const hyd_chamber_t *ch, double p,
                             double *dq_dp)
{
    double q = 0.0, slope = 0.0, s;
    if (ch->fill != 0.0) {
        q += ch->fill * hyd_signed_sqrt(c->p_supply - p, c->dp_lin, &s);
        slope += ch->fill * s;
    }
    if (ch->drain != 0.0) {
        q -= ch->drain * hyd_signed_sqrt(p - c->p_tank, c->dp_lin, &s);
        slope += ch->drain * s;
    }
    *dq_dp = -c->k_orifice * slope;
    return c->k_orifice * q;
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
 * numbers, which the caller reports).
 *
 * The bracket starts as [tank, relief] with neither end evaluated: a bound
 * is only evaluated when Newton heads past it, which is rare (a valve
 * holding the pressure) and then decides at once whether the valve holds.
 * Since df/dp >= C/h > 0 and is bounded, Newton's steps towards a bound
 * that holds stay finite, so that decision is always reached.
 *
 * Stopping: with m = C/h + g <= f' and M >= |f''| (the orifice curvature),
 * the distance of p from the root is at most |f(p)| / m, and a Newton step
 * from p lands within (M / 2m) (|f(p)| / m)^2 of it. The step is taken
 * without evaluating f again once that bound is below the tolerance: from
 * the previous sub-step's extrapolation (a few pascal off) that is the
 * first step, so most solves cost one evaluation. */
static int hyd_solve_chamber(const hyd_circuit_t *c, const hyd_chamber_t *ch, double g,
                             double p_other, double p_guess, double *p_out)
{
    double lo = c->p_tank, hi = c->p_relief, df, df_bound;
    int lo_bracketed = 0, hi_bracketed = 0; /* f(lo) < 0, f(hi) > 0 established */
    double p = hyd_clamp(p_guess, lo, hi);
    double f = hyd_residual(c, ch, g, p_other, p, &df);
    double m = ch->cap_per_h + g;
    double newton_error = c->k_orifice * (ch->fill + ch->drain) * c->curvature / (2.0 * m);
    int it;

    for (it = 0; it < HYD_MAX_NEWTON_ITERATIONS; ++it) {
        double step, p_next;
        if (!isfinite(f)) {
            return -1;
        }
        /* f is increasing: its sign tells on which side the root lies. */
        if (f == 0.0 || (f < 0.0 && p == c->p_relief) || (f > 0.0 && p == c->p_tank)) {
            *p_out = p;
            return 0;
        }
        if (f < 0.0) {
            lo = p;
            lo_bracketed = 1;
        } else {
            hi = p;
            hi_bracketed = 1;
        }
        step = f / df;
        p_next = p - step;
        if (fabs(step) <= c->tolerance || newton_error * (f / m) * (f / m) <= c->tolerance) {
            /* Converged; the last Newton step is taken, not bisected away,
             * even where rounding puts it a hair outside the bracket. */
            *p_out = hyd_clamp(p_next, lo, hi);
            return 0;
        }
        if (p_next >= hi) {
            if (!hi_bracketed) {
                if (hyd_residual(c, ch, g, p_other, hi, &df_bound) <= 0.0) {
                    *p_out = hi; /* the relief valve holds */
                    return 0;
                }
                hi_bracketed = 1;
            }
            p_next = 0.5 * (lo + hi); /* Newton left the bracket: bisect */
        } else if (p_next <= lo) {
            if (!lo_bracketed) {
                if (hyd_residual(c, ch, g, p_other, lo, &df_bound) >= 0.0) {
                    *p_out = lo; /* the make-up valve holds */
                    return 0;
                }
                lo_bracketed = 1;
            }
            p_next = 0.5 * (lo + hi);
        }
        if (lo_bracketed && hi_bracketed && hi - lo <= c->tolerance) {
            *p_out = p_next;
            return 0;
        }
        p = p_next;
        f = hyd_residual(c, ch, g, p_other, p, &df);
    }
    return -1;
}

/* One backward-Euler sub-step of both chambers, coupled by leakage g from
 * chamber 0 to chamber 1. p[] holds the pressures at the start of the
 * sub-step on entry (equal to ch[i].p_old) and at its end on return.
 * dp[] holds the change over the previous sub-step (zeros for the first of
 * a communication step) and is updated: repeating it is the starting guess,
 * within a few pascal of the solution on smooth pressure histories, so
 * Newton starts where it would otherwise arrive after one step. Returns 0
 * on success, -1 on a failed solve.
 *
 * Stopping rule: chamber i's solution moves by at most
 * c_i = g / (C_i/h + g) times any change of the other pressure (df_i/dp_i
 * >= C_i/h + g, df_i/dp_other = -g; clamping to a bound only shrinks
 * moves). A sweep solves chamber 0 against the value p_1 it assumes for
 * the other pressure, then chamber 1 against the new n_0; the true p_1*
 * then lies within |n_1 - p_1| / (1 - c_0 c_1) of p_1, so n_0 is within
 * c_0 |n_1 - p_1| / (1 - c_0 c_1) of its solution, and n_1 within c_1 times
 * that. The sweeps stop as soon as that bound is below the tolerance:
 * usually after the first, as the guess is close. */
static int hyd_implicit_step(const hyd_circuit_t *c, const hyd_chamber_t ch[2], double g,
                             double p[2], double dp[2])
{
    double p0 = p[0] + dp[0], p1 = p[1] + dp[1];
    double c0 = g / (ch[0].cap_per_h + g), c1 = g / (ch[1].cap_per_h + g);
    double limit = c->tolerance * (1.0 - c0 * c1);
    int sweep;
    for (sweep = 0; sweep < HYD_MAX_SWEEPS; ++sweep) {
        double n0, n1;
        if (hyd_solve_chamber(c, &ch[0], g, p1, p0, &n0) != 0) {
            return -1;
        }
        if (hyd_solve_chamber(c, &ch[1], g, n0, p1, &n1) != 0) {
            return -1;
        }
        if (c0 * fabs(n1 - p1) <= limit) {
            dp[0] = n0 - p[0];
            dp[1] = n1 - p[1];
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
