/*
 * smo_replay.c -- example integrator: replay a recorded CSV file through the observer with the
 * bundle's fault policy (smo_update) and print what happens.
 *
 * Usage: smo_replay [--raw] FILE.csv [T_TRANSIENT]
 *
 * FILE.csv: one header line, then one row per sample (fixed sample time SMO_DT):
 *   t, u_prev, u, y~(1), ..., y~(SMO_P)
 * with u_prev the input u_{i-1} as received, u the input u_i of car i and y~ the measurements
 * in y~ order (SMO_Y_NAMES, units SMO_Y_UNITS).  Any field may be NaN (a missing value); a row
 * always stands for one sample period.  The policy (README "Fault policy"): the observer starts
 * at the first usable row (smo_init_from_measurement, a trust point); every later row goes to
 * smo_update, which bridges NaN or implausible samples, turns gaps into trust points and holds
 * the alarm for the proven transient.  --raw replays with smo_step instead (the paper's detector,
 * unusable rows skipped, T_TRANSIENT overriding the raw alarm transient); it is there to compare.
 *
 * Prints one line per alarm onset and end, per gap and per trust point, then a summary; exit
 * status 0 on success, 1 on a read or observer error (the message names the line), 2 on bad usage.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "smo_api.h"

#define LINE_MAX_LEN 4096
#define NCOL (1 + SMO_NU + SMO_P)

static int parse_row(char *line, double v[NCOL]) {
    char *p = line, *end;
    int i;
    for (i = 0; i < NCOL; ++i) {
        while (*p == ' ' || *p == '\t') ++p;
        v[i] = strtod(p, &end); /* accepts nan, NaN, inf */
        if (end == p) return 0;
        p = end;
        while (*p == ' ' || *p == '\t') ++p;
        if (i < NCOL - 1) {
            if (*p != ',') return 0;
            ++p;
        }
    }
    while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') ++p;
    return *p == '\0';
}

static void print_channels(int mask) {
    static const char *const names[SMO_P] = SMO_Y_CHANNEL_NAMES;
    int j, first = 1;
    for (j = 0; j < SMO_P; ++j) {
        if (mask & (1 << j)) {
            printf("%s%s", first ? "" : ",", names[j]);
            first = 0;
        }
    }
#if SMO_RESIDUALS /* residual hook: the residuals' bits by name */
    {
        static const char *const rnames[SMO_RES_N] = SMO_RES_NAMES;
        for (j = 0; j < SMO_RES_N; ++j) {
            if (mask & SMO_ALARM_RES(j)) {
                printf("%sresidual_%s", first ? "" : ",", rnames[j]);
                first = 0;
            }
        }
    }
#endif
}

