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
 *     SMO_DT (one row per sample period: no repeated, missing or out-of-order rows), and the k-th row after
 *     the first is within the same tolerance of t_first + k SMO_DT (no drift: rows at 1.0099 SMO_DT pass the
 *     first rule, but 2000 of them span 0.2019 s where the observer runs 0.2 s).  A log at another rate,
 *     with jitter or with its own column names goes through `platoon-smo detect` instead.
 *   - u_prev is the input u_{i-1} as received, u the input u_i of car i.  Any field but t may be NaN (a
 *     missing value).
 *   - A line has at most REPLAY_LINE_MAX - 1 bytes before its newline and no NUL byte.
 * Each of these is checked; a file that breaks one is refused with one line naming its line number.
 *
 * The policy (README "Fault policy"): the observer starts at the first usable row, one whose u_prev, u and
 * y~ are all finite and within the configuration's plausibility limits (smo_init_from_measurement from its
 * y~, a trust point; that row is then the first smo_update, so its u_a is used as any sample's, never in the
 * initial state).  Rows before it are counted unusable and not observed.  Every later row goes to
 * smo_update, which bridges NaN or implausible samples (u_a or y~), turns gaps into trust points and holds
 * the alarm for the proven transient.  --raw replays with smo_step instead (the paper's detector, the same
 * start, unusable rows skipped, T_TRANSIENT overriding the raw alarm transient); it is there to compare.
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
#define REPLAY_DT_RTOL 0.01  /* |t_k - t_{k-1} - SMO_DT| and |t_k - t_0 - k SMO_DT| <= REPLAY_DT_RTOL * SMO_DT */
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
    const char *p = strncmp(r->line, "\xEF\xBB\xBF", 3) == 0 ? r->line + 3 : r->line; /* a UTF-8 BOM (spreadsheets) */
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
#if SMO_RESIDUALS /* residual hook: the residuals' bits by name */
    {
        static const char *const rnames[SMO_RES_N] = SMO_RES_NAMES;
        for (j = 0; j < SMO_RES_N; ++j) {
            if (mask & SMO_ALARM_RES(j)) {
                fprintf(out, "%sresidual_%s", first ? "" : ",", rnames[j]);
                first = 0;
            }
        }
    }
#endif
}

/* one replay: the file, the observer and what has been counted so far */
typedef struct {
    const char *file;
    int raw;
    const smo_config *cfg;
    FILE *out, *err;
    reader r;
    columns cols;
    smo_state st;
    smo_output o;
    double t_first, t_prev, first_alarm;
    long n, n_alarm, n_unusable, n_trust, gap_len, n_bridged;
    long n_rows; /* data rows read so far: the next row's index k after the first */
    int started, have_t, in_gap, prev_mask;
} replay;

static void print_banner(const replay *rp) {
    fprintf(rp->out, "smo_replay: design %s, h = %d, dt = %g s, method %s, %s\n", SMO_ORDER, SMO_H, SMO_DT, SMO_METHOD,
            rp->raw ? "raw smo_step (unusable rows skipped)" : "fault policy smo_update");
    if (!rp->raw) {
        fprintf(rp->out, "policy: window %d samples, hold %d, short gap <= %d (reach %d); the raw transient %g s is "
                "unused\n", rp->cfg->n_window, rp->cfg->n_hold, rp->cfg->n_short, rp->cfg->n_reach,
                rp->cfg->t_transient);
    } else {
        fprintf(rp->out, "raw: alarm transient %g s\n", rp->cfg->t_transient);
    }
}

/* one data row into v[]: numbers by the header's names, a finite t one dt after the previous row's and k dt
 * after the first row's; 0, or 2 after one line on err */
