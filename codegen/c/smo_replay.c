/*
 * smo_replay.c -- example integrator: replay a recorded CSV file through the observer with the
 * bundle's fault policy (smo_update) and print what happens.
 *
 * Usage: smo_replay [--raw] FILE.csv [T_TRANSIENT]
 *
 * FILE.csv: a header line, then one row per sample period SMO_DT.
 *   - The header names the columns t, u_prev, u and the measurements SMO_Y_NAMES (units SMO_Y_UNITS),
 *     each once, in any order: the rows are read by these names.  Any other name is refused.
 *   - t [s]: finite; each row's t exceeds the previous one's by SMO_DT within REPLAY_DT_RTOL (1 %) of
 *     SMO_DT (one row per sample period: no repeated, missing or out-of-order rows).  A log at another
 *     rate, with jitter or with its own column names goes through `platoon-smo detect` instead.
 *   - u_prev is the input u_{i-1} as received, u the input u_i of car i.  Any field but t may be NaN (a
 *     missing value).
 *   - A line has at most REPLAY_LINE_MAX - 1 bytes before its newline and no NUL byte.
 * Each of these is checked; a file that breaks one is refused with one line naming its line number.
 *
 * The policy (README "Fault policy"): the observer starts at the first usable row
 * (smo_init_from_measurement, a trust point); every later row goes to smo_update, which bridges NaN or
 * implausible samples, turns gaps into trust points and holds the alarm for the proven transient.  --raw
 * replays with smo_step instead (the paper's detector, unusable rows skipped, T_TRANSIENT overriding the
 * raw alarm transient); it is there to compare.
 *
 * Prints one line per alarm onset and end, per gap and per trust point (at the row's t), then a summary.
 * Exit status 0 on success, 1 on an observer error, 2 on bad usage or a refused file (one line on stderr).
 *
 * Built with -DSMO_REPLAY_NO_MAIN the file provides replay_stream() without main (the fuzz harness).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "smo_api.h"

#define REPLAY_LINE_MAX 4096 /* bytes of a line, its newline included */
#define REPLAY_DT_RTOL 0.01  /* |t_k - t_{k-1} - SMO_DT| <= REPLAY_DT_RTOL * SMO_DT */
#define REPLAY_NAME_MAX 64   /* bytes of a column name as expected (longer names are refused) */
#define NCOL (1 + SMO_NU + SMO_P)
#define PROG "smo_replay"

/* the expected columns by name, in the order of v[] below: t, u_prev, u, y~ */
typedef struct {
    char names[NCOL][REPLAY_NAME_MAX];
    int col[NCOL]; /* col[i]: which entry of v[] the i-th column of the file fills */
} columns;

typedef struct {
    FILE *fp;
    long lineno;
    char line[REPLAY_LINE_MAX];
} reader;

#define READ_EOF 0
#define READ_OK 1
#define READ_LONG (-1)
#define READ_NUL (-2)

/* the next line into r->line, without its newline (a last line may lack one) */
static int read_line(reader *r) {
    size_t n = 0;
    int c = getc(r->fp);
    if (c == EOF) return READ_EOF;
    r->lineno += 1;
    while (c != EOF && c != '\n') {
        if (c == '\0') return READ_NUL;
        if (n + 2 > sizeof r->line) return READ_LONG; /* no room for this byte and the newline */
        r->line[n++] = (char)c;
        c = getc(r->fp);
    }
    r->line[n] = '\0';
    return READ_OK;
}

static const char *skip_blank(const char *p) {
    while (*p == ' ' || *p == '\t' || *p == '\r') ++p;
    return p;
}

/* the expected names: t, u_prev, u, then SMO_Y_NAMES ("gap, rel_speed, ...") split at the commas */
static void expected_names(columns *c) {
    const char *p = SMO_Y_NAMES;
    int i;
    strcpy(c->names[0], "t");
    strcpy(c->names[1], "u_prev");
    strcpy(c->names[2], "u");
    for (i = 1 + SMO_NU; i < NCOL; ++i) {
        size_t n = 0;
        p = skip_blank(p);
        while (*p && *p != ',' && *p != ' ' && n + 1 < REPLAY_NAME_MAX) c->names[i][n++] = *p++;
        c->names[i][n] = '\0';
        while (*p && *p != ',') ++p;
        if (*p == ',') ++p;
    }
}

