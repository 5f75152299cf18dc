/* The controller's law on the device: eq. (41) PID with saturation and anti-windup, the
 * eq. (42) friction compensator and the inverse-dynamics feedforward, for both joints.
 *
 * A line-for-line C transliteration of twolink_core.loop.kernel (clamp, stribeck_magnitude,
 * stribeck, pid_update, compensator, control_joint, inverse_dynamics, feedforward_volts)
 * and of twolink_core.control.controller.ArmController.update. Compiled with -ffp-contract=off and
 * without -ffast-math, every operation is the one Python performs, in the same order: on
 * the host (glibc's libm, as CPython's math) it gives the kernel's doubles bit for bit; on
 * the Cortex-M3 (soft-float, newlib's libm) only exp, sin and cos may differ in the last
 * bits (test/test_control_law.py checks both).
 *
 * Parameters travel as rows of doubles named by the enums below, the same rows and field
 * order as the kernel's *_FIELDS tuples (the test compares these enums with them).
 * Units: SI and radians; volts at the motor; the pwm output in counts of the bridge.
 */
#ifndef TL_CONTROL_H
#define TL_CONTROL_H

#include <stdint.h>
#include <string.h>

/* isfinite(x) from the exponent bits: the same answer for every double, without the two
 * soft-float comparisons (about 60 instructions) the Cortex-M3 build calls for isfinite */
static inline int tl_isfinite(double x)
{
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    return ((bits >> 52) & 0x7FFu) != 0x7FFu;
}

/* kernel.PLANT_FIELDS: the controller's model of the arm (feedforward) */
enum { TL_P_A, TL_P_B, TL_P_D, TL_P_D22, TL_P_G1, TL_P_G2, TL_P_K_TAU, TL_P_K_EMF,
       TL_P_V_STICK, TL_PLANT_FIELDS };
/* kernel.STRIBECK_FIELDS: eq. (42) per direction, in volts and rad/s */
enum { TL_FS_POS, TL_FC_POS, TL_FV_POS, TL_VS_POS, TL_FS_NEG, TL_FC_NEG, TL_FV_NEG,
       TL_VS_NEG, TL_STRIBECK_FIELDS };
/* kernel.GAIN_FIELDS: one joint's PID */
enum { TL_G_P, TL_G_I, TL_G_D, TL_G_U_CLAMP_MAX, TL_G_U_CLAMP_MIN, TL_G_ANTIWINDUP, TL_G_TRACKING_TIME,
       TL_GAIN_FIELDS };
/* kernel.CONTROL_FIELDS: the controller besides its gains and curves */
enum { TL_C_MODE, TL_C_VELOCITY_SOURCE, TL_C_DEAD_ZONE, TL_C_BAND, TL_C_VOLTS_PER_COUNT,
       TL_C_FEEDFORWARD_PER_NM, TL_CONTROL_FIELDS };
/* codes, in the order of twolink_core.control.pid.ANTI_WINDUP, control.MODES and
 * control.VELOCITY_SOURCES */
enum { TL_ANTIWINDUP_NONE, TL_ANTIWINDUP_BACK_CALCULATION,
       TL_ANTIWINDUP_CONDITIONAL_INTEGRATION };
enum { TL_MODE_PID, TL_MODE_PID_FRICTION, TL_MODE_PID_FRICTION_FEEDFORWARD };
enum { TL_SOURCE_MEASURED, TL_SOURCE_DESIRED, TL_SOURCE_HYBRID };

/* kernel.control_joint's result for one joint at one sample */
typedef struct {
    double pwm_counts, volts, p, i_term, d, friction, error, u_pid, unsat;
} tl_joint_command;

/* What the two-joint controller is tuned with (ArmController's rows). */
typedef struct {
    double ctrl[TL_CONTROL_FIELDS];
    double model[TL_PLANT_FIELDS];
    double gains[2][TL_GAIN_FIELDS];
    double comp[2][TL_STRIBECK_FIELDS];
} tl_control_config;

/* One update's command and its terms, per joint (controller/terms). */
typedef struct {
    double pwm_counts[2], volts[2], p[2], i[2], d[2], friction[2], feedforward[2], error[2];
} tl_control_output;

/* The controller: its configuration and what it remembers between samples. */
typedef struct {
    tl_control_config config;
    double i_term[2];          /* integrals, stored multiplied by Ki (V) */
    int has_output;            /* whether last holds an output */
    tl_control_output last;    /* the previous output: held on non-finite input */
} tl_controller;

double tl_clamp(double x, double lo, double hi);
/* kernel.pwm_duty: the signed integer duty the timer can make, clamped to +-limit and
 * rounded half away from zero */
double tl_pwm_duty(double pwm_counts, double limit);
double tl_stribeck(double v, const double *c);
void tl_pid_update(const double *g, double i_term, double error, double dt, double error_dot,
                   double offset, double *out, double *i_new, double *p, double *d,
                   double *unsat);
double tl_compensator(const double *c, double source, double dead_zone, double band,
                      double v_measured, double v_desired, double error);
void tl_control_joint(const double *ctrl, const double *g, const double *comp, double i_term,
                      double dt, double q_d, double qd_d, double q_meas, double qd_meas,
                      double ff_volts, tl_joint_command *out);
void tl_inverse_dynamics(const double *p, double q1, double q2, double qd1, double qd2,
                         double qdd1, double qdd2, double *tau1, double *tau2);
void tl_feedforward_volts(const double *ctrl, const double *model, double q1, double q2,
                          double qd1, double qd2, double qdd1, double qdd2, double *ff1,
                          double *ff2);

/* sizeof(tl_controller): a host binding checks its own layout against it */
unsigned long tl_controller_size(void);
/* A controller with ``config`` and a clean state (ArmController.__init__ / reset). */
void tl_controller_init(tl_controller *c, const tl_control_config *config);
/* Forget integrals and the held output (a restart, a fault). */
void tl_controller_reset(tl_controller *c);
/* Swap gains, curves and mode; the integrals are kept (bumpless gain change). */
void tl_controller_set_config(tl_controller *c, const tl_control_config *config);
/* ArmController.update: one sample from the reference (q_d, qd_d, qdd_d) and the encoder
 * (q_meas, qd_meas), dt_s since the previous sample; a non-finite input or dt <= 0 holds
 * the previous output (zeros before the first). Returns c->last. */
const tl_control_output *tl_controller_update(tl_controller *c, const double q_d[2],
                                              const double qd_d[2], const double qdd_d[2],
                                              const double q_meas[2], const double qd_meas[2],
                                              double dt_s);

#endif
