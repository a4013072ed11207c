/* The co-simulation master's inner loop in C (gyroalign/cosim/stepping.py runs it; gyroalign/cosim/native_loop.py
 * compiles it once per source and loads it).
 *
 * It does exactly what stepping.Stepper does per step, without a foreign call per FMI call: for each
 * unit (one FMU instance, in data-flow order) copy its inputs of row r from its sources' output rows
 * (one memmove per contiguous run of connectors), fmi2SetXXX each input buffer (a discrete one only
 * when its bytes changed since it was last set, and always at r = 0), fmi2DoStep, fmi2GetXXX each
 * output buffer into row r. Gauss-Seidel runs exchange, step and fetch unit by unit; Jacobi every
 * exchange, then every step, then every fetch. Rows are a ring of ``rows`` (2 when not recorded).
 *
 * The FMI functions are called through the pointers the FMU's library exports; the caller holds the
 * GIL (a pythonfmu FMU's doStep runs Python in this interpreter). Nothing here allocates.
 */
#include <stddef.h>
#include <string.h>

typedef int (*Access)(void *c, const unsigned *vr, size_t n, void *values); /* fmi2{Set,Get}XXX */
typedef int (*DoStep)(void *c, double t, double h, int no_set_prior);       /* fmi2DoStep */

typedef struct { /* one memmove of a connection: dst row r from src row r - lag (row 0 from row 0) */
    char *dst;
    long long dst_stride, dst_rows;
    const char *src;
    long long src_stride, src_rows;
    size_t bytes;
    long long lag;
} Copy;

typedef struct { /* one fmi2SetXXX or fmi2GetXXX of a whole buffer: row r at base + r % rows * stride */
    Access f;
    const unsigned *vr;
    size_t n;
    char *base;
    long long stride, rows;
    char *held; /* sets of Integer/Boolean: the bytes last set (stride bytes); NULL for Real and gets */
} Call;

typedef struct {
    void *c;
    DoStep do_step;
    const Copy *copies;
    const Call *sets, *gets;
    int n_copies, n_sets, n_gets;
} Unit;

enum { FAILED_SET = 1, FAILED_STEP = 2, FAILED_GET = 3 }; /* what failed (fmi2Status > fmi2Warning) */

static int exchange(const Unit *u, long long r)
{
    for (int i = 0; i < u->n_copies; i++) {
        const Copy *p = &u->copies[i];
        memmove(p->dst + r % p->dst_rows * p->dst_stride, p->src + (r ? r - p->lag : 0) % p->src_rows * p->src_stride,
                p->bytes);
    }
    for (int i = 0; i < u->n_sets; i++) {
        const Call *p = &u->sets[i];
        char *a = p->base + r % p->rows * p->stride;
        if (p->held) {
            if (r && memcmp(a, p->held, (size_t)p->stride) == 0)
                continue;
            memcpy(p->held, a, (size_t)p->stride);
        }
        if (p->f(u->c, p->vr, p->n, a) > 1)
            return FAILED_SET;
    }
    return 0;
}

static int fetch(const Unit *u, long long r)
{
    for (int i = 0; i < u->n_gets; i++) {
        const Call *p = &u->gets[i];
        if (p->f(u->c, p->vr, p->n, p->base + r % p->rows * p->stride) > 1)
            return FAILED_GET;
    }
    return 0;
}

#define TRY(unit, call)          \
    do {                         \
        int what_ = (call);      \
        if (what_) {             \
            *failed_unit = unit; \
            return what_;        \
        }                        \
    } while (0)

/* the initial exchange: every output at t = 0 into row 0, then every input of row 0 set; 0 or what failed */
__attribute__((visibility("default"))) int ga_initial(const Unit *units, int n, int *failed_unit)
{
    for (int i = 0; i < n; i++)
        TRY(i, fetch(&units[i], 0));
    for (int i = 0; i < n; i++)
        TRY(i, exchange(&units[i], 0));
    return 0;
}

/* steps k = k0 … k1 − 1 from times[k] by h[k] into rows k + 1; 0, or what failed, in which unit, at which step */
__attribute__((visibility("default"))) int ga_run(const Unit *units, int n, const double *times, const double *h,
                                                 long long k0, long long k1, int jacobi, int *failed_unit,
                                                 long long *failed_step)
{
    for (long long k = k0; k < k1; k++) {
        long long r = k + 1;
        *failed_step = k;
        if (jacobi) {
            for (int i = 0; i < n; i++)
                TRY(i, exchange(&units[i], r));
            for (int i = 0; i < n; i++)
                TRY(i, units[i].do_step(units[i].c, times[k], h[k], 1) > 1 ? FAILED_STEP : 0);
            for (int i = 0; i < n; i++)
                TRY(i, fetch(&units[i], r));
        } else {
            for (int i = 0; i < n; i++) {
                TRY(i, exchange(&units[i], r));
                TRY(i, units[i].do_step(units[i].c, times[k], h[k], 1) > 1 ? FAILED_STEP : 0);
                TRY(i, fetch(&units[i], r));
            }
        }
    }
    return 0;
}