static void print_expected(FILE *err, const columns *c) {
    int i;
    for (i = 0; i < NCOL; ++i) fprintf(err, "%s%s", i ? "," : "", c->names[i]);
}

/* a whole field (blanks around it allowed) that strtod reads as a number, nan and inf included */
static int is_number(const char *p, size_t len) {
    char buf[REPLAY_NAME_MAX], *end;
    if (len == 0 || len >= sizeof buf) return 0;
    memcpy(buf, p, len);
    buf[len] = '\0';
    (void)strtod(buf, &end);
    return end != buf && *skip_blank(end) == '\0';
}

/* the header line: every expected name once, in any order; 1, or 0 after one line on err */
static int parse_header(const reader *r, columns *c, const char *file, FILE *err) {
    const char *p = r->line;
    int seen[NCOL], i, j, n = 0;
    memset(seen, 0, sizeof seen);
    for (;;) {
        const char *f = skip_blank(p), *e = f;
        size_t len;
        while (*e && *e != ',') ++e;
        p = e;
        while (e > f && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r')) --e;
        len = (size_t)(e - f);
        for (j = 0; j < NCOL; ++j) {
            if (strlen(c->names[j]) == len && strncmp(c->names[j], f, len) == 0) break;
        }
        if (n == 0 && is_number(f, len)) {
            fprintf(err, "%s: '%s' line %ld: no header (the first line starts with a number); expected a header "
                    "naming the columns ", PROG, file, r->lineno);
            print_expected(err, c);
            fprintf(err, " in any order\n");
            return 0;
        }
        if (j == NCOL || n >= NCOL) {
            fprintf(err, "%s: '%s' line %ld: unknown column '%.*s' in the header; expected the columns ", PROG, file,
                    r->lineno, len > 60 ? 60 : (int)len, f);
            print_expected(err, c);
            fprintf(err, " (any order; rename or map other logs with `platoon-smo detect`)\n");
            return 0;
        }
        if (seen[j]) {
            fprintf(err, "%s: '%s' line %ld: column '%s' appears twice in the header\n", PROG, file, r->lineno,
                    c->names[j]);
            return 0;
        }
        seen[j] = 1;
        c->col[n++] = j;
        if (*p != ',') break;
        ++p;
    }
    for (i = 0; i < NCOL; ++i) {
        if (!seen[i]) {
            fprintf(err, "%s: '%s' line %ld: the header has no column '%s'; expected the columns ", PROG, file,
                    r->lineno, c->names[i]);
            print_expected(err, c);
            fprintf(err, " in any order\n");
            return 0;
        }
    }
    return 1;
}

/* one data row into v[] (in the expected order) through the header's column map */
static int parse_row(const char *line, const columns *c, double v[NCOL]) {
    const char *p = line;
    char *end;
    int i;
    for (i = 0; i < NCOL; ++i) {
        p = skip_blank(p);
        v[c->col[i]] = strtod(p, &end); /* accepts nan, NaN, inf */
        if (end == p) return 0;
        p = skip_blank(end);
        if (i < NCOL - 1) {
            if (*p != ',') return 0;
            ++p;
        }
    }
    return *skip_blank(p) == '\0';
}

static void print_channels(FILE *out, int mask) {
    static const char *const names[SMO_P] = SMO_Y_CHANNEL_NAMES;
    int j, first = 1;
    for (j = 0; j < SMO_P; ++j) {
        if (mask & (1 << j)) {
            fprintf(out, "%s%s", first ? "" : ",", names[j]);
            first = 0;
        }
    }
}

/* the replay of one open file: the exit status of smo_replay (messages on out and err) */
int replay_stream(FILE *fp, const char *file, int raw, const smo_config *cfg, FILE *out, FILE *err);

int replay_stream(FILE *fp, const char *file, int raw, const smo_config *cfg, FILE *out, FILE *err) {
    static reader r; /* static: 4 kB off the stack; replay_stream is not reentrant */
    columns cols;
    double v[NCOL], t_prev = 0.0, t_first = 0.0;
    smo_state st;
    smo_output o;
    long n = 0, n_alarm = 0, n_unusable = 0, n_trust = 0, gap_len = 0;
    int rc, prev_mask = 0, j, started = 0, have_t = 0, in_gap = 0;
    double first_alarm = -1.0;

    memset(&o, 0, sizeof o);
    memset(&st, 0, sizeof st);
    r.fp = fp;
    r.lineno = 0;
    expected_names(&cols);
    for (;;) {
        rc = read_line(&r);
        if (rc == READ_LONG) {
            fprintf(err, "%s: '%s' line %ld: longer than %d bytes (not a row of this CSV format)\n", PROG, file,
                    r.lineno, REPLAY_LINE_MAX - 1);
            return 2;
        }
        if (rc == READ_NUL) {
            fprintf(err, "%s: '%s' line %ld: contains a NUL byte (not a text CSV file)\n", PROG, file, r.lineno);
            return 2;
        }
        if (rc == READ_EOF) break;
        if (r.lineno == 1) {
            if (!parse_header(&r, &cols, file, err)) return 2;
            fprintf(out, "smo_replay: design %s, h = %d, dt = %g s, method %s, %s\n", SMO_ORDER, SMO_H, SMO_DT,
                    SMO_METHOD, raw ? "raw smo_step (unusable rows skipped)" : "fault policy smo_update");
            if (!raw) {
                fprintf(out, "policy: window %d samples, hold %d, short gap <= %d (reach %d); the raw transient %g s "
                        "is unused\n", cfg->n_window, cfg->n_hold, cfg->n_short, cfg->n_reach, cfg->t_transient);
            } else {
                fprintf(out, "raw: alarm transient %g s\n", cfg->t_transient);
            }
            continue;
        }
        if (!parse_row(r.line, &cols, v)) {
            fprintf(err, "%s: '%s' line %ld: expected %d comma-separated numbers in the header's column order (nan "
                    "allowed)\n", PROG, file, r.lineno, NCOL);
            return 2;
        }
        if (!isfinite(v[0])) {
            fprintf(err, "%s: '%s' line %ld: t = %g is not a finite time\n", PROG, file, r.lineno, v[0]);
            return 2;
        }
        if (have_t && !(fabs((v[0] - t_prev) - SMO_DT) <= REPLAY_DT_RTOL * SMO_DT)) {
            fprintf(err, "%s: '%s' line %ld: t steps by %.9g s from the previous row, but this bundle runs at dt = %g "
                    "s (tolerance %g %%: one row per sample period, none missing or repeated); use `platoon-smo "
                    "detect` for a log at another rate or with jitter\n", PROG, file, r.lineno, v[0] - t_prev,
                    SMO_DT, 100.0 * REPLAY_DT_RTOL);
            return 2;
        }
        if (!have_t) t_first = v[0];
        have_t = 1;
        t_prev = v[0];
        if (!started) {
            rc = smo_init_from_measurement(&st, cfg, v + 1 + SMO_NU);
            if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE || rc == SMO_ERR_NUMERIC) {
                ++n_unusable;
                continue; /* wait for the first usable row */
            }
            if (rc != SMO_OK) {
                fprintf(err, "%s: '%s' line %ld: init failed: %s\n", PROG, file, r.lineno, smo_strerror(rc));
                return 1;
            }
            started = 1;
            ++n_trust;
            if (!raw) fprintf(out, "t=%.6f  trust point (start)\n", v[0]);
        }
        if (raw) {
            rc = smo_step(&st, v + 1, v + 1 + SMO_NU, &o);
            if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE || rc == SMO_ERR_NUMERIC) {
                fprintf(out, "t=%.6f  sample skipped: %s\n", v[0], smo_strerror(rc));
                ++n_unusable;
                continue;
            }
        } else {
            rc = smo_update(&st, v + 1, v + 1 + SMO_NU, &o);
        }
        if (rc != SMO_OK) {
            fprintf(err, "%s: '%s' line %ld: %s\n", PROG, file, r.lineno, smo_strerror(rc));
            return 1;
        }
        ++n;
        if (o.events & SMO_EVENT_UNUSABLE) {
            ++n_unusable;
            in_gap = 1;
            ++gap_len;
        } else if (in_gap) {
            fprintf(out, "t=%.6f  gap of %ld unusable sample%s ended\n", v[0], gap_len, gap_len == 1 ? "" : "s");
            in_gap = 0;
            gap_len = 0;
        }
        if (o.events & SMO_EVENT_TRUST_POINT) {
            ++n_trust;
            fprintf(out, "t=%.6f  trust point: re-initialised from this sample%s\n", v[0],
                    (o.events & SMO_EVENT_NUMERIC) ? " (numeric fault)" : "");
        }
        if (o.events & SMO_EVENT_REARMED) fprintf(out, "t=%.6f  re-armed (thresholds restart at +-rho)\n", v[0]);
        if (o.alarm) {
            ++n_alarm;
            if (first_alarm < 0) first_alarm = v[0];
        }
        if (o.alarm_mask != prev_mask) {
            if (o.alarm_mask) {
                fprintf(out, "t=%.6f  ALARM on channels ", v[0]);
                print_channels(out, o.alarm_mask);
                fprintf(out, "  nu_fil=[");
                for (j = 0; j < SMO_P; ++j) fprintf(out, "%s%.4g", j ? " " : "", o.nu_fil[j]);
                fprintf(out, "]\n");
            } else {
                fprintf(out, "t=%.6f  alarm cleared\n", v[0]);
            }
            prev_mask = o.alarm_mask;
        }
    }
    if (ferror(fp)) {
        fprintf(err, "%s: '%s' line %ld: read error (not a regular file?)\n", PROG, file, r.lineno + 1);
        return 2;
    }
    if (r.lineno == 0) {
        fprintf(err, "%s: '%s' is empty (expected a header line)\n", PROG, file);
        return 2;
    }
    if (!started) {
        fprintf(err, "%s: '%s' has no usable data rows\n", PROG, file);
        return 2;
    }
    fprintf(out, "samples: %ld (t = %.6f .. %.6f s); alarm samples: %ld; unusable samples: %ld; trust points: %ld; "
            "first alarm: ", n, t_first, t_prev, n_alarm, n_unusable, n_trust);
    if (first_alarm < 0) fprintf(out, "none\n");
    else fprintf(out, "%.6f s\n", first_alarm);
    fprintf(out, "final estimate Delta_hat = [");
    for (j = 0; j < SMO_NDELTA; ++j) fprintf(out, "%s%.6g", j ? " " : "", o.estimate[j]);
    fprintf(out, "]\n");
    return 0;
}

