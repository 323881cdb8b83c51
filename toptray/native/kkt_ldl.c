/*
 * kkt_ldl.c -- a sparse LDL^T factorization for IPOPT's KKT systems, behind the calling
 * convention of IPOPT's Pardiso interface (linear_solver "pardiso", pardisolib this library).
 * See toptray/linear_solver.py for why, how it is built and what was measured.
 *
 * IPOPT hands the symmetric KKT matrix K (its upper triangle, rows in CSR, 1-based) and asks
 * for: phase 11 (analysis), 22 (numerical factorization and inertia), 33 (solves), -1 (free).
 *
 *   Analysis:  a minimum-degree ordering of K's pattern (rows denser than 10 sqrt(n) last; a
 *              row without a positive diagonal entry only after one of its neighbours),
 *              cached per pattern: every solve of one NLP has the same KKT pattern, so the
 *              ordering is computed once per process and NLP; then the elimination tree, the
 *              column counts of L and the pattern of every row of L (the up-looking algorithm
 *              of QDLDL, Stellato et al., its symbolic part done once here, not in every
 *              factorization).
 *   Factor:    K + E = P^T L D L^T P without pivoting, E the static regularization
 *              E_kk = sign_k STATIC_EPS, sign_k = +1 where K_kk > 0, else -1 (zero diagonal:
 *              constraint rows), so that the saddle-point matrix factors as a quasi-definite
 *              one; a pivot with |d_k| < DYNAMIC_EPS is replaced by sign_k DYNAMIC_DELTA.
 *              The inertia reported to IPOPT (positive, negative eigenvalues) is the count of
 *              the signs of D, that of K + E by Sylvester's law of inertia.
 *   Solve:     x = (K + E)^-1 b, then iterative refinement against K itself,
 *              x += (K + E)^-1 (b - K x), until |b - K x|_inf <= REFINE_TOL (|K x|_inf + |b|_inf),
 *              or the residual stops halving, or REFINE_MAX steps.
 *   Inertia prediction (only where built with -DPREDICT_INERTIA=1, a library of its own): IPOPT
 *              factorizes each iteration's matrix first unperturbed and, where its inertia is
 *              wrong, again with the Hessian block perturbed (delta_w I, from a third of the
 *              last iteration's perturbation), so an iteration that needed the perturbation
 *              cost two factorizations or more. A factorization call whose entries off the
 *              diagonal differ from the last call's is a new iteration's (one whose differ only
 *              on the diagonal: a retry with a perturbation); where the iteration before made
 *              two or more calls, the new matrix is reported with a wrong inertia (all
 *              eigenvalues negative) without being factorized, and IPOPT perturbs it at once.
 *              Should IPOPT solve with such a matrix nonetheless, it is factorized first.
 *              IPOPT's perturbation then decreases by its factor of 3 an iteration until a
 *              larger one is needed: the same iteration as IPOPT's, but for a perturbation of
 *              at most a third of the last one where IPOPT's would have found none needed.
 * No perturbed pivots are reported (IPARM(14) = 0) and no refinement steps (IPARM(7) = 0):
 * IPOPT checks the residuals of its own solves and regularizes the system where they fail.
 * Limitation: without pivoting, a factorization of K with an indefinite Hessian block can grow
 * without bound, and refinement cannot repair it; toptray therefore uses this library for
 * IPOPT's limited-memory BFGS tries (positive definite), its warm starts, its monotone try and
 * the free-middle re-solve's exact-Hessian first try (which falls back on limited-memory BFGS),
 * and MUMPS for the exact-Hessian try with the adaptive barrier and for the robot NLP (see
 * docs/measurements.md). A remedy would be 2x2 (Bunch-Kaufman) pivots.
 * Not thread-safe across solves that share one handle (IPOPT's use); the ordering cache is
 * guarded by a mutex.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define STATIC_EPS 1e-10
#define DYNAMIC_EPS 1e-13
#define DYNAMIC_DELTA 2e-7
#define REFINE_MAX 8
#define REFINE_TOL 1e-13 /* 1e-15 until 2026-12-24: toptray/linear_solver.py */
#define CACHE_SIZE 32
#ifndef PREDICT_INERTIA
#define PREDICT_INERTIA 0
#endif

