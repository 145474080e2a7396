/* The twin's step loop for ideal drives (grabtwin/twin/kernel.py), in C.
 *
 * Each step does, in the order and with the IEEE operations of the Python
 * loop (grabtwin.twin.core / kernel.run_python, Twin.step, forces.py,
 * controller.Pid), so that the results are bit-identical:
 *   read the joint state; the two tracking PIDs; record the rows asked for;
 *   apply a new paid-out length; efforts = drive + passive laws; one step.
 * Built with -O2 -ffp-contract=off (no FMA contraction, no fast-math), tanh
 * from the same libm as Python's math.tanh.
 *
 * No engine header is included: every engine function comes in as a pointer
 * from the library the Python module itself loaded (pybullet's extension
 * module, libmujoco), and MuJoCo's arrays as pointers into its mjData.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

/* double parameters and state (in/out), shared by both engines; D_SIGMA 0:
 * the regularised Coulomb ring */
enum {
    D_FRICTION, D_DAMPING, D_SMOOTHING, D_L0, D_K0, D_REST, D_STIFFNESS, D_CABLE,
    D_KP_S, D_KI_S, D_KD_S, D_DT_S, D_INT_S, D_G_S,
    D_KP_L, D_KI_L, D_KD_L, D_DT_L, D_INT_L, D_G_L,
    D_K_LAT, D_C_LAT, D_SIGMA, D_RING, D_RING_Q,
    D_COUNT
};

#define MAX_SCALAR 16
#define MAX_SPHERICAL 64
#define OUT_WIDTH 10

typedef struct {
    double friction, damping, smoothing, l0, k0, rest, stiffness, cable;
    double kp_s, ki_s, kd_s, dt_s, int_s, g_s, kp_l, ki_l, kd_l, dt_l, int_l, g_l;
    double k_lat, c_lat, sigma, ring, ring_q;
} params;

static void load(params *p, const double *d)
{
    p->friction = d[D_FRICTION]; p->damping = d[D_DAMPING]; p->smoothing = d[D_SMOOTHING];
    p->l0 = d[D_L0]; p->k0 = d[D_K0]; p->rest = d[D_REST]; p->stiffness = d[D_STIFFNESS]; p->cable = d[D_CABLE];
    p->kp_s = d[D_KP_S]; p->ki_s = d[D_KI_S]; p->kd_s = d[D_KD_S]; p->dt_s = d[D_DT_S]; p->int_s = d[D_INT_S];
    p->g_s = d[D_G_S];
    p->kp_l = d[D_KP_L]; p->ki_l = d[D_KI_L]; p->kd_l = d[D_KD_L]; p->dt_l = d[D_DT_L]; p->int_l = d[D_INT_L];
    p->g_l = d[D_G_L];
    p->k_lat = d[D_K_LAT]; p->c_lat = d[D_C_LAT];
    p->sigma = d[D_SIGMA]; p->ring = d[D_RING]; p->ring_q = d[D_RING_Q];
}

static void store(const params *p, double *d)
{
    d[D_REST] = p->rest; d[D_STIFFNESS] = p->stiffness; d[D_CABLE] = p->cable;
    d[D_INT_S] = p->int_s; d[D_INT_L] = p->int_l;
    d[D_RING] = p->ring; d[D_RING_Q] = p->ring_q;
}

/* controller.Pid.__call__ */
static double pid(double kp, double ki, double kd, double dt, double gravity, double *integral,
                  double q, double qd, double q_ref, double qd_ref)
{
    double e = q_ref - q;
    *integral += ki * e * dt;
    double u = kp * e + kd * (qd_ref - qd) + *integral;
    return gravity != 0.0 ? u + gravity * cos(q_ref) : u;
}

/* Twin.set_paid_out_length, applied when the length changes (as the core does) */
static void paid_out(params *p, double length)
{
    if (!isnan(length) && length != p->cable) {
        p->rest = length - p->l0;
        p->stiffness = p->k0 * p->l0 / length;
        p->cable = length;
    }
}

/* forces.dahl_friction_nm */
static double dahl(double friction, double step, double breakaway, double stiffness)
{
    if (step == 0.0)
        return friction;
    double s = step > 0.0 ? 1.0 : -1.0;
    return breakaway * s + (friction - breakaway * s) * exp(-stiffness * fabs(step) / breakaway);
}

/* Twin.step's scalar efforts (forces.slew_resistance_nm, or the sticking ring
 * of forces.dahl_friction_nm where sigma > 0, forces.rope_axial_force_n,
 * forces.boom_lateral_torque_nm where i_b >= 0) */
