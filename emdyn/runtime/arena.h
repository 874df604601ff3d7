/*
 * arena.h -- the runtime's work spaces laid out in one block each: the integrator's
 * (bdf.c), the rigid-body kernel's (rbd.c), a simulation context's and a plant's.
 *
 * One layout function per work space takes its pieces from an arena in order. With
 * base NULL the arena hands out NULL pieces and only adds their sizes up, so the same
 * function first measures a block and then lays it out in it: size and layout cannot
 * disagree. Each piece starts at the next multiple of align bytes from base (base itself
 * must be so aligned): a block of mixed types takes ARENA_ALIGN; a block of doubles only
 * (or ints only) takes the element size, so that its pieces follow each other without
 * a gap, as bdf_work_size and rbd_work_size promise callers who bring their own.
 *
 * C99, header only (static inline), so every file that lays out a work space builds on
 * its own (rbd.c is also compiled alone, with its tables).
 */
#ifndef EMDYN_ARENA_H
#define EMDYN_ARENA_H

#include <stddef.h>

/* Enough for each type the runtime's blocks hold (double, pointers, emdyn_signal). */
#define ARENA_ALIGN 16

typedef struct {
    char *base;   /* NULL: measure only */
    size_t used;  /* [bytes] */
    size_t align; /* [bytes] */
} arena;

static inline arena arena_at(void *base, size_t align)
{
    arena a;
    a.base = (char *)base;
    a.used = 0;
    a.align = align;
    return a;
}

/* The next count * elem bytes (NULL when only measuring). */
static inline void *arena_piece(arena *a, size_t count, size_t elem)
{
    void *p;
    a->used = (a->used + a->align - 1) / a->align * a->align;
    p = a->base ? a->base + a->used : NULL;
    a->used += count * elem;
    return p;
}

static inline double *arena_doubles(arena *a, size_t count)
{
    return (double *)arena_piece(a, count, sizeof(double));
}

static inline int *arena_ints(arena *a, size_t count)
{
    return (int *)arena_piece(a, count, sizeof(int));
}

#endif /* EMDYN_ARENA_H */