typedef struct {
    int n, nnz;           /* order of K, entries of its upper triangle as given */
    int *perm, *iperm;    /* perm[new] = old, iperm[old] = new */
    int *Ap, *Ai, *map;   /* permuted upper triangle in CSC, diagonal first in each column;
                             map[p] = slot of K's entry p */
    double *Ax;
    int *Kp, *Kj;         /* K's pattern 0-based (the same entries in the same order) */
    int *etree, *Lnz, *Lp, *Li;
    int *Rp, *Ri;         /* the columns of row k of L in the order they are eliminated */
    double *Lx, *D, *Dinv;
    signed char *sign, *mark;
    int *iwork;           /* 2 n */
    double *y, *r, *x;    /* n each */
    int neg;              /* negative pivots of the last factorization */
    double *last;         /* PREDICT_INERTIA: the values of the last factorization call (nnz) */
    int calls;            /* ... calls since the last new matrix (-1: none yet) */
    int stale;            /* ... the matrix was reported, not factorized */
} Factor;

static struct { uint64_t hash; int n; int *perm; } cache[CACHE_SIZE];
static int cache_next = 0;
static pthread_mutex_t cache_lock = PTHREAD_MUTEX_INITIALIZER;

/* a hash of K's pattern and of which diagonal entries are positive (what the ordering uses) */
static uint64_t pattern_hash(int n, const int *ia, const int *ja, const double *a) {
    uint64_t h = 1469598103934665603ULL; /* FNV-1a */
    for (int i = 0; i <= n; i++) { h ^= (uint64_t)(uint32_t)ia[i]; h *= 1099511628211ULL; }
    for (int p = 0; p < ia[n] - 1; p++) {
        uint32_t v = (uint32_t)ja[p] * 2u + (uint32_t)(a[p] > 0);
        h ^= (uint64_t)v; h *= 1099511628211ULL;
    }
    return h;
}

/* Minimum-degree ordering of the graph of K's pattern, the elimination graph kept as bit sets
 * (n^2 / 8 bytes); nodes of degree > 10 sqrt(n) (dense rows) are left out and ordered last.
 * A node without a positive diagonal entry (a constraint row: its diagonal is 0 or -delta_c)
 * is eligible only once a neighbour has been eliminated before it, so that its pivot is not
 * the static regularization alone (-STATIC_EPS, whose inverse would multiply the rest of the
 * factorization by 1e10) but the Schur complement -J H^-1 J^T of what was eliminated. */
