/* Evaluation of emdyn input signals; see signals.h for the contract.
 *
 * The reference semantics are emdyn/spec/expressions.py (programs) and
 * emdyn/electrical/signals.py (tables); every formula below performs the same
 * floating-point operations in the same order. Tables agree to the last bit;
 * programs too, except where the elementary functions differ: numpy has its own
 * vectorised exp, sinh, cosh, tanh, log10, asin, acos, whose last digit often
 * differs from libm's (benchmarks/README.md, "Design measurements: Signal functions
 * against numpy"), and ill-conditioned formulas such as tan(cosh(t)) amplify that;
 * x^0.5 is sqrt in numpy but pow here (-inf^0.5: +inf here, -inf in numpy), and
 * fmin/fmax pick either zero of min(-0, +0).
 */
#include "signals.h"

#include <math.h>

/* Number of entries of times[0..n) that are <= t (strict: < t), by bisection. */
static int count_not_after(const double *times, int n, double t, int strict)
{
    int lo = 0, hi = n; /* invariant: times[0..lo) qualify, times[hi..n) do not */
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2;
        int qualifies = strict ? (times[mid] < t) : (times[mid] <= t);
        if (qualifies)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

static double table_eval(const emdyn_signal *s, double t, int side)
{
    const int n = s->n_points;
    if (n <= 0 || s->times == 0 || s->values == 0 || isnan(t))
        return NAN;
    if (s->interpolation == EMDYN_INTERP_HOLD) {
        /* Right limit: the last point at or before t; left limit: strictly before. */
        int i = count_not_after(s->times, n, t, side < 0) - 1;
        return s->values[i < 0 ? 0 : i];
    }
    if (s->interpolation != EMDYN_INTERP_LINEAR)
        return NAN;
    /* Linear interpolation is continuous, so both limits are the value. */
    if (t <= s->times[0])
        return s->values[0];
    if (t >= s->times[n - 1])
        return s->values[n - 1];
    {
        int i = count_not_after(s->times, n, t, 0) - 1; /* 0 <= i <= n-2 */
        double w = (t - s->times[i]) / (s->times[i + 1] - s->times[i]);
        /* (1-w)*a + w*b is exact at both ends, unlike a + w*(b-a). */
        return (1.0 - w) * s->values[i] + w * s->values[i + 1];
    }
}

static double sign_of(double x)
{
    if (x > 0.0)
        return 1.0;
    if (x < 0.0)
        return -1.0;
    return x == 0.0 ? 0.0 : x; /* +0 for either zero, NaN stays NaN */
}

static double step_of(double x)
{
    if (x >= 0.0)
        return 1.0;
    if (x < 0.0)
        return 0.0;
    return x; /* NaN */
}

static int apply_unary(int op, double x, double *out)
{
    switch (op) {
    case EMDYN_OP_NEG: *out = -x; return 1;
    case EMDYN_OP_SIN: *out = sin(x); return 1;
    case EMDYN_OP_COS: *out = cos(x); return 1;
    case EMDYN_OP_TAN: *out = tan(x); return 1;
    case EMDYN_OP_ASIN: *out = asin(x); return 1;
    case EMDYN_OP_ACOS: *out = acos(x); return 1;
    case EMDYN_OP_ATAN: *out = atan(x); return 1;
    case EMDYN_OP_SINH: *out = sinh(x); return 1;
    case EMDYN_OP_COSH: *out = cosh(x); return 1;
    case EMDYN_OP_TANH: *out = tanh(x); return 1;
    case EMDYN_OP_EXP: *out = exp(x); return 1;
    case EMDYN_OP_LOG: *out = log(x); return 1;
    case EMDYN_OP_LOG10: *out = log10(x); return 1;
    case EMDYN_OP_SQRT: *out = sqrt(x); return 1;
    case EMDYN_OP_ABS: *out = fabs(x); return 1;
    case EMDYN_OP_SIGN: *out = sign_of(x); return 1;
    case EMDYN_OP_FLOOR: *out = floor(x); return 1;
    case EMDYN_OP_CEIL: *out = ceil(x); return 1;
    case EMDYN_OP_STEP: *out = step_of(x); return 1;
    default: return 0;
    }
}

static int apply_binary(int op, double a, double b, double *out)
{
    switch (op) {
    case EMDYN_OP_ADD: *out = a + b; return 1;
    case EMDYN_OP_SUB: *out = a - b; return 1;
    case EMDYN_OP_MUL: *out = a * b; return 1;
    case EMDYN_OP_DIV: *out = a / b; return 1;
    case EMDYN_OP_POW: *out = pow(a, b); return 1;
    case EMDYN_OP_ATAN2: *out = atan2(a, b); return 1;
    case EMDYN_OP_MIN: *out = fmin(a, b); return 1;
    case EMDYN_OP_MAX: *out = fmax(a, b); return 1;
    default: return 0;
    }
}

static int is_piecewise_constant(int op)
{
    return op == EMDYN_OP_STEP || op == EMDYN_OP_SIGN || op == EMDYN_OP_FLOOR ||
           op == EMDYN_OP_CEIL;
}

static int is_binary(int op)
{
    return (op >= EMDYN_OP_ADD && op <= EMDYN_OP_POW) || op == EMDYN_OP_ATAN2 ||
           op == EMDYN_OP_MIN || op == EMDYN_OP_MAX;
}

/* Stack slot k occupies stack[2k] (value at t) and stack[2k+1] (value at the
 * side-shifted time, which only the piecewise-constant opcodes consume). */
static double program_eval(const emdyn_signal *s, double t, int side, double *stack)
{
    const int capacity = s->max_stack / EMDYN_STACK_DOUBLES_PER_SLOT;
    double shifted = t;
    int sp = 0; /* number of occupied slots */
    int k = 0;
    if (stack == 0 || s->ops == 0)
        return NAN;
    if (side != 0) {
        double h = EMDYN_SIDE_SHIFT_REL * fmax(fabs(t), EMDYN_SIDE_SHIFT_FLOOR);
        shifted = side > 0 ? t + h : t - h;
    }
    while (k < s->n_ops) {
        const int op = s->ops[k];
        if (op == EMDYN_OP_CONST || op == EMDYN_OP_VAR) {
            double v = t;
            if (sp >= capacity)
                return NAN;
            if (op == EMDYN_OP_CONST) {
                if (k + 1 >= s->n_ops || s->ops[k + 1] < 0 || s->consts == 0)
                    return NAN;
                v = s->consts[s->ops[k + 1]];
            }
            stack[2 * sp] = v;
            stack[2 * sp + 1] = op == EMDYN_OP_CONST ? v : shifted;
            sp++;
            k += op == EMDYN_OP_CONST ? 2 : 1;
            continue;
        }
        if (is_binary(op)) {
            double *a, *b;
            if (sp < 2)
                return NAN;
            a = stack + 2 * (sp - 2);
            b = stack + 2 * (sp - 1);
            apply_binary(op, a[0], b[0], &a[0]);
            apply_binary(op, a[1], b[1], &a[1]);
            sp--;
        } else {
            double *a;
            if (sp < 1)
                return NAN;
            a = stack + 2 * (sp - 1);
            if (is_piecewise_constant(op)) {
                /* The branch comes from the shifted argument: one-sided limit. */
                apply_unary(op, a[1], &a[1]);
                a[0] = a[1];
            } else if (!apply_unary(op, a[0], &a[0]) || !apply_unary(op, a[1], &a[1])) {
                return NAN; /* unknown opcode */
            }
        }
        k++;
    }
    return sp == 1 ? stack[0] : NAN;
}

double emdyn_signal_eval(const emdyn_signal *s, double t, int side, double *stack)
{
    if (s == 0)
        return NAN;
    if (s->kind == EMDYN_SIGNAL_TABLE)
        return table_eval(s, t, side);
    if (s->kind == EMDYN_SIGNAL_PROGRAM)
        return program_eval(s, t, side, stack);
    return NAN;
}