static void efforts(params *p, double *e, int n, int i_s, int i_l, int i_x, int i_b,
                    double tau_s, double tau_l, const double *q, const double *qd)
{
    for (int j = 0; j < n; j++)
        e[j] = 0.0;
    if (p->sigma > 0.0) {
        if (!isnan(p->ring_q))
            p->ring = dahl(p->ring, q[i_s] - p->ring_q, p->friction, p->sigma);
        p->ring_q = q[i_s];
        e[i_s] = tau_s + (-p->ring - p->damping * qd[i_s]);
    } else {
        e[i_s] = tau_s + (-p->friction * tanh(qd[i_s] / p->smoothing) - p->damping * qd[i_s]);
    }
    e[i_l] = tau_l;
    e[i_x] = -p->stiffness * (q[i_x] - p->rest);
    if (i_b >= 0)
        e[i_b] = -p->k_lat * q[i_b] - p->c_lat * qd[i_b];
}

static double *record(double *out, long count, const double *q, const double *qd, int i_s, int i_l, int i_x,
                      double tau_s, double tau_l)
{
    for (long c = 0; c < count; c++) {
        double *row = out + c * OUT_WIDTH;
        row[0] = q[i_s]; row[1] = qd[i_s]; row[2] = q[i_l]; row[3] = qd[i_l]; row[4] = q[i_x];
        row[5] = tau_s; row[6] = tau_l;
    }
    return out;
}

/* ---------------------------------------------------------------- PyBullet */

typedef void *(*fn_h_h)(void *);
typedef void *(*fn_h_hi)(void *, int);
typedef void *(*fn_h_hii)(void *, int, int);
typedef void *(*fn_h_hh)(void *, void *);
typedef int (*fn_i_hid)(void *, int, double);
typedef int (*fn_i_hipi)(void *, int, const double *, int);
typedef int (*fn_i_hi)(void *, int);
typedef int (*fn_i_hhip)(void *, void *, int, void *);
typedef int (*fn_i_h)(void *);

enum {
    B_STEP_INIT, B_SUBMIT, B_CONTROL_INIT, B_SET_FORCE, B_SET_FORCE_MULTI, B_STATE_INIT, B_STATE_FK,
    B_JOINT_STATE, B_JOINT_STATE_MULTI, B_LINK_STATE, B_STATUS_TYPE, B_COUNT
};

/* ints: body, n_scalar, n_spherical, bending, i_slew, i_luff, i_stretch, i_lateral (-1: none), grab_link,
 *       state_ok (status type of an actual-state reply),
 *       joint[n_scalar], u[n_scalar], bjoint[n_spherical], bu[n_spherical]
 * Returns the number of steps taken (n on success), or -(1 + step) on an
 * engine failure at that step. */
long grabtwin_bullet_run(void *const *fn, void *sm, const int *ints, double *dpar, const double *coef,
                         const double *refs, const int64_t *counts, double *out, long n)
{
    const int body = ints[0], ns = ints[1], nb = ints[2], bending = ints[3];
    const int i_s = ints[4], i_l = ints[5], i_x = ints[6], i_b = ints[7], grab = ints[8], state_ok = ints[9];
    const int *joint = ints + 10, *u = joint + ns, *bjoint = u + ns, *bu = bjoint + nb;
    params p;
    double q[MAX_SCALAR], qd[MAX_SCALAR], e[MAX_SCALAR], omega[3 * MAX_SPHERICAL], torque[3];
    double buf[64], link[64];
    long i;
    if (ns > MAX_SCALAR || nb > MAX_SPHERICAL)
        return -1;
    load(&p, dpar);
    for (i = 0; i < n; i++) {
        const double *r = refs + 5 * i;
        long count = counts[i];
        void *cmd = ((fn_h_hi)fn[B_STATE_INIT])(sm, body);
        void *st;
        double tau_s, tau_l;
        if (count > 0)
            ((fn_i_hi)fn[B_STATE_FK])(cmd, 1);
        st = ((fn_h_hh)fn[B_SUBMIT])(sm, cmd);
        if (st == NULL || ((fn_i_h)fn[B_STATUS_TYPE])(st) != state_ok)
            goto fail;
        for (int j = 0; j < ns; j++) {
            if (!((fn_i_hhip)fn[B_JOINT_STATE])(sm, st, joint[j], buf))
                goto fail;
            q[j] = buf[0];
            qd[j] = buf[1];
        }
        if (bending)
            for (int k = 0; k < nb; k++) {
                if (!((fn_i_hhip)fn[B_JOINT_STATE_MULTI])(sm, st, bjoint[k], buf))
                    goto fail;
                omega[3 * k] = buf[4]; omega[3 * k + 1] = buf[5]; omega[3 * k + 2] = buf[6];
            }
        tau_s = pid(p.kp_s, p.ki_s, p.kd_s, p.dt_s, p.g_s, &p.int_s, q[i_s], qd[i_s], r[0], r[1]);
        tau_l = pid(p.kp_l, p.ki_l, p.kd_l, p.dt_l, p.g_l, &p.int_l, q[i_l], qd[i_l], r[2], r[3]);
        if (count > 0) {
            if (!((fn_i_hhip)fn[B_LINK_STATE])(sm, st, grab, link))
                goto fail;
            record(out, count, q, qd, i_s, i_l, i_x, tau_s, tau_l);
            for (long c = 0; c < count; c++) {
                out[7] = link[0]; out[8] = link[1]; out[9] = link[2];
                out += OUT_WIDTH;
            }
        }
        paid_out(&p, r[4]);
        efforts(&p, e, ns, i_s, i_l, i_x, i_b, tau_s, tau_l, q, qd);
        cmd = ((fn_h_hii)fn[B_CONTROL_INIT])(sm, body, 1 /* CONTROL_MODE_TORQUE */);
        for (int j = 0; j < ns; j++)
            ((fn_i_hid)fn[B_SET_FORCE])(cmd, u[j], e[j]);
        if (((fn_h_hh)fn[B_SUBMIT])(sm, cmd) == NULL)
            goto fail;
        if (bending) {
            cmd = ((fn_h_hii)fn[B_CONTROL_INIT])(sm, body, 1);
            for (int k = 0; k < nb; k++) {
                for (int a = 0; a < 3; a++)
                    torque[a] = coef[3 * k + a] * omega[3 * k + a];
                ((fn_i_hipi)fn[B_SET_FORCE_MULTI])(cmd, bu[k], torque, 3);
            }
            if (((fn_h_hh)fn[B_SUBMIT])(sm, cmd) == NULL)
                goto fail;
        }
        if (((fn_h_hh)fn[B_SUBMIT])(sm, ((fn_h_h)fn[B_STEP_INIT])(sm)) == NULL)
            goto fail;
    }
    store(&p, dpar);
    return n;
fail:
    store(&p, dpar);
    return -(1 + i);
}