static int min_degree(int n, const int *ia, const int *ja, const double *a, int *perm) {
    size_t W = ((size_t)n + 63) / 64;
    uint64_t *adj = calloc((size_t)n * W, sizeof(uint64_t));
    int *deg = calloc(n, sizeof(int));
    char *gone = calloc(n, 1), *dense = calloc(n, 1), *eligible = calloc(n, 1);
    if (!adj || !deg || !gone || !dense || !eligible) {
        free(adj); free(deg); free(gone); free(dense); free(eligible);
        return -1;
    }
    for (int i = 0; i < n; i++)
        for (int p = ia[i] - 1; p < ia[i + 1] - 1; p++)
            if (ja[p] - 1 == i && a[p] > 0) eligible[i] = 1;
    for (int i = 0; i < n; i++)
        for (int p = ia[i] - 1; p < ia[i + 1] - 1; p++) {
            int j = ja[p] - 1;
            if (j != i) { deg[i]++; deg[j]++; }
        }
    int limit = (int)(10.0 * sqrt((double)n));
    if (limit < 16) limit = 16;
    for (int i = 0; i < n; i++) dense[i] = deg[i] > limit;
    for (int i = 0; i < n; i++)
        for (int p = ia[i] - 1; p < ia[i + 1] - 1; p++) {
            int j = ja[p] - 1;
            if (j == i || dense[i] || dense[j]) continue;
            adj[(size_t)i * W + j / 64] |= 1ULL << (j % 64);
            adj[(size_t)j * W + i / 64] |= 1ULL << (i % 64);
        }
    for (int i = 0; i < n; i++) {
        int d = 0;
        for (size_t w = 0; w < W; w++) d += __builtin_popcountll(adj[(size_t)i * W + w]);
        deg[i] = d;
    }
    /* the candidates (not eliminated, not dense, eligible) by degree: a bit set per degree, so
     * that the next pivot, of least degree and of these the lowest index, is found without a
     * scan of all nodes (which took most of the ordering's time: 5-8 ms at n = 2500) */
    uint64_t *bucket = calloc(((size_t)n + 1) * W, sizeof(uint64_t));
    int *count = calloc((size_t)n + 1, sizeof(int));
    if (!bucket || !count) {
        free(adj); free(deg); free(gone); free(dense); free(eligible); free(bucket); free(count);
        return -1;
    }
#define BUCKET_IN(i) (bucket[(size_t)deg[i] * W + (i) / 64] |= 1ULL << ((i) % 64), count[deg[i]]++)
#define BUCKET_OUT(i) (bucket[(size_t)deg[i] * W + (i) / 64] &= ~(1ULL << ((i) % 64)), count[deg[i]]--)
    for (int i = 0; i < n; i++)
        if (!dense[i] && eligible[i]) BUCKET_IN(i);
    int k = 0, least = 0;
    for (;;) {
        int best = -1;
        while (least <= n && count[least] == 0) least++;
        if (least <= n) {
            const uint64_t *bk = bucket + (size_t)least * W;
            for (size_t w = 0; w < W; w++)
                if (bk[w]) { best = (int)(w * 64) + __builtin_ctzll(bk[w]); break; }
        } else { /* only nodes without an eliminated neighbour left: any of them */
            int bd = 1 << 30;
            for (int i = 0; i < n; i++)
                if (!gone[i] && !dense[i] && deg[i] < bd) { bd = deg[i]; best = i; }
            if (best >= 0) { eligible[best] = 1; BUCKET_IN(best); }
        }
        if (best < 0) break;
        BUCKET_OUT(best);
        perm[k++] = best;
        gone[best] = 1;
        const uint64_t *ab = adj + (size_t)best * W;
        for (size_t w = 0; w < W; w++) {
            uint64_t bits = ab[w];
            while (bits) {
                int j = (int)(w * 64) + __builtin_ctzll(bits);
                bits &= bits - 1;
                uint64_t *aj = adj + (size_t)j * W;
                int d = 0;
                if (eligible[j]) BUCKET_OUT(j);
                eligible[j] = 1;
                for (size_t v = 0; v < W; v++) aj[v] |= ab[v]; /* j's neighbours gain best's */
                aj[j / 64] &= ~(1ULL << (j % 64));
                aj[best / 64] &= ~(1ULL << (best % 64));
                for (size_t v = 0; v < W; v++) d += __builtin_popcountll(aj[v]);
                deg[j] = d;
                BUCKET_IN(j);
                if (d < least) least = d;
            }
        }
    }
#undef BUCKET_IN
#undef BUCKET_OUT
    free(bucket); free(count);
    for (int i = 0; i < n; i++)
        if (dense[i]) perm[k++] = i;
    free(adj); free(deg); free(gone); free(dense); free(eligible);
    return 0;
}

static int ordering(int n, const int *ia, const int *ja, const double *a, int *perm) {
    uint64_t h = pattern_hash(n, ia, ja, a);
    int found = 0;
    pthread_mutex_lock(&cache_lock);
    for (int c = 0; c < CACHE_SIZE; c++)
        if (cache[c].perm && cache[c].n == n && cache[c].hash == h) {
            memcpy(perm, cache[c].perm, (size_t)n * sizeof(int));
            found = 1;
            break;
        }
    pthread_mutex_unlock(&cache_lock);
    if (found) return 0;
    if (min_degree(n, ia, ja, a, perm) != 0) return -1;
    int *copy = malloc((size_t)n * sizeof(int));
    if (!copy) return 0;
    memcpy(copy, perm, (size_t)n * sizeof(int));
    pthread_mutex_lock(&cache_lock);
    free(cache[cache_next].perm);
    cache[cache_next].perm = copy; cache[cache_next].n = n; cache[cache_next].hash = h;
    cache_next = (cache_next + 1) % CACHE_SIZE;
    pthread_mutex_unlock(&cache_lock);
    return 0;
}

static void factor_free(Factor *f) {
    if (!f) return;
    free(f->perm); free(f->iperm); free(f->Ap); free(f->Ai); free(f->map); free(f->Ax);
    free(f->etree); free(f->Lnz); free(f->Lp); free(f->Li); free(f->Lx); free(f->D); free(f->Dinv);
    free(f->sign); free(f->mark); free(f->iwork); free(f->y); free(f->r); free(f->x);
    free(f->Kp); free(f->Kj); free(f->Rp); free(f->Ri); free(f->last);
    free(f);
}

