/* Calling the casadi-generated scalar functions of the bench back ends (driver_backend.c, sensor_backend.c). */
#ifndef BENCH_CALLS_H
#define BENCH_CALLS_H

#include <stddef.h>

#define BENCH_MAX_ARG 16
#define BENCH_MAX_W 64

typedef int (*bench_fn)(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
typedef int (*bench_work_fn)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

/* f(in) into out (n_out results); the work arrays are on the stack (their sizes checked by bench_fits) */
static void bench_call(bench_fn f, const double* in, int n_in, double* out, int n_out)
{
    const casadi_real* arg[BENCH_MAX_ARG];
    casadi_real* res[BENCH_MAX_ARG];
    casadi_int iw[BENCH_MAX_W];
    casadi_real w[BENCH_MAX_W];
    for (int k = 0; k < n_in; ++k) arg[k] = &in[k];
    for (int k = 0; k < n_out; ++k) res[k] = &out[k];
    f(arg, res, iw, w, 0);
}

/* 1 if a generated function's work fits the stack arrays of bench_call */
static int bench_fits(bench_work_fn work)
{
    casadi_int a = 0, r = 0, iw = 0, w = 0;
    work(&a, &r, &iw, &w);
    return a <= BENCH_MAX_ARG && r <= BENCH_MAX_ARG && iw <= BENCH_MAX_W && w <= BENCH_MAX_W;
}

#endif
