/* A kernel's constants as a struct, laid out from one X-macro list (pure C).
 *
 * A kernel names its constants once, in order, as a list macro LIST(V, S): V(name, per_joint, fixed) a
 * vector of per_joint·n + fixed values, S(name) one value. KC_DECLARE(T, LIST) then declares from it
 *   T_consts                    the struct: const double *name per vector, double name per value;
 *   T_consts_size(n)            how many values the packed vector holds;
 *   T_consts_bind(c, p, n)      the struct over the packed vector p (aligned; vectors point into it);
 *   T_consts_rows[]             the list as data (name, per_joint, fixed; a value is (0, 1)), which the
 *                               binding exports (kpy.h, k_layout) for the test that holds the Python
 *                               side's (name, length) table to it (test/unit/core/test_kernel_layout.py).
 * The Python side packs the vector from its own table of the same names and lengths, in this order
 * (adbsmc_ros.core.compiled.pack). */
#ifndef ADBSMC_KCONSTS_H
#define ADBSMC_KCONSTS_H

#include <stddef.h>

typedef struct {
    const char *name;
    long per_joint, fixed; /* length per_joint·n + fixed */
} kc_row;

#define KC_FIELD_V(name, a, b) const double *name;
#define KC_FIELD_S(name) double name;
#define KC_LEN_V(name, a, b) +(ptrdiff_t)(a) * n + (ptrdiff_t)(b)
#define KC_LEN_S(name) +1
#define KC_SET_V(name, a, b) c->name = p + o, o += (ptrdiff_t)(a) * n + (ptrdiff_t)(b);
#define KC_SET_S(name) c->name = p[o], o += 1;
#define KC_ROW_V(name, a, b) {#name, (a), (b)},
#define KC_ROW_S(name) {#name, 0, 1},

#if defined(__GNUC__)
#define KC_UNUSED __attribute__((unused))
#else
#define KC_UNUSED
#endif

#define KC_DECLARE(T, LIST)                                                                                        \
    typedef struct {                                                                                               \
        LIST(KC_FIELD_V, KC_FIELD_S)                                                                               \
    } T##_consts;                                                                                                  \
    static inline ptrdiff_t T##_consts_size(ptrdiff_t n)                                                           \
    {                                                                                                              \
        (void)n;                                                                                                   \
        return 0 LIST(KC_LEN_V, KC_LEN_S);                                                                         \
    }                                                                                                              \
    static inline void T##_consts_bind(T##_consts *c, const double *p, ptrdiff_t n)                                \
    {                                                                                                              \
        ptrdiff_t o = 0;                                                                                           \
        (void)n;                                                                                                   \
        LIST(KC_SET_V, KC_SET_S)                                                                                   \
        (void)o;                                                                                                   \
    }                                                                                                              \
    static const kc_row KC_UNUSED T##_consts_rows[] = {LIST(KC_ROW_V, KC_ROW_S)};

#define KC_NROWS(T) (sizeof T##_consts_rows / sizeof T##_consts_rows[0])

#endif
