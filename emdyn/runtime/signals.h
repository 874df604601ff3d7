/* Input signals of emdyn models: tables and compiled expressions of time t [s].
 *
 * C99, no globals, no dynamic memory. A signal is a plain struct pointing at
 * constant arrays (filled by emdyn.runtime.signal_code.encode, written as C by
 * emdyn/codegen/signals_c.py), so generated model code can hold any number of
 * signals as static const data.
 *
 * One-sided evaluation: at a jump tb, side=+1 gives the right limit and
 * side=-1 the left limit; side=0 the plain pointwise value.
 *  - tables ("hold"): exact; at t == times[i], side=-1 gives values[i-1].
 *  - programs: the piecewise-constant opcodes STEP, SIGN, FLOOR and CEIL take
 *    their argument at t + side*h, h = EMDYN_SIDE_SHIFT_REL * max(|t|,
 *    EMDYN_SIDE_SHIFT_FLOOR); every other opcode works at t. Identical to
 *    emdyn/spec/expressions.py, which is the reference.
 *
 * Agreement with numpy (to the last bit for tables; see signals.c for the
 * elementary functions of programs) assumes no floating-point contraction
 * (compile with -std=c99 or -ffp-contract=off; GCC ignores the STDC pragma).
 */
#ifndef EMDYN_SIGNALS_H
#define EMDYN_SIGNALS_H

#ifdef __cplusplus
extern "C" {
#endif

enum emdyn_signal_kind {
    EMDYN_SIGNAL_TABLE = 0,
    EMDYN_SIGNAL_PROGRAM = 1
};

enum emdyn_interpolation {
    EMDYN_INTERP_HOLD = 0,   /* values[i] on [times[i], times[i+1]) */
    EMDYN_INTERP_LINEAR = 1  /* (1-w)*values[i] + w*values[i+1] */
};

/* Postfix bytecode. This enum is the one definition of the opcodes:
 * emdyn/runtime/signal_code.py reads their numbers from it (headers.py), and every
 * function of the expression language (emdyn/spec/expressions.py) needs one here.
 * Every opcode is one int except EMDYN_OP_CONST, which is followed by an index
 * into consts. Binary opcodes pop b, then a, and push a OP b. */
enum emdyn_opcode {
    EMDYN_OP_CONST = 0,  /* push consts[ops[k+1]] */
    EMDYN_OP_VAR = 1,    /* push t */
    EMDYN_OP_ADD = 2,
    EMDYN_OP_SUB = 3,
    EMDYN_OP_MUL = 4,
    EMDYN_OP_DIV = 5,
    EMDYN_OP_POW = 6,    /* pow(a, b) */
    EMDYN_OP_NEG = 7,
    EMDYN_OP_SIN = 8,
    EMDYN_OP_COS = 9,
    EMDYN_OP_TAN = 10,
    EMDYN_OP_ASIN = 11,
    EMDYN_OP_ACOS = 12,
    EMDYN_OP_ATAN = 13,
    EMDYN_OP_ATAN2 = 14, /* atan2(y, x): a = y, b = x */
    EMDYN_OP_SINH = 15,
    EMDYN_OP_COSH = 16,
    EMDYN_OP_TANH = 17,
    EMDYN_OP_EXP = 18,
    EMDYN_OP_LOG = 19,   /* natural logarithm */
    EMDYN_OP_LOG10 = 20,
    EMDYN_OP_SQRT = 21,
    EMDYN_OP_ABS = 22,
    EMDYN_OP_SIGN = 23,  /* -1, 0, +1; NaN stays NaN */
    EMDYN_OP_FLOOR = 24,
    EMDYN_OP_CEIL = 25,
    EMDYN_OP_MIN = 26,   /* fmin */
    EMDYN_OP_MAX = 27,   /* fmax */
    EMDYN_OP_STEP = 28   /* 0 for x < 0, 1 for x >= 0; NaN stays NaN */
};

/* One-sided shift (2^-32, exact) and the |t| [s] below which it stops shrinking. */
#define EMDYN_SIDE_SHIFT_REL 2.3283064365386963e-10
#define EMDYN_SIDE_SHIFT_FLOOR 1.0

/* Doubles of stack per program slot: value at t and at the shifted time. */
#define EMDYN_STACK_DOUBLES_PER_SLOT 2

typedef struct {
    int kind;              /* EMDYN_SIGNAL_TABLE = 0, EMDYN_SIGNAL_PROGRAM = 1 */
    int interpolation;     /* table: EMDYN_INTERP_HOLD = 0, EMDYN_INTERP_LINEAR = 1 */
    int n_points; const double *times; const double *values;   /* table */
    int n_ops; const int *ops; const double *consts; int max_stack; /* program */
} emdyn_signal;

/* Value of signal s at time t [s].
 *   side  : +1 right limit, -1 left limit, 0 pointwise (only the sign counts).
 *   stack : scratch of at least s->max_stack doubles (programs only; may be
 *           NULL for tables). max_stack already counts
 *           EMDYN_STACK_DOUBLES_PER_SLOT doubles per slot.
 * Returns NaN for a table at t = NaN, an empty table, or a malformed program (unknown
 * opcode, stack overflow/underflow, program not leaving exactly one value). */
double emdyn_signal_eval(const emdyn_signal *s, double t, int side, double *stack);

#ifdef __cplusplus
}
#endif

#endif /* EMDYN_SIGNALS_H */