static int read_row(replay *rp, double v[NCOL]) {
    const char *file = rp->file;
    long line = rp->r.lineno;
    double drift;
    if (!parse_row(rp->r.line, &rp->cols, v)) {
        fprintf(rp->err, "%s: '%s' line %ld: expected %d comma-separated numbers in the header's column order (nan "
                "allowed)\n", PROG, file, line, NCOL);
        return 2;
    }
    if (!isfinite(v[0])) {
        fprintf(rp->err, "%s: '%s' line %ld: t = %g is not a finite time\n", PROG, file, line, v[0]);
        return 2;
    }
    if (rp->have_t && !(fabs((v[0] - rp->t_prev) - SMO_DT) <= REPLAY_DT_RTOL * SMO_DT)) {
        fprintf(rp->err, "%s: '%s' line %ld: t steps by %.9g s from the previous row, but this bundle runs at dt = %g "
                "s (tolerance %g %%: one row per sample period, none missing or repeated); use `platoon-smo detect` "
                "for a log at another rate or with jitter\n", PROG, file, line, v[0] - rp->t_prev, SMO_DT,
                100.0 * REPLAY_DT_RTOL);
        return 2;
    }
    drift = rp->have_t ? (v[0] - rp->t_first) - (double)rp->n_rows * SMO_DT : 0.0;
    if (!(fabs(drift) <= REPLAY_DT_RTOL * SMO_DT)) {
        fprintf(rp->err, "%s: '%s' line %ld: t = %.9g s is %.9g s off the first row's t + %ld dt (dt = %g s, "
                "tolerance %g %% of dt: the rows drift from one per sample period); use `platoon-smo detect` for a "
                "log at another rate or with jitter\n", PROG, file, line, v[0], drift, rp->n_rows, SMO_DT,
                100.0 * REPLAY_DT_RTOL);
        return 2;
    }
    if (!rp->have_t) rp->t_first = v[0];
    rp->have_t = 1;
    rp->t_prev = v[0];
    rp->n_rows += 1;
    return 0;
}

/* u_a finite and within cfg's limits: the test smo_update applies to the inputs (smo_init_from_measurement
 * reads y~ alone, so the start checks u_a here) */
static int inputs_usable(const smo_config *cfg, const double u_a[SMO_NU]) {
    int j;
    for (j = 0; j < SMO_NU; ++j) {
        if (!isfinite(u_a[j]) || u_a[j] < cfg->u_lo[j] || u_a[j] > cfg->u_hi[j]) return 0;
    }
    return 1;
}

/* the observer on one row: 0 (rp->o is the sample's output), -1 (row not observed), or 1 after one line.
 * The start is the first row that smo_update would use: u_a usable and y~ accepted by
 * smo_init_from_measurement; a row before it is counted unusable and not observed. */
static int observe_row(replay *rp, const double v[NCOL]) {
    int rc;
    if (!rp->started) {
        if (!inputs_usable(rp->cfg, v + 1)) {
            ++rp->n_unusable;
            return -1; /* an unusable u_a: not a start (its trust point would be bridged at once) */
        }
        rc = smo_init_from_measurement(&rp->st, rp->cfg, v + 1 + SMO_NU);
        if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE || rc == SMO_ERR_NUMERIC) {
            ++rp->n_unusable;
            return -1; /* wait for the first usable row */
        }
        if (rc != SMO_OK) {
            fprintf(rp->err, "%s: '%s' line %ld: init failed: %s\n", PROG, rp->file, rp->r.lineno, smo_strerror(rc));
            return 1;
        }
        rp->started = 1;
        ++rp->n_trust;
        if (!rp->raw) fprintf(rp->out, "t=%.6f  trust point (start)\n", v[0]);
    }
    if (rp->raw) {
        rc = smo_step(&rp->st, v + 1, v + 1 + SMO_NU, &rp->o);
        if (rc == SMO_ERR_NONFINITE || rc == SMO_ERR_IMPLAUSIBLE || rc == SMO_ERR_NUMERIC) {
            fprintf(rp->out, "t=%.6f  sample skipped: %s\n", v[0], smo_strerror(rc));
            ++rp->n_unusable;
            return -1;
        }
    } else {
        rc = smo_update(&rp->st, v + 1, v + 1 + SMO_NU, &rp->o);
    }
    if (rc != SMO_OK) {
        fprintf(rp->err, "%s: '%s' line %ld: %s\n", PROG, rp->file, rp->r.lineno, smo_strerror(rc));
        return 1;
    }
    return 0;
}

