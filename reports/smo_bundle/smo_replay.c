/*
 * smo_replay.c -- example integrator: replay a recorded CSV file through the observer and
 * print the alarms.
 *
 * Usage: smo_replay FILE.csv [T_TRANSIENT]
 *
 * FILE.csv: one header line, then one row per sample (fixed sample time SMO_DT):
 *   t, u_prev, u, y~(1), ..., y~(SMO_P)
 * with u_prev the input u_{i-1} as received, u the input u_i of car i and y~ the measurements
 * in y~ order (SMO_Y_NAMES, units SMO_Y_UNITS).  The observer starts from the first row
 * (smo_init_from_measurement).  T_TRANSIENT overrides the default alarm transient [s].
 *
 * Prints one line per alarm onset and end, then a summary; exit status 0 on success, 1 on a
 * read or observer error (the message names the line), 2 on bad usage.
 */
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
        v[i] = strtod(p, &end);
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
}

int main(int argc, char **argv) {
    char line[LINE_MAX_LEN];
    double v[NCOL];
    smo_config cfg;
    smo_state st;
    smo_output out;
    FILE *fp;
    long lineno = 1, n = 0, n_alarm = 0;
    int rc, prev_mask = 0, j;
    double first_alarm = -1.0, t_last = 0.0;

    memset(&out, 0, sizeof out);
    memset(&st, 0, sizeof st);
    if (argc < 2 || argc > 3) {
        fprintf(stderr, "usage: %s FILE.csv [T_TRANSIENT]\n", argv[0]);
        return 2;
    }
    smo_default_config(&cfg);
    if (argc == 3) {
        char *end;
        cfg.t_transient = strtod(argv[2], &end);
        if (end == argv[2] || *end != '\0' || smo_check_config(&cfg) != SMO_OK) {
            fprintf(stderr, "%s: T_TRANSIENT must be a finite number >= 0 s; got '%s'\n", argv[0], argv[2]);
            return 2;
        }
    }
    fp = fopen(argv[1], "r");
    if (!fp) {
        fprintf(stderr, "%s: cannot open '%s'\n", argv[0], argv[1]);
        return 1;
    }
    if (!fgets(line, sizeof line, fp)) {
        fprintf(stderr, "%s: '%s' is empty (expected a header line)\n", argv[0], argv[1]);
        fclose(fp);
        return 1;
    }
    printf("smo_replay: design %s, h = %d, dt = %g s, method %s, alarm transient %g s\n", SMO_ORDER,
           SMO_H, SMO_DT, SMO_METHOD, cfg.t_transient);
    while (fgets(line, sizeof line, fp)) {
        ++lineno;
        if (!parse_row(line, v)) {
            fprintf(stderr, "%s: line %ld: expected %d comma-separated numbers\n", argv[0], lineno, NCOL);
            fclose(fp);
            return 1;
        }
        if (n == 0) {
            rc = smo_init_from_measurement(&st, &cfg, v + 1 + SMO_NU);
            if (rc != SMO_OK) {
                fprintf(stderr, "%s: line %ld: init failed: %s\n", argv[0], lineno, smo_strerror(rc));
                fclose(fp);
                return 1;
            }
        }
        rc = smo_step(&st, v + 1, v + 1 + SMO_NU, &out);
        if (rc == SMO_ERR_NONFINITE) {
            printf("t=%.6f  sample skipped: %s\n", v[0], smo_strerror(rc));
            continue;
        }
        if (rc != SMO_OK) {
            fprintf(stderr, "%s: line %ld: %s\n", argv[0], lineno, smo_strerror(rc));
            fclose(fp);
            return 1;
        }
        ++n;
        t_last = out.t;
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
                printf("]\n");
            } else {
                printf("t=%.6f  alarm cleared\n", out.t);
            }
            prev_mask = out.alarm_mask;
        }
    }
    fclose(fp);
    if (n == 0) {
        fprintf(stderr, "%s: '%s' has no data rows\n", argv[0], argv[1]);
        return 1;
    }
    printf("samples: %ld (t = 0 .. %.6f s); alarm samples: %ld; first alarm: ", n, t_last, n_alarm);
    if (first_alarm < 0) printf("none\n");
    else printf("%.6f s\n", first_alarm);
    printf("final estimate Delta_hat = [");
    for (j = 0; j < SMO_NDELTA; ++j) printf("%s%.6g", j ? " " : "", out.estimate[j]);
    printf("]\n");
    return 0;
}
