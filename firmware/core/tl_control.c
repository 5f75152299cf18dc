/* The controller's law on the device (see tl_control.h): each function is the kernel
 * function of the same name in twolink_core/loop/kernel.py, operation for operation. Keep
 * them so: change both, and test/test_control_law.py shows whether they still agree. */
#include "tl_control.h"

#include <math.h>
#include <string.h>

/* kernel.clamp: Python's min(hi, max(lo, x)) exactly (the first argument wins ties) */
double tl_clamp(double x, double lo, double hi)
{
    double y = x > lo ? x : lo;
    return y < hi ? y : hi;
}

double tl_pwm_duty(double pwm_counts, double limit)
{
    double x = tl_clamp(pwm_counts, -limit, limit);
    return copysign(floor(fabs(x) + 0.5), x) + 0.0;
}

/* kernel.stribeck_magnitude: g(v) = Fc + (Fs - Fc) exp(-|v|/vs) for the side of v */
static double stribeck_magnitude(double v, const double *c)
{
    if (v >= 0.0)
        return c[TL_FC_POS] + (c[TL_FS_POS] - c[TL_FC_POS]) * exp(-v / c[TL_VS_POS]);
    return c[TL_FC_NEG] + (c[TL_FS_NEG] - c[TL_FC_NEG]) * exp(v / c[TL_VS_NEG]);
}

/* kernel.stribeck: eq. (42), g(v) sign(v) + Fv v per direction; 0 at v = 0 */
double tl_stribeck(double v, const double *c)
{
    if (v > 0.0)
        return stribeck_magnitude(v, c) + c[TL_FV_POS] * v;
    if (v < 0.0)
        return -stribeck_magnitude(v, c) + c[TL_FV_NEG] * v;
    return 0.0;
}

/* kernel.pid_update: one sample of eq. (41) with saturation and anti-windup */
void tl_pid_update(const double *g, double i_term, double error, double dt, double error_dot,
                   double offset, double *out, double *i_new, double *p, double *d,
                   double *unsat)
{
    double i_candidate = i_term + g[TL_G_I] * error * dt;
    double pp = g[TL_G_P] * error;
    double dd = g[TL_G_D] * error_dot;
    double lo = g[TL_G_U_CLAMP_MIN] - offset, hi = g[TL_G_U_CLAMP_MAX] - offset;
    double u = pp + i_candidate + dd;
    double o = tl_clamp(u, lo, hi);
    if (g[TL_G_ANTIWINDUP] == TL_ANTIWINDUP_CONDITIONAL_INTEGRATION) {
        if (o != u && error * u > 0.0) {
            i_candidate = i_term;         /* saturated and pushing further: freeze */
            u = pp + i_candidate + dd;
            o = tl_clamp(u, lo, hi);
        }
    } else if (g[TL_G_ANTIWINDUP] == TL_ANTIWINDUP_BACK_CALCULATION) {
        double tt = g[TL_G_TRACKING_TIME];
        if (tl_isfinite(tt))
            i_candidate += dt * (o - u) / tt;
    }
    *out = o;
    *i_new = tl_clamp(i_candidate, g[TL_G_U_CLAMP_MIN] - g[TL_G_U_CLAMP_MAX], g[TL_G_U_CLAMP_MAX] - g[TL_G_U_CLAMP_MIN]);
    *p = pp;
    *d = dd;
    *unsat = u;
}

/* kernel.compensator: eq. (42) in volts on the measured, desired or hybrid velocity */
double tl_compensator(const double *c, double source, double dead_zone, double band,
                      double v_measured, double v_desired, double error)
{
    if (source == TL_SOURCE_MEASURED && fabs(v_measured) > dead_zone)
        return tl_stribeck(v_measured, c);
    if (source != TL_SOURCE_MEASURED && fabs(v_desired) > dead_zone)
        return tl_stribeck(v_desired, c);
    if (source == TL_SOURCE_HYBRID && error != 0.0) {
        double ramp = tl_clamp(error / band, -1.0, 1.0);
        return ramp * (ramp > 0.0 ? c[TL_FC_POS] : c[TL_FC_NEG]);
    }
    return 0.0;
}

/* kernel.control_joint: PID (derivative on the measured velocity) + compensator +
 * feedforward, clamped to the output limits */
void tl_control_joint(const double *ctrl, const double *g, const double *comp, double i_term,
                      double dt, double q_d, double qd_d, double q_meas, double qd_meas,
                      double ff_volts, tl_joint_command *out)
{
    double error = q_d - q_meas;
    double fric = 0.0;
    if (ctrl[TL_C_MODE] != TL_MODE_PID)
        fric = tl_compensator(comp, ctrl[TL_C_VELOCITY_SOURCE], ctrl[TL_C_DEAD_ZONE], ctrl[TL_C_BAND],
                              qd_meas, qd_d, error);
    double offset = fric + ff_volts;
    tl_pid_update(g, i_term, error, dt, qd_d - qd_meas, offset, &out->u_pid, &out->i_term,
                  &out->p, &out->d, &out->unsat);
    out->volts = tl_clamp(out->u_pid + offset, g[TL_G_U_CLAMP_MIN], g[TL_G_U_CLAMP_MAX]);
    out->pwm_counts = out->volts / ctrl[TL_C_VOLTS_PER_COUNT];
    out->friction = fric;
    out->error = error;
}

