/* Dense convex QP of the MPC's constrained iterations: Goldfarb-Idnani dual active set, plain C99, libc + libm.
 *
 *     min 0.5 z'Hz + g'z   s.t.  lb <= z <= ub,  lbA <= A z <= ubA      (H symmetric positive definite)
 *
 * Exact to rounding: it ends on the optimum's active set (finite termination), so it gives the same answer as
 * any other exact QP solver (qpOASES, tests/test_controller_c.py).  Limits count iterations, never time.
 */
#ifndef IPMCCTL_QP_H
#define IPMCCTL_QP_H

#define IPMCCTL_QP_OK 0
#define IPMCCTL_QP_INFEASIBLE 1
#define IPMCCTL_QP_MAX_ITER 2
#define IPMCCTL_QP_NOT_CONVEX 3
#define IPMCCTL_QP_TOO_LARGE 4

#define IPMCCTL_QP_MAX_N 40   /* variables */
#define IPMCCTL_QP_MAX_M 160  /* general (two-sided) constraint rows */

/* H: n x n column-major; A: m x n column-major; bounds may be +-HUGE_VAL (no bound).
 * z: the solution (n); *iterations: the active-set changes it took.  Returns an IPMCCTL_QP_* code. */
int ipmcctl_qp_solve(int n, int m, const double* H, const double* g, const double* A, const double* lb,
                     const double* ub, const double* lbA, const double* ubA, int max_iter, double* z,
                     int* iterations);

#endif