/* the lines of one observed sample at the row's time t: gaps, trust points, re-arming, alarms */
static void report_sample(replay *rp, double t) {
    const smo_output *o = &rp->o;
    int j;
    ++rp->n;
    if (o->events & SMO_EVENT_UNUSABLE) {
        ++rp->n_unusable;
        rp->in_gap = 1;
        ++rp->gap_len;
    } else if (rp->in_gap) {
        fprintf(rp->out, "t=%.6f  gap of %ld unusable sample%s ended\n", t, rp->gap_len, rp->gap_len == 1 ? "" : "s");
        rp->in_gap = 0;
        rp->gap_len = 0;
    }
    if (o->events & SMO_EVENT_BRIDGED) ++rp->n_bridged; /* a lost u_{i-1} predicted (cfg.n_bridge) */
    if (o->events & SMO_EVENT_TRUST_POINT) {
        ++rp->n_trust;
        fprintf(rp->out, "t=%.6f  trust point: re-initialised from this sample%s\n", t,
                (o->events & SMO_EVENT_NUMERIC) ? " (numeric fault)" : "");
    }
    if (o->events & SMO_EVENT_REARMED) fprintf(rp->out, "t=%.6f  re-armed (thresholds restart at +-rho)\n", t);
    if (o->alarm) {
        ++rp->n_alarm;
        if (rp->first_alarm < 0) rp->first_alarm = t;
    }
    if (o->alarm_mask != rp->prev_mask) {
        if (o->alarm_mask) {
            fprintf(rp->out, "t=%.6f  ALARM on channels ", t);
            print_channels(rp->out, o->alarm_mask);
            fprintf(rp->out, "  nu_fil=[");
            for (j = 0; j < SMO_P; ++j) fprintf(rp->out, "%s%.4g", j ? " " : "", o->nu_fil[j]);
            fprintf(rp->out, "]");
#if SMO_RESIDUALS /* residual hook: |r| against its threshold, per residual that alarms */
            for (j = 0; j < SMO_RES_N; ++j) {
                if (o->alarm_mask & SMO_ALARM_RES(j))
                    fprintf(rp->out, "  |r_%d|=%.4g > %.4g", j, fabs(o->residual[j]), o->residual_threshold[j]);
            }
#endif
            fprintf(rp->out, "\n");
        } else {
            fprintf(rp->out, "t=%.6f  alarm cleared\n", t);
        }
        rp->prev_mask = o->alarm_mask;
    }
}

/* after the last line: a refusal of a file without rows (2), or the summary (0) */
static int finish(const replay *rp) {
    int j;
    if (ferror(rp->r.fp)) {
        fprintf(rp->err, "%s: '%s' line %ld: read error (not a regular file?)\n", PROG, rp->file, rp->r.lineno + 1);
        return 2;
    }
    if (rp->r.lineno == 0) {
        fprintf(rp->err, "%s: '%s' is empty (expected a header line)\n", PROG, rp->file);
        return 2;
    }
    if (!rp->started) {
        fprintf(rp->err, "%s: '%s' has no usable data rows\n", PROG, rp->file);
        return 2;
    }
    fprintf(rp->out, "samples: %ld (t = %.6f .. %.6f s); alarm samples: %ld; unusable samples: %ld; trust points: "
            "%ld; bridged u_prev samples: %ld; first alarm: ", rp->n, rp->t_first, rp->t_prev, rp->n_alarm,
            rp->n_unusable, rp->n_trust, rp->n_bridged);
    if (rp->first_alarm < 0) fprintf(rp->out, "none\n");
    else fprintf(rp->out, "%.6f s\n", rp->first_alarm);
    fprintf(rp->out, "final estimate Delta_hat = [");
    for (j = 0; j < SMO_NDELTA; ++j) fprintf(rp->out, "%s%.6g", j ? " " : "", rp->o.estimate[j]);
    fprintf(rp->out, "]\n");
    return 0;
}

/* the replay of one open file: the exit status of smo_replay (messages on out and err) */
int replay_stream(FILE *fp, const char *file, int raw, const smo_config *cfg, FILE *out, FILE *err);

int replay_stream(FILE *fp, const char *file, int raw, const smo_config *cfg, FILE *out, FILE *err) {
    static replay rp; /* static: 8 kB off the stack; replay_stream is not reentrant */
    double v[NCOL];
    int rc;
    memset(&rp, 0, sizeof rp);
    rp.file = file;
    rp.raw = raw;
    rp.cfg = cfg;
    rp.out = out;
    rp.err = err;
    rp.r.fp = fp;
    rp.first_alarm = -1.0;
    expected_names(&rp.cols);
    while ((rc = read_line(&rp.r)) != READ_EOF) {
        if (rc == READ_LONG) {
            fprintf(err, "%s: '%s' line %ld: longer than %d bytes (not a row of this CSV format)\n", PROG, file,
                    rp.r.lineno, REPLAY_LINE_MAX - 1);
            return 2;
        }
        if (rc == READ_NUL) {
            fprintf(err, "%s: '%s' line %ld: contains a NUL byte (not a text CSV file)\n", PROG, file, rp.r.lineno);
            return 2;
        }
        if (rp.r.lineno == 1) {
            if (!parse_header(&rp.r, &rp.cols, file, err)) return 2;
            print_banner(&rp);
            continue;
        }
        if (read_row(&rp, v) != 0) return 2;
        rc = observe_row(&rp, v);
        if (rc > 0) return rc;
        if (rc == 0) report_sample(&rp, v[0]);
    }
    return finish(&rp);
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