static Factor *analyse(int n, const int *ia, const int *ja, const double *a) {
    Factor *f = calloc(1, sizeof(Factor));
    if (!f) return NULL;
    f->n = n; f->nnz = ia[n] - 1;
    f->perm = malloc((size_t)n * sizeof(int)); f->iperm = malloc((size_t)n * sizeof(int));
    f->Ap = calloc((size_t)n + 1, sizeof(int)); f->map = malloc((size_t)(f->nnz + 1) * sizeof(int));
    f->etree = malloc((size_t)n * sizeof(int)); f->Lnz = calloc(n, sizeof(int));
    f->Lp = malloc(((size_t)n + 1) * sizeof(int)); f->iwork = malloc(2 * (size_t)n * sizeof(int));
    f->D = malloc((size_t)n * sizeof(double)); f->Dinv = malloc((size_t)n * sizeof(double));
    f->sign = malloc(n); f->mark = calloc(n, 1);
    f->y = calloc(n, sizeof(double)); f->r = malloc((size_t)n * sizeof(double)); f->x = malloc((size_t)n * sizeof(double));
    if (!f->perm || !f->iperm || !f->Ap || !f->map || !f->etree || !f->Lnz || !f->Lp || !f->iwork || !f->D
        || !f->Dinv || !f->sign || !f->mark || !f->y || !f->r || !f->x || ordering(n, ia, ja, a, f->perm) != 0) {
        factor_free(f);
        return NULL;
    }
    for (int i = 0; i < n; i++) f->iperm[f->perm[i]] = i;
    /* the permuted upper triangle: a diagonal slot in every column, then K's off-diagonal entries */
    int *count = f->iwork;
    for (int i = 0; i < n; i++) count[i] = 1;
    for (int i = 0; i < n; i++)
        for (int p = ia[i] - 1; p < ia[i + 1] - 1; p++) {
            int j = ja[p] - 1, a = f->iperm[i], b = f->iperm[j];
            if (j != i) count[a > b ? a : b]++;
        }
    for (int i = 0; i < n; i++) f->Ap[i + 1] = f->Ap[i] + count[i];
    f->Ai = malloc((size_t)f->Ap[n] * sizeof(int)); f->Ax = calloc((size_t)f->Ap[n], sizeof(double));
    if (!f->Ai || !f->Ax) { factor_free(f); return NULL; }
    int *next = f->iwork;
    for (int i = 0; i < n; i++) { f->Ai[f->Ap[i]] = i; next[i] = f->Ap[i] + 1; }
    for (int i = 0; i < n; i++)
        for (int p = ia[i] - 1; p < ia[i + 1] - 1; p++) {
            int j = ja[p] - 1, a = f->iperm[i], b = f->iperm[j];
            if (j == i) { f->map[p] = f->Ap[a]; continue; }
            int col = a > b ? a : b;
            f->Ai[next[col]] = a > b ? b : a;
            f->map[p] = next[col]++;
        }
    /* elimination tree and the number of entries in each column of L */
    int *work = f->iwork;
    for (int i = 0; i < n; i++) { work[i] = -1; f->etree[i] = -1; }
    for (int j = 0; j < n; j++) {
        work[j] = j;
        for (int p = f->Ap[j]; p < f->Ap[j + 1]; p++)
            for (int i = f->Ai[p]; work[i] != j; i = f->etree[i]) {
                if (f->etree[i] == -1) f->etree[i] = j;
                f->Lnz[i]++;
                work[i] = j;
            }
    }
    f->Lp[0] = 0;
    for (int i = 0; i < n; i++) f->Lp[i + 1] = f->Lp[i] + f->Lnz[i];
    size_t nL = (size_t)f->Lp[n];
    f->Li = malloc((nL + 1) * sizeof(int)); f->Lx = malloc((nL + 1) * sizeof(double));
    f->Rp = malloc(((size_t)n + 1) * sizeof(int)); f->Ri = malloc((nL + 1) * sizeof(int));
    f->Kp = malloc(((size_t)n + 1) * sizeof(int)); f->Kj = malloc(((size_t)f->nnz + 1) * sizeof(int));
    f->calls = -1;
    if (PREDICT_INERTIA) f->last = malloc(((size_t)f->nnz + 1) * sizeof(double));
    if (!f->Li || !f->Lx || !f->Rp || !f->Ri || !f->Kp || !f->Kj || (PREDICT_INERTIA && !f->last)) {
        factor_free(f);
        return NULL;
    }
    for (int i = 0; i <= n; i++) f->Kp[i] = ia[i] - 1;
    for (int p = 0; p < f->nnz; p++) f->Kj[p] = ja[p] - 1;
    /* the symbolic factorization: row k of L (its pattern by walks up the elimination tree from
     * the entries of column k of the permuted K, in an order in which each column comes after
     * those it depends on), and the row indices Li, the same for every factorization */
    int *path = f->iwork, *fill = f->iwork + n, m = 0;
    for (int i = 0; i < n; i++) fill[i] = f->Lp[i];
    for (int k = 0; k < n; k++) {
        int start = m;
        for (int p = f->Ap[k]; p < f->Ap[k + 1]; p++) {
            int i = f->Ai[p], len = 0;
            if (i == k || f->mark[i]) continue;
            for (; i != -1 && i < k && !f->mark[i]; i = f->etree[i]) { f->mark[i] = 1; path[len++] = i; }
            while (len) f->Ri[m++] = path[--len];
        }
        /* (processed last to first: the reverse of the order found) */
        for (int a = start, b = m - 1; a < b; a++, b--) { int t = f->Ri[a]; f->Ri[a] = f->Ri[b]; f->Ri[b] = t; }
        f->Rp[k] = start;
        for (int q = start; q < m; q++) { int c = f->Ri[q]; f->Li[fill[c]++] = k; f->mark[c] = 0; }
    }
    f->Rp[n] = m;
    return f;
}

