/* Goldfarb-Idnani dual active-set QP (D. Goldfarb, A. Idnani, Math. Programming 27, 1983), dense, small.
 *
 * Starts from the unconstrained minimiser -H^-1 g and adds the most violated constraint one at a time,
 * dropping active ones whose multiplier would turn negative; every iterate is optimal for the constraints
 * active so far, so it ends on the true active set.  The step directions are solved afresh from the active
 * normals each iteration (n <= 40: a few microseconds), not updated by Givens rotations: simpler to get right,
 * and exact to rounding.  A constraint that depends on the active ones (its direction's part outside their span
 * is rounding) gets no primal step, and the answer is checked against every constraint before it is returned:
 * an infeasible QP is reported as such, never answered (benchmarks/bench_qp.py found 121 of 10^5 closed-loop QPs
 * answered with constraints broken by up to 1.3 before).  All work arrays are on the stack; no allocation.
 */
#include "ipmcctl_qp.h"

#include <math.h>
#include <string.h>

#define MAXN IPMCCTL_QP_MAX_N
#define DEPENDENT 1e-12 /* n_p' dz below this fraction of n_p' H^-1 n_p: n_p depends on the active normals */
#define FEASIBLE 1e-9   /* a constraint holds within this (relative to 1 + |bound|) */

/* L L' = M (n x n column-major, lower triangle used); 0 if M is not positive definite */
static int cholesky(int n, const double* M, double* L)
{
    for (int j = 0; j < n; ++j) {
        double d = M[j + j * n];
        for (int k = 0; k < j; ++k) d -= L[j + k * n] * L[j + k * n];
        if (!(d > 0.0) || !isfinite(d)) return 0;
        d = sqrt(d);
        L[j + j * n] = d;
        for (int i = j + 1; i < n; ++i) {
            double s = M[i + j * n];
            for (int k = 0; k < j; ++k) s -= L[i + k * n] * L[j + k * n];
            L[i + j * n] = s / d;
        }
        for (int i = 0; i < j; ++i) L[i + j * n] = 0.0;
    }
    return 1;
}

/* x = (L L')^-1 b */
static void chol_solve(int n, const double* L, const double* b, double* x)
{
    for (int i = 0; i < n; ++i) {
        double s = b[i];
        for (int k = 0; k < i; ++k) s -= L[i + k * n] * x[k];
        x[i] = s / L[i + i * n];
    }
    for (int i = n - 1; i >= 0; --i) {
        double s = x[i];
        for (int k = i + 1; k < n; ++k) s -= L[k + i * n] * x[k];
        x[i] = s / L[i + i * n];
    }
}

typedef struct {
    int n, m;
    const double *A, *lb, *ub, *lbA, *ubA;
} Problem;

/* constraint j as n_j' z >= b_j: rows 0..n-1 lower bounds, n..2n-1 upper bounds (negated), then the general
 * rows' lower sides and their upper sides (negated).  Returns 0 where the side is absent (an infinite bound). */
static int constraint(const Problem* P, int j, double* normal, double* b)
{
    int n = P->n, m = P->m;
    double sign = 1.0, bound;
    memset(normal, 0, sizeof(double) * (size_t)n);
    if (j < 2 * n) {
        int i = j % n;
        sign = j < n ? 1.0 : -1.0;
        bound = j < n ? P->lb[i] : P->ub[i];
        normal[i] = sign;
    } else {
        int r = (j - 2 * n) % m;
        sign = j < 2 * n + m ? 1.0 : -1.0;
        bound = j < 2 * n + m ? P->lbA[r] : P->ubA[r];
        for (int i = 0; i < n; ++i) normal[i] = sign * P->A[r + i * m];
    }
    if (isinf(bound) && sign * bound < 0) return 0;
    *b = sign * bound;
    return 1;
}

static double dot(int n, const double* a, const double* b)
{
    double s = 0.0;
    for (int i = 0; i < n; ++i) s += a[i] * b[i];
    return s;
}

/* The working set: the problem, H^-1, the active constraints' normals, H^-1 times them and their multipliers */
typedef struct {
    Problem P;
    double Hinv[MAXN * MAXN];
    double NA[MAXN][MAXN], HN[MAXN][MAXN], u[MAXN];
    int act[MAXN], q;
} ActiveSet;

/* the most violated inactive constraint at z (its normal in np, its bound in *bp), or -1 if none is */
static int most_violated(const ActiveSet* S, const double* z, double* np, double* bp)
{
    int n = S->P.n, total = 2 * (n + S->P.m), p = -1;
    double worst = 0.0;
    for (int j = 0; j < total; ++j) {
        int active = 0;
        for (int a = 0; a < S->q; ++a) active |= S->act[a] == j;
        double b;
        if (active || !constraint(&S->P, j, np, &b)) continue;
        double s = dot(n, np, z) - b;
        if (s < -1e-10 * (1.0 + fabs(b)) && s < worst) { worst = s; p = j; }
    }
    if (p >= 0) constraint(&S->P, p, np, bp);
    return p;
}

/* r = (N' H^-1 N)^-1 N' H^-1 n_p, dz = H^-1 n_p - H^-1 N r (v = H^-1 n_p); 0 if N' H^-1 N is singular */
static int step_direction(const ActiveSet* S, const double* v, double* dz, double* r)
{
    int n = S->P.n, q = S->q;
    double M[MAXN * MAXN], LM[MAXN * MAXN], rhs[MAXN];
    for (int a = 0; a < q; ++a) {
        rhs[a] = dot(n, S->NA[a], v);
        for (int b2 = 0; b2 < q; ++b2) M[a + b2 * q] = dot(n, S->NA[a], S->HN[b2]);
    }
    if (q > 0) {
        if (!cholesky(q, M, LM)) return 0;
        chol_solve(q, LM, rhs, r);
    }
    memcpy(dz, v, sizeof(double) * (size_t)n);
    for (int a = 0; a < q; ++a)
        for (int i = 0; i < n; ++i) dz[i] -= S->HN[a][i] * r[a];
    return 1;
}