#ifndef SMO_REPLAY_NO_MAIN
int main(int argc, char **argv) {
    smo_config cfg;
    FILE *fp;
    int raw = 0, a0 = 1, status;

    if (argc > 1 && strcmp(argv[1], "--raw") == 0) {
        raw = 1;
        a0 = 2;
    }
    if (argc - a0 < 1 || argc - a0 > 2) {
        fprintf(stderr, "usage: %s [--raw] FILE.csv [T_TRANSIENT]\n", argv[0]);
        return 2;
    }
    smo_default_config(&cfg);
    if (argc - a0 == 2) {
        char *end;
        cfg.t_transient = strtod(argv[a0 + 1], &end);
        if (end == argv[a0 + 1] || *end != '\0' || smo_check_config(&cfg) != SMO_OK) {
            fprintf(stderr, "%s: T_TRANSIENT must be a finite number >= 0 s; got '%s'\n", argv[0], argv[a0 + 1]);
            return 2;
        }
    }
    fp = fopen(argv[a0], "r");
    if (!fp) {
        fprintf(stderr, "%s: cannot open '%s'\n", argv[0], argv[a0]);
        return 2;
    }
    status = replay_stream(fp, argv[a0], raw, &cfg, stdout, stderr);
    fclose(fp);
    return status;
}
#endif