/* K + E = P^T L D L^T P; returns 0, or -1 on a non-finite value */
static int factorize(Factor *f, const double *a) {
    int n = f->n;
    memset(f->Ax, 0, (size_t)f->Ap[n] * sizeof(double));
    for (int p = 0; p < f->nnz; p++) f->Ax[f->map[p]] += a[p];
    for (int k = 0; k < n; k++) {
        double d = f->Ax[f->Ap[k]];
        f->sign[k] = d > 0 ? 1 : -1;
        f->Ax[f->Ap[k]] = d + f->sign[k] * STATIC_EPS;
    }
    int *fill = f->iwork;
    const int *Lp = f->Lp, *Li = f->Li, *Ri = f->Ri;
    double *y = f->y, *Lx = f->Lx, *Dinv = f->Dinv;
    for (int i = 0; i < n; i++) fill[i] = Lp[i];
    f->neg = 0;
    for (int k = 0; k < n; k++) {
        /* row k of L: y = column k of K above the diagonal, then the eliminations of row k */
        double d = f->Ax[f->Ap[k]];
        for (int p = f->Ap[k] + 1; p < f->Ap[k + 1]; p++) y[f->Ai[p]] = f->Ax[p];
        for (int q = f->Rp[k]; q < f->Rp[k + 1]; q++) {
            int c = Ri[q], t = fill[c];
            double yc = y[c];
            for (int p = Lp[c]; p < t; p++) y[Li[p]] -= Lx[p] * yc;
            double l = yc * Dinv[c];
            Lx[t] = l;
            d -= yc * l;
            fill[c] = t + 1;
            y[c] = 0.0;
        }
        if (!isfinite(d)) return -1;
        if (fabs(d) < DYNAMIC_EPS) d = f->sign[k] * DYNAMIC_DELTA;
        f->D[k] = d;
        f->Dinv[k] = 1.0 / d;
        if (d < 0) f->neg++;
    }
    return 0;
}

/* x := (L D L^T)^-1 x, in the permuted order */
static void ldl_solve(const Factor *f, double *restrict x) {
    int n = f->n;
    const int *Lp = f->Lp, *Li = f->Li;
    const double *Lx = f->Lx, *Dinv = f->Dinv;
    for (int i = 0; i < n; i++) {
        double xi = x[i];
        for (int p = Lp[i]; p < Lp[i + 1]; p++) x[Li[p]] -= Lx[p] * xi;
    }
    for (int i = 0; i < n; i++) x[i] *= Dinv[i];
    for (int i = n - 1; i >= 0; i--) {
        double s = x[i];
        for (int p = Lp[i]; p < Lp[i + 1]; p++) s -= Lx[p] * x[Li[p]];
        x[i] = s;
    }
}

/* r := K x from the upper triangle (row i's entries: a column j >= i, and the mirror entry) */
static void kkt_multiply(const Factor *f, const double *restrict a, const double *restrict x, double *restrict r) {
    int n = f->n;
    const int *Kp = f->Kp, *Kj = f->Kj;
    for (int i = 0; i < n; i++) r[i] = 0.0;
    for (int i = 0; i < n; i++) {
        double xi = x[i], s = 0.0;
        for (int p = Kp[i]; p < Kp[i + 1]; p++) {
            int j = Kj[p];
            s += a[p] * x[j];
            if (j != i) r[j] += a[p] * xi;
        }
        r[i] += s;
    }
}

