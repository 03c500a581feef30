/* Python's float arithmetic in C, for the compiled paths that must give the Python reference's
 * bits exactly (no Python API: plain C99).
 *
 * Python computes with IEEE doubles and calls the C library for sin, cos, asin, atan2, sqrt and
 * pow, so most of its arithmetic is C's own, provided the compiler neither contracts a*b+c into
 * one fused operation nor reorders (the build passes -ffp-contract=off and no -ffast-math).
 * What differs is collected here: Python's `%` on floats (the sign of the divisor), `round`
 * (half to even), `max`/`min` (the first argument unless the second is strictly larger /
 * smaller), `math.degrees`/`math.radians` (one multiplication by a constant), and
 * `math.hypot` (CPython 3.11's compensated vector norm, not the C library's hypot).
 */
#ifndef QC_PYFLOAT_H
#define QC_PYFLOAT_H

#include <math.h>
#include <float.h>

#define QC_PI 3.141592653589793238462643383279502884197

/* `x % y` for Python floats (y != 0): the result has the sign of y. */
static inline double py_mod(double x, double y)
{
    double m = fmod(x, y);
    if (m != 0.0) {
        if ((y < 0.0) != (m < 0.0))
            m += y;
    } else {
        m = copysign(0.0, y);
    }
    return m;
}

/* `round(x)` of a Python float as a double (ties to even), x finite. */
static inline double py_round(double x)
{
    double r = round(x);
    if (fabs(x - r) == 0.5)
        r = 2.0 * round(x / 2.0);
    return r;
}

/* `max(a, b)` and `min(a, b)` of Python: the first argument unless the second beats it. */
static inline double py_max(double a, double b) { return b > a ? b : a; }
static inline double py_min(double a, double b) { return b < a ? b : a; }

/* `math.degrees(x)`, `math.radians(x)` */
static inline double py_degrees(double x) { return x * (180.0 / QC_PI); }
static inline double py_radians(double x) { return x * (QC_PI / 180.0); }

/* `math.atan2(y, x)`: CPython's own answers for NaNs (a positive NaN, whatever the inputs'
 * signs), infinities and zeros, else C's atan2. */
static inline double py_atan2(double y, double x)
{
    if (isnan(x) || isnan(y))
        return fabs(NAN);
    if (isinf(y)) {
        if (isinf(x))
            return copysign(copysign(1.0, x) == 1.0 ? 0.25 * QC_PI : 0.75 * QC_PI, y);
        return copysign(0.5 * QC_PI, y);
    }
    if (isinf(x) || y == 0.0)
        return copysign(copysign(1.0, x) == 1.0 ? 0.0 : QC_PI, y);
    return atan2(y, x);
}

/* Veltkamp split of a (|a| < 1): hi + lo == a exactly, hi with 26 significant bits. */
static inline void qc_split(double a, double *hi, double *lo)
{
    const double t27 = 134217729.0; /* 2**27 + 1 */
    double t = a * t27;
    *hi = t - (t - a);
    *lo = a - *hi;
}

/* `math.hypot(a, b)` as CPython 3.11 computes it: the magnitudes scaled to [0.5, 1) by a
 * power of two, squared without loss (split into halves), summed with three compensation
 * terms, the square root refined by one correction step. */
static inline double py_hypot(double a, double b)
{
    double v[2] = {fabs(a), fabs(b)};
    double max = v[0] > v[1] ? v[0] : v[1];
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0, frac3 = 0.0, x, old, hi, lo, h, scale;
    int e, i;
    if (isinf(v[0]) || isinf(v[1]))
        return INFINITY;
    if (isnan(v[0]) || isnan(v[1]))
        return NAN;
    if (max == 0.0)
        return max;
    frexp(max, &e);
    if (e < -1023) { /* subnormal largest magnitude: relative to it */
        for (i = 0; i < 2; i++) {
            x = v[i] / max;
            x = x * x;
            old = csum;
            csum += x;
            frac1 += (old - csum) + x;
        }
        return max * sqrt(csum - 1.0 + frac1);
    }
    scale = ldexp(1.0, -e);
    for (i = 0; i < 2; i++) {
        qc_split(v[i] * scale, &hi, &lo);
        x = hi * hi;
        old = csum;
        csum += x;
        frac1 += (old - csum) + x;
        x = 2.0 * hi * lo;
        old = csum;
        csum += x;
        frac2 += (old - csum) + x;
        frac3 += lo * lo;
    }
    h = sqrt(csum - 1.0 + (frac1 + frac2 + frac3));
    qc_split(h, &hi, &lo);
    x = -hi * hi;
    old = csum;
    csum += x;
    frac1 += (old - csum) + x;
    x = -2.0 * hi * lo;
    old = csum;
    csum += x;
    frac2 += (old - csum) + x;
    x = -lo * lo;
    old = csum;
    csum += x;
    frac3 += (old - csum) + x;
    x = csum - 1.0 + (frac1 + frac2 + frac3);
    return (h + x / (2.0 * h)) / scale;
}

/* `value ** exponent` for a Python float base >= 0 (C's pow; CPython's special cases agree
 * for a non-negative finite base). */
static inline double py_pow(double base, double exponent) { return pow(base, exponent); }

#endif
