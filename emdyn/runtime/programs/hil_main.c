/*
 * hil_main.c -- a generated model as a sampled plant behind a pipe, no Python: an
 * external controller (a real one over a serial bridge, a controller process, a test)
 * sends the held driver inputs of each sample and reads back the state it leads to.
 *
 * Build (from a source checkout; EMDYN_MODEL names the generated descriptor) with the
 * runtime, every .c file directly in emdyn/runtime (the pattern ?*.c matches what *.c
 * would; a slash followed by a star would open a comment inside this one):
 *
 *   cc -O2 -std=c99 -Iemdyn/runtime -DEMDYN_MODEL=emdyn_robot3_model \
 *      generated/robot3/robot3_*.c emdyn/runtime/?*.c emdyn/runtime/programs/hil_main.c \
 *      -lm -o robot3_hil
 *
 *   ./robot3_hil [rtol=1e-6] [atol=1e-8]
 *
 * Protocol, one line each way per sample (text, so any language can drive it):
 *   out, at start:  "t,<state names>" then "0,<x0>" (the spec's nominal start; loop
 *                   multipliers there are its guesses, made consistent by the first sample)
 *   in:             "<t_next> <u_1> ... <u_nu>"  (the inputs [V] held from the last time)
 *   out:            "<t_next>,<x(t_next)>"        (%.17g, flushed)
 * End of input ends the run (status 0). A malformed line (wrong count, not a number, a
 * time not after the last) is named on stderr with its line number, status 2; an
 * integrator failure (or a non-finite input) prints its message on stderr, then
 * "<name>: state reached: <t>,<x>" (the row format; x as the failure left it; none after
 * a loop went singular, where the motion is not unique), status 1. Each line is one
 * emdyn_plant_advance (simulate.h; no allocation after the start): a restart at the
 * sample, as the held input jumps there.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "simulate.h"
#include "standalone.h"

#ifndef EMDYN_MODEL
#error "define EMDYN_MODEL as the generated descriptor, e.g. -DEMDYN_MODEL=emdyn_robot3_model"
#endif

extern const emdyn_model EMDYN_MODEL;

#define DEFAULT_RTOL 1e-6
#define DEFAULT_ATOL 1e-8
#define MSG_LEN 1024
#define USAGE "[rtol] [atol]"
#define LINE_MAX_CHARS 65536

static void print_state(double t, const emdyn_model *m, const double *x)
{
    int i;
    printf("%.17g", t);
    for (i = 0; i < m->nx; ++i) printf(",%.17g", x[i]);
    printf("\n");
    fflush(stdout);
}

/* "<t_next> <u_1> ... <u_nu>" into t_next, u; 0 on success, else the count of numbers read. */
/* One input line into buf (at most LINE_MAX_CHARS - 1 characters, then a NUL): returns 1
 * while there is a line, 0 at the end of the input; *too_long and *has_nul say what made it
 * no text line (fgets cannot tell a NUL byte inside a line from the line's end). */
static int read_line(FILE *in, char *buf, int *too_long, int *has_nul)
{
    int c, n = 0;
    *too_long = *has_nul = 0;
    while ((c = getc(in)) != EOF) {
        if (c == '\n') break;
        if (c == '\0') *has_nul = 1;
        if (n < LINE_MAX_CHARS - 1) buf[n++] = (char)(c ? c : ' ');
        else *too_long = 1;
    }
    buf[n] = '\0';
    return c != EOF || n > 0;
}

static int parse_line(const char *line, int nu, double *t_next, double *u)
{
    const char *s = line;
    char *end;
    int k;
    *t_next = strtod(s, &end);
    if (end == s || !isfinite(*t_next)) return -1;
    for (k = 0; k < nu; ++k) {
        s = end;
        u[k] = strtod(s, &end);
        if (end == s || !isfinite(u[k])) return k + 1;
    }
    while (*end == ' ' || *end == '\t' || *end == '\r' || *end == '\n') ++end;
    return *end == '\0' ? 0 : nu + 2;
}