#define MAX_ABS(m, v) do { double v_ = fabs(v); if (v_ > (m)) (m) = v_; } while (0)

/* b := K^-1 b, refined against K (see the header) */
static void solve(Factor *f, const double *a, double *b) {
    int n = f->n;
    const int *iperm = f->iperm;
    double *x = f->x, *r = f->r, *t = f->y, bnorm = 0.0, previous = INFINITY;
    for (int i = 0; i < n; i++) { t[iperm[i]] = b[i]; MAX_ABS(bnorm, b[i]); }
    ldl_solve(f, t);
    for (int i = 0; i < n; i++) x[i] = t[iperm[i]];
    for (int step = 0; step < REFINE_MAX; step++) {
        double kx = 0.0, rnorm = 0.0;
        kkt_multiply(f, a, x, r);
        for (int i = 0; i < n; i++) { MAX_ABS(kx, r[i]); r[i] = b[i] - r[i]; MAX_ABS(rnorm, r[i]); }
        if (rnorm <= REFINE_TOL * (kx + bnorm) || rnorm > 0.5 * previous) break;
        previous = rnorm;
        for (int i = 0; i < n; i++) t[iperm[i]] = r[i];
        ldl_solve(f, t);
        for (int i = 0; i < n; i++) x[i] += t[iperm[i]];
    }
    for (int i = 0; i < n; i++) { b[i] = x[i]; t[i] = 0.0; }
}

/* PREDICT_INERTIA (see the header): whether the factorization call with values a is a new
 * iteration's matrix after an iteration of two or more calls; remembers a for the next call */
static int predicted_wrong(Factor *f, const double *a) {
    int fresh = f->calls < 0;
    for (int i = 0; i < f->n && !fresh; i++)
        for (int p = f->Kp[i]; p < f->Kp[i + 1]; p++)
            if (f->Kj[p] != i && a[p] != f->last[p]) { fresh = 1; break; }
    memcpy(f->last, a, (size_t)f->nnz * sizeof(double));
    int predict = fresh && f->calls >= 2;
    if (fresh) f->calls = 0;
    f->calls++;
    return predict;
}

/* ---- the Pardiso calling convention as IPOPT's interface uses it ---- */

void pardiso_ipopt_newinterface(void) {}

void pardisoinit(void *pt, const int *mtype, const int *solver, int *iparm, double *dparm, int *error) {
    (void)mtype; (void)solver; (void)dparm;
    memset(pt, 0, 64 * sizeof(void *));
    memset(iparm, 0, 64 * sizeof(int));
    *error = 0;
}

void pardiso(void *pt, const int *maxfct, const int *mnum, const int *mtype, const int *phase, const int *n,
             const double *a, const int *ia, const int *ja, const int *perm, const int *nrhs, int *iparm,
             const int *msglvl, double *b, double *x, int *error, double *dparm) {
    (void)maxfct; (void)mnum; (void)mtype; (void)perm; (void)msglvl; (void)x; (void)dparm;
    Factor **handle = (Factor **)pt;
    int ph = *phase;
    *error = 0;
    if (ph == -1) { factor_free(*handle); *handle = NULL; return; }
    if (ph == 11 || ph == 12 || ph == 13) {
        factor_free(*handle);
        *handle = analyse(*n, ia, ja, a);
        if (!*handle) { *error = -2; return; } /* Pardiso's "not enough memory" */
    }
    Factor *f = *handle;
    if (!f) { *error = -1; return; }
    if (ph == 12 || ph == 13 || ph == 22 || ph == 23) {
        if (PREDICT_INERTIA && predicted_wrong(f, a) && ph == 22) {
            f->stale = 1;
            iparm[13] = 0;
            iparm[21] = 0;
            iparm[22] = f->n;
            return;
        }
        f->stale = 0;
        if (factorize(f, a) != 0) { *error = -4; return; } /* IPOPT: singular, regularize */
        iparm[13] = 0;
        iparm[21] = f->n - f->neg;
        iparm[22] = f->neg;
    }
    if (ph == 13 || ph == 23 || ph == 33) {
        if (f->stale) {
            f->stale = 0;
            if (factorize(f, a) != 0) { *error = -4; return; }
        }
        for (int k = 0; k < *nrhs; k++) solve(f, a, b + (size_t)k * f->n);
        iparm[6] = 0;
    }
}