/* kernel.inverse_dynamics: tau = M(q) qdd + h(q, qd) + G(q), eq. (15)-(24) */
void tl_inverse_dynamics(const double *p, double q1, double q2, double qd1, double qd2,
                         double qdd1, double qdd2, double *tau1, double *tau2)
{
    double c2 = cos(q2);
    double hh = -p[TL_P_B] * sin(q2);
    double g12 = p[TL_P_G2] * cos(q1 + q2);
    double m12 = p[TL_P_D] + p[TL_P_B] * c2;
    *tau1 = (p[TL_P_A] + 2.0 * p[TL_P_B] * c2) * qdd1 + m12 * qdd2
        + hh * qd2 * qd2 + 2.0 * hh * qd1 * qd2 + p[TL_P_G1] * cos(q1) + g12;
    *tau2 = m12 * qdd1 + p[TL_P_D22] * qdd2 - hh * qd1 * qd1 + g12;
}

/* kernel.feedforward_volts: the reference's inverse dynamics in volts (0 unless the mode
 * uses it) */
void tl_feedforward_volts(const double *ctrl, const double *model, double q1, double q2,
                          double qd1, double qd2, double qdd1, double qdd2, double *ff1,
                          double *ff2)
{
    if (ctrl[TL_C_FEEDFORWARD_PER_NM] <= 0.0) {
        *ff1 = 0.0;
        *ff2 = 0.0;
        return;
    }
    double tau1, tau2;
    tl_inverse_dynamics(model, q1, q2, qd1, qd2, qdd1, qdd2, &tau1, &tau2);
    *ff1 = ctrl[TL_C_FEEDFORWARD_PER_NM] * tau1;
    *ff2 = ctrl[TL_C_FEEDFORWARD_PER_NM] * tau2;
}

unsigned long tl_controller_size(void)
{
    return (unsigned long)sizeof(tl_controller);
}

void tl_controller_init(tl_controller *c, const tl_control_config *config)
{
    memset(c, 0, sizeof *c);
    c->config = *config;
}

void tl_controller_reset(tl_controller *c)
{
    c->i_term[0] = c->i_term[1] = 0.0;
    c->has_output = 0;
}

/* Pid.set_gains: the integral is kept, limited to the new span it may take */
void tl_controller_set_config(tl_controller *c, const tl_control_config *config)
{
    c->config = *config;
    for (int j = 0; j < 2; ++j) {
        const double *g = config->gains[j];
        c->i_term[j] = tl_clamp(c->i_term[j], g[TL_G_U_CLAMP_MIN] - g[TL_G_U_CLAMP_MAX],
                                g[TL_G_U_CLAMP_MAX] - g[TL_G_U_CLAMP_MIN]);
    }
}

const tl_control_output *tl_controller_update(tl_controller *c, const double q_d[2],
                                              const double qd_d[2], const double qdd_d[2],
                                              const double q_meas[2], const double qd_meas[2],
                                              double dt_s)
{
    const tl_control_config *k = &c->config;
    int finite = tl_isfinite(dt_s);
    for (int j = 0; j < 2; ++j)
        finite = finite && tl_isfinite(q_d[j]) && tl_isfinite(qd_d[j]) && tl_isfinite(qdd_d[j])
            && tl_isfinite(q_meas[j]) && tl_isfinite(qd_meas[j]);
    if (!finite || dt_s <= 0.0) {
        if (!c->has_output) {
            memset(&c->last, 0, sizeof c->last);
            c->has_output = 1;
        }
        return &c->last;
    }
    double ff[2];
    tl_feedforward_volts(k->ctrl, k->model, q_d[0], q_d[1], qd_d[0], qd_d[1], qdd_d[0],
                         qdd_d[1], &ff[0], &ff[1]);
    for (int j = 0; j < 2; ++j) {
        tl_joint_command cmd;
        tl_control_joint(k->ctrl, k->gains[j], k->comp[j], c->i_term[j], dt_s, q_d[j],
                         qd_d[j], q_meas[j], qd_meas[j], ff[j], &cmd);
        c->i_term[j] = cmd.i_term;
        c->last.pwm_counts[j] = cmd.pwm_counts;
        c->last.volts[j] = cmd.volts;
        c->last.p[j] = cmd.p;
        c->last.i[j] = cmd.i_term;
        c->last.d[j] = cmd.d;
        c->last.friction[j] = cmd.friction;
        c->last.feedforward[j] = ff[j];
        c->last.error[j] = cmd.error;
    }
    c->has_output = 1;
    return &c->last;
}