int main(int argc, char **argv)
{
    const emdyn_model *m = &EMDYN_MODEL;
    double rtol, atol_value;
    double *x, *xd, *atol, *u, t = 0.0, t_next;
    emdyn_plant *plant;
    char *line;
    bdf_options opt;
    char msg[MSG_LEN];
    bdf_stats stats;
    long line_no = 0;
    int i, status = 0, too_long, has_nul;

    emdyn_arg_count(argc, argv, 2, USAGE);
    rtol = emdyn_rtol_arg(argc, argv, 1, DEFAULT_RTOL, USAGE);
    atol_value = emdyn_positive_arg(argc, argv, 2, DEFAULT_ATOL, USAGE);

    x = (double *)malloc(sizeof(double) * (size_t)m->nx);
    xd = (double *)malloc(sizeof(double) * (size_t)m->nx);
    atol = (double *)malloc(sizeof(double) * (size_t)m->nx);
    u = (double *)malloc(sizeof(double) * (size_t)(m->nu + 1));
    line = (char *)malloc(LINE_MAX_CHARS);
    plant = emdyn_plant_new(m); /* everything a sample needs, allocated once */
    if (!x || !xd || !atol || !u || !line || !plant) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    emdyn_nominal_start(m, rtol, atol_value, x, xd, atol, &opt);
    opt.order_wait = 1; /* a restart every sample: bdf.h, "Order selection" */

    printf("t");
    for (i = 0; i < m->nx; ++i) printf(",%s", m->state_names[i]);
    printf("\n");
    print_state(t, m, x);
    while (read_line(stdin, line, &too_long, &has_nul)) {
        int bad;
        ++line_no;
        if (too_long) {
            fprintf(stderr, "%s: input line %ld is longer than %d characters\n", m->name, line_no,
                    LINE_MAX_CHARS - 1);
            status = 2;
            break;
        }
        if (has_nul) {
            fprintf(stderr, "%s: input line %ld contains a NUL byte; a line is text\n", m->name, line_no);
            status = 2;
            break;
        }
        if (strspn(line, " \t\r\n") == strlen(line)) continue; /* blank */
        bad = parse_line(line, m->nu, &t_next, u);
        if (bad != 0 || !(t_next > t)) {
            fprintf(stderr, "%s: input line %ld: expected '<t_next> <%s>", m->name, line_no,
                    m->nu > 0 ? m->input_names[0] : "");
            for (i = 1; i < m->nu; ++i) fprintf(stderr, " <%s>", m->input_names[i]);
            if (bad != 0)
                fprintf(stderr, "' (%d numbers), with t_next > %.17g s; got: %s\n", m->nu + 1, t, line);
            else
                fprintf(stderr, "' with t_next > %.17g s (the last time); got t_next = %.17g\n", t, t_next);
            status = 2;
            break;
        }
        status = emdyn_plant_advance(plant, NULL, &opt, t, t_next, u, x, xd, NULL, &stats, msg, MSG_LEN);
        if (status != BDF_SUCCESS) {
            /* a refused input leaves x at t; a failed integration at the last state it
             * reached: said, in the protocol's row format, so that it is not lost */
            double reached = status == BDF_BAD_INPUT ? t : stats.t_reached;
            fprintf(stderr, "%s: input line %ld: %s: %s\n", m->name, line_no, bdf_status_name(status), msg);
            if (status == BDF_STOPPED) { /* x is the step past the loop's singular time t_reached */
                fprintf(stderr, "%s: state reached: none (past t = %.17g s, where a loop went singular, the "
                        "motion is not unique)\n", m->name, reached);
            } else {
                fprintf(stderr, "%s: state reached: %.17g", m->name, reached);
                for (i = 0; i < m->nx; ++i) fprintf(stderr, ",%.17g", x[i]);
                fprintf(stderr, "\n");
            }
            status = 1;
            break;
        }
        t = t_next;
        print_state(t, m, x);
    }
    free(x);
    free(xd);
    free(atol);
    free(u);
    free(line);
    emdyn_plant_free(plant);
    return status;
}