/* ------------------------------------------------------------------ MuJoCo */

typedef void (*fn_mj)(const void *, void *);

/* ints: n_scalar, n_spherical, bending, i_slew, i_luff, i_stretch, i_lateral (-1: none), grab_body,
 *       qpos_adr[n_scalar], dof_adr[n_scalar], ball_dof_adr[3 n_spherical]
 * arrays: qpos, qvel, qfrc_applied, xipos of the mjData. */
long grabtwin_mujoco_run(void *mj_step, void *mj_kinematics, const void *m, void *d, double *const *arrays, const int *ints,
                         double *dpar, const double *coef, const double *refs, const int64_t *counts,
                         double *out, long n)
{
    const int ns = ints[0], nb = ints[1], bending = ints[2];
    const int i_s = ints[3], i_l = ints[4], i_x = ints[5], i_b = ints[6], grab = ints[7];
    const int *sq = ints + 8, *sv = sq + ns, *bv = sv + ns;
    const double *qpos = arrays[0], *qvel = arrays[1];
    double *qfrc = arrays[2];
    const double *xipos = arrays[3];
    params p;
    double q[MAX_SCALAR], qd[MAX_SCALAR], e[MAX_SCALAR];
    long i;
    if (ns > MAX_SCALAR || nb > MAX_SPHERICAL)
        return -1;
    load(&p, dpar);
    for (i = 0; i < n; i++) {
        const double *r = refs + 5 * i;
        long count = counts[i];
        double tau_s, tau_l;
        for (int j = 0; j < ns; j++) {
            q[j] = qpos[sq[j]];
            qd[j] = qvel[sv[j]];
        }
        tau_s = pid(p.kp_s, p.ki_s, p.kd_s, p.dt_s, p.g_s, &p.int_s, q[i_s], qd[i_s], r[0], r[1]);
        tau_l = pid(p.kp_l, p.ki_l, p.kd_l, p.dt_l, p.g_l, &p.int_l, q[i_l], qd[i_l], r[2], r[3]);
        if (count > 0) {
            /* the body poses of this state (mj_step leaves them one step
             * behind; Python's link_com does the same) */
            ((fn_mj)mj_kinematics)(m, d);
            record(out, count, q, qd, i_s, i_l, i_x, tau_s, tau_l);
            for (long c = 0; c < count; c++) {
                out[7] = xipos[3 * grab]; out[8] = xipos[3 * grab + 1]; out[9] = xipos[3 * grab + 2];
                out += OUT_WIDTH;
            }
        }
        paid_out(&p, r[4]);
        efforts(&p, e, ns, i_s, i_l, i_x, i_b, tau_s, tau_l, q, qd);
        for (int j = 0; j < ns; j++)
            qfrc[sv[j]] = e[j];
        if (bending)
            for (int k = 0; k < 3 * nb; k++)
                qfrc[bv[k]] = coef[k] * qvel[bv[k]];
        ((fn_mj)mj_step)(m, d);
    }
    store(&p, dpar);
    return n;
}
