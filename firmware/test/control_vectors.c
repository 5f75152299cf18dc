/* Runs the device's control law (tl_control.c) over a file of inputs and prints every
 * output, for test/test_control_law.py to compare with the Python kernel: on the host and,
 * cross-compiled, on the Cortex-M3 under QEMU (semihosting carries the file and stdout).
 *
 * usage: control_vectors FILE [--cycles]
 * FILE, one record a line, every double as the 16 hex digits of its IEEE-754 bits:
 *   config  ctrl[6] model[9] gains1[7] gains2[7] comp1[8] comp2[8]   (a controller afresh)
 *   set     (the same fields)         (tl_controller_set_config: integrals kept)
 *   reset                             (tl_controller_reset)
 *   sample  q_d[2] qd_d[2] qdd_d[2] q_meas[2] qd_meas[2] dt
 * prints for every sample: out pwm[2] volts[2] p[2] i[2] d[2] friction[2] ff[2] error[2].
 * --cycles (Cortex-M3 under qemu -icount shift=0: one instruction, one virtual ns) prints
 * instead, per sample, the instructions of tl_controller_update counted by SysTick, which
 * runs on the 25 MHz processor clock of mps2-an385: a count is 40 instructions. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tl_control.h"

#define CONFIG_DOUBLES (TL_CONTROL_FIELDS + TL_PLANT_FIELDS + 2 * TL_GAIN_FIELDS \
                        + 2 * TL_STRIBECK_FIELDS)
#define SAMPLE_DOUBLES 11

static int read_doubles(char *rest, double *out, int n)
{
    for (int i = 0; i < n; ++i) {
        char *end;
        uint64_t bits = strtoull(rest, &end, 16);
        if (end == rest)
            return -1;
        memcpy(&out[i], &bits, sizeof bits);
        rest = end;
    }
    return 0;
}

static void print_doubles(const double *v, int n)
{
    for (int i = 0; i < n; ++i) {
        uint64_t bits;
        memcpy(&bits, &v[i], sizeof bits);
        printf(" %08lx%08lx", (unsigned long)(bits >> 32), (unsigned long)(bits & 0xffffffffu));
    }
}

static void unpack_config(const double *v, tl_control_config *k)
{
    memcpy(k->ctrl, v, sizeof k->ctrl);
    v += TL_CONTROL_FIELDS;
    memcpy(k->model, v, sizeof k->model);
    v += TL_PLANT_FIELDS;
    memcpy(k->gains[0], v, sizeof k->gains[0]);
    v += TL_GAIN_FIELDS;
    memcpy(k->gains[1], v, sizeof k->gains[1]);
    v += TL_GAIN_FIELDS;
    memcpy(k->comp[0], v, sizeof k->comp[0]);
    v += TL_STRIBECK_FIELDS;
    memcpy(k->comp[1], v, sizeof k->comp[1]);
}

#if defined(__arm__)
/* SysTick of the Cortex-M3 (ARMv7-M SYST_CSR, SYST_RVR, SYST_CVR) */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
static void systick_start(void)
{
    SYST_RVR = 0x00FFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = 0x5u;                    /* enable, processor clock, no interrupt */
}
static uint32_t systick_now(void) { return SYST_CVR; }
#else
static void systick_start(void) {}
static uint32_t systick_now(void) { return 0u; }
#endif

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: control_vectors FILE [--cycles]\n");
        return 2;
    }
    int cycles = argc > 2 && strcmp(argv[2], "--cycles") == 0;
    FILE *f = fopen(argv[1], "r");
    if (f == NULL) {
        fprintf(stderr, "control_vectors: cannot open %s\n", argv[1]);
        return 2;
    }
    static char line[4096];
    static tl_controller ctl;
    tl_control_config config;
    double v[CONFIG_DOUBLES];
    int have = 0;
    long lineno = 0;
    if (cycles)
        systick_start();
    while (fgets(line, sizeof line, f) != NULL) {
        ++lineno;
        if (strncmp(line, "config", 6) == 0 || strncmp(line, "set", 3) == 0) {
            int fresh = line[0] == 'c';
            if (read_doubles(line + (fresh ? 6 : 3), v, CONFIG_DOUBLES) != 0)
                goto bad;
            unpack_config(v, &config);
            if (fresh)
                tl_controller_init(&ctl, &config);
            else
                tl_controller_set_config(&ctl, &config);
            have = 1;
        } else if (strncmp(line, "reset", 5) == 0 && have) {
            tl_controller_reset(&ctl);
        } else if (strncmp(line, "sample", 6) == 0 && have) {
            if (read_doubles(line + 6, v, SAMPLE_DOUBLES) != 0)
                goto bad;
            uint32_t before = systick_now();
            const tl_control_output *o = tl_controller_update(&ctl, &v[0], &v[2], &v[4],
                                                              &v[6], &v[8], v[10]);
            uint32_t after = systick_now();
            if (cycles) {
                /* SysTick counts down; 40 instructions a count (see above) */
                printf("instructions %lu\n", (unsigned long)(((before - after) & 0xFFFFFFu) * 40u));
                continue;
            }
            printf("out");
            print_doubles(o->pwm_counts, 2);
            print_doubles(o->volts, 2);
            print_doubles(o->p, 2);
            print_doubles(o->i, 2);
            print_doubles(o->d, 2);
            print_doubles(o->friction, 2);
            print_doubles(o->feedforward, 2);
            print_doubles(o->error, 2);
            printf("\n");
        } else {
            goto bad;
        }
    }
    fclose(f);
    return 0;
bad:
    fprintf(stderr, "control_vectors: %s:%ld: bad record\n", argv[1], lineno);
    return 2;
}