/* constraint p (normal np, H^-1 np = v) joins the active set with multiplier up */
static void add_active(ActiveSet* S, int p, double up, const double* np, const double* v)
{
    int q = S->q, n = S->P.n;
    S->act[q] = p;
    S->u[q] = up;
    memcpy(S->NA[q], np, sizeof(double) * (size_t)n);
    memcpy(S->HN[q], v, sizeof(double) * (size_t)n);
    ++S->q;
}

/* active constraint l leaves the active set */
static void drop_active(ActiveSet* S, int l)
{
    int n = S->P.n;
    for (int a = l; a + 1 < S->q; ++a) {
        S->act[a] = S->act[a + 1];
        S->u[a] = S->u[a + 1];
        memcpy(S->NA[a], S->NA[a + 1], sizeof(double) * (size_t)n);
        memcpy(S->HN[a], S->HN[a + 1], sizeof(double) * (size_t)n);
    }
    --S->q;
}

/* 1 if z breaks any constraint, active ones included, by more than rounding: never an answer that does not hold */
static int violated(const Problem* P, const double* z)
{
    double normal[MAXN], b;
    for (int j = 0; j < 2 * (P->n + P->m); ++j)
        if (constraint(P, j, normal, &b) && dot(P->n, normal, z) - b < -FEASIBLE * (1.0 + fabs(b))) return 1;
    return 0;
}

/* the checks, H^-1 and the unconstrained minimiser z = -H^-1 g: IPMCCTL_QP_OK or why not */
static int start(ActiveSet* S, const double* H, const double* g, double* z)
{
    int n = S->P.n, m = S->P.m;
    double L[MAXN * MAXN], e[MAXN];
    if (n < 1 || n > MAXN || m < 0 || m > IPMCCTL_QP_MAX_M) return IPMCCTL_QP_TOO_LARGE;
    for (int i = 0; i < n; ++i)
        if (S->P.lb[i] > S->P.ub[i]) return IPMCCTL_QP_INFEASIBLE;
    for (int r0 = 0; r0 < m; ++r0)
        if (S->P.lbA[r0] > S->P.ubA[r0]) return IPMCCTL_QP_INFEASIBLE;
    if (!cholesky(n, H, L)) return IPMCCTL_QP_NOT_CONVEX;
    for (int j = 0; j < n; ++j) {
        memset(e, 0, sizeof e);
        e[j] = 1.0;
        chol_solve(n, L, e, S->Hinv + j * n);
    }
    chol_solve(n, L, g, z);
    for (int i = 0; i < n; ++i) z[i] = -z[i];
    return IPMCCTL_QP_OK;
}

int ipmcctl_qp_solve(int n, int m, const double* H, const double* g, const double* A, const double* lb,
                     const double* ub, const double* lbA, const double* ubA, int max_iter, double* z,
                     int* iterations)
{
    ActiveSet S; /* not cleared: q counts what is set */
    double np[MAXN], v[MAXN], dz[MAXN], r[MAXN], bp = 0.0;
    S.P = (Problem){n, m, A, lb, ub, lbA, ubA};
    S.q = 0;
    int it = 0, p, rc = start(&S, H, g, z);
    *iterations = 0;
    if (rc != IPMCCTL_QP_OK) return rc;
    while ((p = most_violated(&S, z, np, &bp)) >= 0) {
        for (int i = 0; i < n; ++i) v[i] = dot(n, S.Hinv + i * n, np); /* Hinv symmetric: row i = column i */
        double full = dot(n, np, v), up = 0.0;
        for (;;) {
            if (++it > max_iter) { *iterations = it; return IPMCCTL_QP_MAX_ITER; }
            if (!step_direction(&S, v, dz, r)) { *iterations = it; return IPMCCTL_QP_INFEASIBLE; }
            double t1 = HUGE_VAL, t2 = HUGE_VAL;
            int l = -1;
            for (int a = 0; a < S.q; ++a)
                if (r[a] > 0.0 && S.u[a] / r[a] < t1) { t1 = S.u[a] / r[a]; l = a; }
            /* a primal step only where n_p has a part outside the active normals' span that is not rounding:
             * a step of 1e12 along a direction of 1e-12 would break the active constraints it should keep */
            double zn = dot(n, dz, np);
            if (zn > DEPENDENT * full) t2 = -(dot(n, np, z) - bp) / zn;
            if (isinf(t1) && isinf(t2)) { *iterations = it; return IPMCCTL_QP_INFEASIBLE; }
            double t = t2 < t1 ? t2 : t1;
            if (!isinf(t2))
                for (int i = 0; i < n; ++i) z[i] += t * dz[i];
            for (int a = 0; a < S.q; ++a) S.u[a] -= t * r[a];
            up += t;
            if (t2 <= t1) { /* full step: p joins the active set */
                add_active(&S, p, up, np, v);
                break;
            }
            drop_active(&S, l); /* partial step: constraint l leaves the active set, p is tried again */
        }
    }
    *iterations = it;
    for (int i = 0; i < n; ++i)
        if (!isfinite(z[i])) return IPMCCTL_QP_INFEASIBLE;
    return violated(&S.P, z) ? IPMCCTL_QP_INFEASIBLE : IPMCCTL_QP_OK;
}