int main(int argc, char **argv) {
    char line[LINE_MAX_LEN];
    double v[NCOL];
    smo_config cfg;
    smo_state st;
    smo_output out;
    FILE *fp;
    const char *file;
    long lineno = 1, n = 0, n_alarm = 0, n_unusable = 0, n_trust = 0, gap_start = -1, gap_len = 0;
    int rc, prev_mask = 0, j, raw = 0, started = 0, a0 = 1;
    double first_alarm = -1.0, t_last = 0.0;

    memset(&out, 0, sizeof out);
    memset(&st, 0, sizeof st);
    if (argc > 1 && strcmp(argv[1], "--raw") == 0) {
        raw = 1;
        a0 = 2;
    }
    if (argc - a0 < 1 || argc - a0 > 2) {
        fprintf(stderr, "usage: %s [--raw] FILE.csv [T_TRANSIENT]\n", argv[0]);
        return 2;
    }
    file = argv[a0];
    smo_default_config(&cfg);
    if (argc - a0 == 2) {
        char *end;
        cfg.t_transient = strtod(argv[a0 + 1], &end);
        if (end == argv[a0 + 1] || *end != '\0' || smo_check_config(&cfg) != SMO_OK) {
            fprintf(stderr, "%s: T_TRANSIENT must be a finite number >= 0 s; got '%s'\n", argv[0], argv[a0 + 1]);
            return 2;
        }
    }
    fp = fopen(file, "r");
    if (!fp) {
        fprintf(stderr, "%s: cannot open '%s'\n", argv[0], file);
        return 1;
    }
    if (!fgets(line, sizeof line, fp)) {
        fprintf(stderr, "%s: '%s' is empty (expected a header line)\n", argv[0], file);
        fclose(fp);
        return 1;
    }
    printf("smo_replay: design %s, h = %d, dt = %g s, method %s, %s\n", SMO_ORDER, SMO_H, SMO_DT, SMO_METHOD,
           raw ? "raw smo_step (unusable rows skipped)" : "fault policy smo_update");
    if (!raw) {
        printf("policy: window %d samples, hold %d, short gap <= %d (reach %d); the raw transient %g s is unused\n",
               cfg.n_window, cfg.n_hold, cfg.n_short, cfg.n_reach, cfg.t_transient);
    } else {
        printf("raw: alarm transient %g s\n", cfg.t_transient);
    }
    while (fgets(line, sizeof line, fp)) {
        ++lineno;
        if (!parse_row(line, v)) {
            fprintf(stderr, "%s: line %ld: expected %d comma-separated numbers (nan allowed)\n", argv[0], lineno, NCOL);
            fclose(fp);
            return 1;
        }
        if (!started) {
            rc = smo_init_from_measurement(&st, &cfg, v + 1 + SMO_NU);
            if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE) {
                ++n_unusable;
                continue; /* wait for the first usable row */
            }
            if (rc != SMO_OK) {
                fprintf(stderr, "%s: line %ld: init failed: %s\n", argv[0], lineno, smo_strerror(rc));
                fclose(fp);
                return 1;
            }
            started = 1;
            ++n_trust;
            if (!raw) printf("t=%.6f  trust point (start)\n", v[0]);
        }
        if (raw) {
            rc = smo_step(&st, v + 1, v + 1 + SMO_NU, &out);
            if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE) {
                printf("t=%.6f  sample skipped: %s\n", v[0], smo_strerror(rc));
                ++n_unusable;
                continue;
            }
        } else {
            rc = smo_update(&st, v + 1, v + 1 + SMO_NU, &out);
        }
        if (rc != SMO_OK) {
            fprintf(stderr, "%s: line %ld: %s\n", argv[0], lineno, smo_strerror(rc));
            fclose(fp);
            return 1;
        }
        ++n;
        t_last = out.t;
        if (out.events & SMO_EVENT_UNUSABLE) {
            ++n_unusable;
            if (gap_start < 0) gap_start = lineno;
            ++gap_len;
        } else if (gap_start >= 0) {
            printf("t=%.6f  gap of %ld unusable sample%s ended\n", out.t, gap_len, gap_len == 1 ? "" : "s");
            gap_start = -1;
            gap_len = 0;
        }
        if (out.events & SMO_EVENT_TRUST_POINT) {
            ++n_trust;
            printf("t=%.6f  trust point: re-initialised from this sample%s\n", out.t,
                   (out.events & SMO_EVENT_NUMERIC) ? " (numeric fault)" : "");
        }
        if (out.events & SMO_EVENT_REARMED) printf("t=%.6f  re-armed (thresholds restart at +-rho)\n", out.t);
        if (out.alarm) {
            ++n_alarm;
            if (first_alarm < 0) first_alarm = out.t;
        }
        if (out.alarm_mask != prev_mask) {
            if (out.alarm_mask) {
                printf("t=%.6f  ALARM on channels ", out.t);
                print_channels(out.alarm_mask);
                printf("  nu_fil=[");
                for (j = 0; j < SMO_P; ++j) printf("%s%.4g", j ? " " : "", out.nu_fil[j]);
                printf("]");
#if SMO_RESIDUALS /* residual hook: |r| against its threshold, per residual that alarms */
                for (j = 0; j < SMO_RES_N; ++j) {
                    if (out.alarm_mask & SMO_ALARM_RES(j))
                        printf("  |r_%d|=%.4g > %.4g", j, fabs(out.residual[j]), out.residual_threshold[j]);
                }
#endif
                printf("\n");
            } else {
                printf("t=%.6f  alarm cleared\n", out.t);
            }
            prev_mask = out.alarm_mask;
        }
    }
    fclose(fp);
    if (!started) {
        fprintf(stderr, "%s: '%s' has no usable data rows\n", argv[0], file);
        return 1;
    }
    printf("samples: %ld (t = 0 .. %.6f s); alarm samples: %ld; unusable samples: %ld; trust points: %ld; "
           "first alarm: ", n, t_last, n_alarm, n_unusable, n_trust);
    if (first_alarm < 0) printf("none\n");
    else printf("%.6f s\n", first_alarm);
    printf("final estimate Delta_hat = [");
    for (j = 0; j < SMO_NDELTA; ++j) printf("%s%.6g", j ? " " : "", out.estimate[j]);
    printf("]\n");
    return 0;
}
