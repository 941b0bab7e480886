/* liptorch native animation kernel: the per-frame lips of liptorch.animation.animator.LipAnimator, fused.
 *
 * One frame is: motion-PCA contours -> arc-length resampling of the outer contours -> section
 * planes -> nearest inner-contour points (exact, every segment) -> [1/4 1/2 1/4] smoothing with
 * the shift cap -> plane turn -> curve samples -> contact detection (four group boxes per lip)
 * -> contact correction of flagged frames.  Every formula mirrors the PyTorch reference in
 * liptorch/{contours,sections,thickness,animate}.py line by line (same clamps, same epsilons,
 * same tie rules), so the two agree to rounding; tests/test_native.py checks that.  The kernel
 * computes in double whatever the input dtype; frames run in parallel with OpenMP.
 *
 * Build: cc -O3 -fopenmp -fPIC -shared lipanim.c -lm (liptorch/animation/native.py does it on first use).
 */
#define _GNU_SOURCE
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include <stddef.h>

typedef struct {
    int32_t P;                 /* PCA components */
    int32_t n_ou, n_ol, n_iu, n_il; /* contour sizes, in this order in mean/comp */
    int32_t R;                 /* resampled outer contour points */
    int32_t n_upper, n_lower;  /* sections per lip; S = n_upper + n_lower + 2 */
    int32_t M, mv;             /* samples per section, visible samples */
    int32_t turn_iters, smooth_passes;
    int32_t contact, contact_passes;
    int32_t G;                 /* contact groups per lip */
    double depth_c, blend_x, max_shift, tol;
    const double *mean;        /* (3N) */
    const double *comp;        /* (P, 3N) */
    const double *origin, *up, *front; /* (3) */
    const double *x;           /* (S) */
    const double *plane_ext;   /* (S, 2) extreme point that defines the planes */
    const double *ab_fit;      /* (S, M, 2) */
    const double *ab_meet;     /* (S, M, 2) */
    const double *meet_ext;    /* (S, 2) */
    const uint8_t *grp_upper;  /* (n_upper + 2, G) */
    const uint8_t *grp_lower;  /* (n_lower + 2, G) */
} Rig;

/* The Rig layout, for liptorch/animation/native.py to check its ctypes mirror against at load time (no
 * hand-bumped ABI number): the struct's size, and per field in declaration order its name,
 * offset and size. */
#define RIG_FIELDS(X) X(P) X(n_ou) X(n_ol) X(n_iu) X(n_il) X(R) X(n_upper) X(n_lower) X(M) X(mv) \
    X(turn_iters) X(smooth_passes) X(contact) X(contact_passes) X(G) X(depth_c) X(blend_x) X(max_shift) X(tol) \
    X(mean) X(comp) X(origin) X(up) X(front) X(x) X(plane_ext) X(ab_fit) X(ab_meet) X(meet_ext) X(grp_upper) \
    X(grp_lower)
#define RIG_NAME(f) #f ","
#define RIG_OFFSET(f) (int64_t)offsetof(Rig, f),
#define RIG_SIZE(f) (int64_t)sizeof(((Rig *)0)->f),
static const int64_t rig_offsets[] = {RIG_FIELDS(RIG_OFFSET)};
static const int64_t rig_sizes[] = {RIG_FIELDS(RIG_SIZE)};

int64_t lipanim_rig_size(void) { return (int64_t)sizeof(Rig); }
/* "P,n_ou,...,grp_lower," */
const char *lipanim_rig_fields(void) { return RIG_FIELDS(RIG_NAME); }
/* writes min(n, number of fields) offsets and sizes; returns the number of fields */
int lipanim_rig_offsets(int64_t *offsets, int64_t *sizes, int n) {
    const int nf = (int)(sizeof(rig_offsets) / sizeof(rig_offsets[0]));
    for (int i = 0; i < n && i < nf; i++) {
        offsets[i] = rig_offsets[i];
        sizes[i] = rig_sizes[i];
    }
    return nf;
}

/* ------------------------------------------------------------------ small vector helpers */
typedef struct { double x, y, z; } V3;

static inline V3 v3(const double *p) { V3 r = {p[0], p[1], p[2]}; return r; }
static inline V3 add(V3 a, V3 b) { V3 r = {a.x + b.x, a.y + b.y, a.z + b.z}; return r; }
static inline V3 scale(V3 a, double s) { V3 r = {a.x * s, a.y * s, a.z * s}; return r; }
static inline V3 neg(V3 a) { V3 r = {-a.x, -a.y, -a.z}; return r; }
static inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline V3 cross(V3 a, V3 b) {
    V3 r = {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
    return r;
}
static inline V3 unit(V3 v) { return scale(v, 1.0 / sqrt(dot(v, v) + 1e-30)); }
static inline double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* atan2 to double precision, about 4x faster than glibc's: t = min/max of |x|, |y| in [0, 1] is
 * reduced by the nearest table point c = k/32 through atan t = atan c + atan u,
 * u = (t − c)/(1 + t·c), |u| ≤ 1/64, whose odd series to u⁹ is exact to 1e-18. */
#define ATAN_K 32
static double atan_tab[ATAN_K + 1];

static void atan_init(void) { /* called once, when the library is loaded (tables_init) */
    for (int k = 0; k <= ATAN_K; k++) atan_tab[k] = atan((double)k / ATAN_K);
}

static inline double fast_atan2(double y, double x) { /* branch-free: vectorises */
    double ax = fabs(x), ay = fabs(y);
    int swap = ay > ax;
    double num = swap ? ax : ay, den = swap ? ay : ax;
    double t = num / (den > 0.0 ? den : 1.0); /* in [0, 1]; 0 at the origin */
    t = t <= 1.0 ? t : 1.0;                   /* NaN: keeps the table index valid (result: NaN below) */
    int k = (int)(t * ATAN_K + 0.5);
    double c = (double)k * (1.0 / ATAN_K);
    double u = (t - c) / (1.0 + t * c), u2 = u * u;
    double a = atan_tab[k] + u * (1.0 - u2 * (1.0 / 3 - u2 * (1.0 / 5 - u2 * (1.0 / 7 - u2 * (1.0 / 9)))));
    a = swap ? M_PI_2 - a : a;
    a = x < 0.0 ? M_PI - a : a;
    a = y < 0.0 ? -a : a;
    return ((x == x) & (y == y)) ? a : x + y;
}

/* sin and cos to double precision: θ = c + δ with c = k/64 from a table, |δ| ≤ 1/128, and the
 * Taylor series of sin δ to δ⁷ and cos δ to δ⁸ (exact to 1e-24).  The angles here are about the
 * cylinder axis, |θ| ≤ π. */
#define TRIG_K 64
#define TRIG_N (8 * TRIG_K + 1) /* c ∈ [−4, 4] */
static double trig_sin[TRIG_N], trig_cos[TRIG_N];

static void trig_init(void) {
    for (int i = 0; i < TRIG_N; i++) {
        double c = (double)(i - 4 * TRIG_K) / TRIG_K;
        trig_sin[i] = sin(c);
        trig_cos[i] = cos(c);
    }
}

static inline void fast_sincos(double th, double *sn, double *cs) { /* |θ| ≤ 4; branch-free */
    double tc = th > -4.0 ? (th < 4.0 ? th : 4.0) : -4.0; /* NaN → −4: index valid, result NaN below */
    int k = (int)floor(tc * TRIG_K + 0.5);
    double d = th - (double)k * (1.0 / TRIG_K), d2 = d * d;
    double sd = d * (1.0 - d2 * (1.0 / 6 - d2 * (1.0 / 120 - d2 * (1.0 / 5040))));
    double cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24 - d2 * (1.0 / 720 - d2 * (1.0 / 40320))));
    double sc = trig_sin[k + 4 * TRIG_K], cc = trig_cos[k + 4 * TRIG_K];
    *sn = sc * cd + cc * sd;
    *cs = cc * cd - sc * sd;
}

/* the tables are filled once when the library is loaded, before any call can read them */
__attribute__((constructor)) static void tables_init(void) {
    atan_init();
    trig_init();
}

typedef struct { V3 o, front, side, up; } Frame;

/* the frame's components as scalars, for loops the compiler vectorises */
#define FRAME_SCALARS(f)                                                                                    \
    const double ox = (f)->o.x, oy = (f)->o.y, oz = (f)->o.z;                                              \
    const double fx = (f)->front.x, fy = (f)->front.y, fz = (f)->front.z;                                  \
    const double sx = (f)->side.x, sy = (f)->side.y, sz = (f)->side.z;                                     \
    const double ux = (f)->up.x, uy = (f)->up.y, uz = (f)->up.z

/* (r, θ, z) of n points spaced `stride` doubles apart (vectorised over the points) */
static void cyl_batch(const Frame *f, const double *restrict p, int stride, int n, double *restrict r,
                      double *restrict th, double *restrict z) {
    FRAME_SCALARS(f);
#pragma omp simd
    for (int i = 0; i < n; i++) {
        const double *q = p + (size_t)stride * i;
        double dx = q[0] - ox, dy = q[1] - oy, dz = q[2] - oz;
        double x = dx * fx + dy * fy + dz * fz, y = dx * sx + dy * sy + dz * sz;
        r[i] = sqrt(x * x + y * y + 1e-30);
        th[i] = fast_atan2(y, x);
        z[i] = dx * ux + dy * uy + dz * uz;
    }
}

/* Turn n section planes toward their (θ, z) targets (thickness.turn_toward), vectorised over the
 * sections.  p_o, e_d, e_h: (n, 3); depth, target θ·r_ref (tq_th), z (tq_z), the normalised
 * extreme point (ab_star, (n, 2)), h: (n); r_t, sn, cs: (n) scratch. */
static void turn_batch(const Frame *f, double r_ref, int iters, int n, const double *restrict p_o,
                       const double *restrict e_d, const double *restrict depth, const double *restrict tq_th,
                       const double *restrict tq_z, const double *restrict ab_star, double *restrict e_h,
                       double *restrict h, double *restrict r_t, double *restrict sn, double *restrict cs) {
    FRAME_SCALARS(f);
#pragma omp simd
    for (int i = 0; i < n; i++) {
        double dx = p_o[3 * i] - ox, dy = p_o[3 * i + 1] - oy, dz = p_o[3 * i + 2] - oz;
        double x = dx * fx + dy * fy + dz * fz, y = dx * sx + dy * sy + dz * sz;
        r_t[i] = sqrt(x * x + y * y + 1e-30);
        double s_, c_;
        fast_sincos(tq_th[i] / r_ref, &s_, &c_);
        sn[i] = s_;
        cs[i] = c_;
    }
    for (int it = 0; it < iters; it++) {
#pragma omp simd
        for (int i = 0; i < n; i++) {
            const double nx = -e_d[3 * i], ny = -e_d[3 * i + 1], nz = -e_d[3 * i + 2];
            const double px = p_o[3 * i], py = p_o[3 * i + 1], pz = p_o[3 * i + 2];
            double rt = r_t[i], z = tq_z[i];
            double tx = ox + rt * (cs[i] * fx + sn[i] * sx) + z * ux;
            double ty = oy + rt * (cs[i] * fy + sn[i] * sy) + z * uy;
            double tz = oz + rt * (cs[i] * fz + sn[i] * sz) + z * uz;
            double vx = tx - px, vy = ty - py, vz = tz - pz;
            double vn = vx * nx + vy * ny + vz * nz;
            double qx = vx - vn * nx, qy = vy - vn * ny, qz = vz - vn * nz;
            double hh = sqrt(qx * qx + qy * qy + qz * qz + 1e-30);
            double ex = qx / hh, ey = qy / hh, ez = qz / hh;
            e_h[3 * i] = ex;
            e_h[3 * i + 1] = ey;
            e_h[3 * i + 2] = ez;
            h[i] = hh;
            /* the extreme point's radius is the next iteration's target radius */
            double ad = ab_star[2 * i] * depth[i], bh = ab_star[2 * i + 1] * hh;
            double gx = px + ad * e_d[3 * i] + bh * ex - ox;
            double gy = py + ad * e_d[3 * i + 1] + bh * ey - oy;
            double gz = pz + ad * e_d[3 * i + 2] + bh * ez - oz;
            double lx = gx * fx + gy * fy + gz * fz, ly = gx * sx + gy * sy + gz * sz;
            r_t[i] = sqrt(lx * lx + ly * ly + 1e-30);
        }
    }
}

/* index of the segment for xq in increasing xs: searchsorted(right) − 1, clamped to [0, n−2] */
static inline int segment(const double *xs, int n, double xq) {
    int lo = 0, hi = n; /* first index with xs > xq */
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (xs[mid] <= xq) lo = mid + 1; else hi = mid;
    }
    int i = lo - 1;
    return i < 0 ? 0 : (i > n - 2 ? n - 2 : i);
}

/* interp_monotone: weight of xs[i+1] */
static inline double interp_w(const double *xs, int i, double xq) {
    double d = xs[i + 1] - xs[i];
    return clamp((xq - xs[i]) / (d > 1e-12 ? d : 1e-12), 0.0, 1.0);
}

/* torch.linspace(0, 1, n)[k] */
static inline double linspace01(int n, int k) {
    double step = 1.0 / (n - 1);
    return k < n / 2 ? step * k : 1.0 - step * (n - 1 - k);
}

/* ------------------------------------------------------------------ per-thread workspace */
typedef struct {
    double *c, *pts;                   /* coeffs (P), contour points (3N) */
    double *ou, *ol;                   /* resampled (R, 3) */
    double *s;                         /* arc length (max N) */
    double *xu, *xl, *ru, *rl, *zz;    /* (R) normalised θ (cummax), radii; (max(R, 3S)) scratch */
    double *tgu, *tgl;                 /* (R, 3) unit tangents of the resampled contours */
    double *p_o, *e_d, *e_h, *depth, *height; /* (S, 3) / (S) */
    double *qi, *qs;                   /* (S, 2) correspondences, smoothed */
    double *qth, *qz, *qr;             /* (max(S, Ni)) scratch cylindrical coordinates */
    double *seg;                       /* (9, max Ni): ax, ay, dx, dy, 1/|d|², θ and z ranges */
    double *qin;                       /* (max Ni, 2) inner contour in (θ, z) mm */
    double *q;                         /* (S, 2) margins */
    double *eh_c, *h_c;                /* corrected planes (S, 3) / (S) */
    double *zmid;                      /* (S) */
    double *tt, *tz, *r_t, *sn, *cs;   /* (S) turn targets and scratch */
    double *cp, *cd, *cdep, *cab, *ceh, *ch; /* compacted sections of a correction pass */
    double *tu, *tl, *pu, *pl, *zu, *zl; /* overlap per strip position */
    uint8_t *mask, *fix, *fixu, *fixl;
    int *list;                         /* (S) sections being corrected */
} Work;

/* Lay the workspace arrays out from base (NULL: only count); returns the doubles needed. */
static size_t work_layout(const Rig *g, Work *w, double *base) {
    const int S = g->n_upper + g->n_lower + 2, R = g->R;
    const int N = g->n_ou + g->n_ol + g->n_iu + g->n_il;
    const int nmax = g->n_ou > g->n_ol ? g->n_ou : g->n_ol;
    const int nimax = g->n_iu > g->n_il ? g->n_iu : g->n_il;
    const int nq = S > nimax ? S : nimax, nz = R > 3 * S ? R : 3 * S;
    const int nstrip = (g->n_upper > g->n_lower ? g->n_upper : g->n_lower) + 2;
    size_t used = 0;
#define TAKE(ptr, n) (w->ptr = base ? base + used : NULL, used += (size_t)(n))
    TAKE(c, g->P); TAKE(pts, 3 * N); TAKE(ou, 3 * R); TAKE(ol, 3 * R); TAKE(s, nmax);
    TAKE(xu, R); TAKE(xl, R); TAKE(ru, R); TAKE(rl, R); TAKE(zz, nz); TAKE(tgu, 3 * R); TAKE(tgl, 3 * R);
    TAKE(p_o, 3 * S); TAKE(e_d, 3 * S); TAKE(e_h, 3 * S); TAKE(depth, S); TAKE(height, S);
    TAKE(qi, 2 * S); TAKE(qs, 2 * S); TAKE(qth, nq); TAKE(qz, nq); TAKE(qr, nq); TAKE(seg, 9 * nimax);
    TAKE(qin, 2 * nimax); TAKE(q, 2 * S); TAKE(eh_c, 3 * S); TAKE(h_c, S); TAKE(zmid, S);
    TAKE(tt, S); TAKE(tz, S); TAKE(r_t, S); TAKE(sn, S); TAKE(cs, S);
    TAKE(cp, 3 * S); TAKE(cd, 3 * S); TAKE(cdep, S); TAKE(cab, 2 * S); TAKE(ceh, 3 * S); TAKE(ch, S);
    TAKE(tu, nstrip); TAKE(tl, nstrip); TAKE(pu, nstrip); TAKE(pl, nstrip); TAKE(zu, nstrip); TAKE(zl, nstrip);
#undef TAKE
    return used;
}

static Work *work_new(const Rig *g) {
    const int S = g->n_upper + g->n_lower + 2;
    const int nstrip = (g->n_upper > g->n_lower ? g->n_upper : g->n_lower) + 2;
    Work *w = (Work *)calloc(1, sizeof(Work));
    if (!w) return NULL;
    double *d = (double *)calloc(work_layout(g, w, NULL), sizeof(double));
    uint8_t *b = (uint8_t *)calloc(2 * S + 2 * nstrip, 1);
    int *li = (int *)calloc(S, sizeof(int));
    if (!d || !b || !li) { free(w); free(d); free(b); free(li); return NULL; }
    work_layout(g, w, d);
    w->mask = b; w->fix = b + S; w->fixu = b + 2 * S; w->fixl = b + 2 * S + nstrip;
    w->list = li;
    return w;
}

static void work_free(Work *w) {
    if (!w) return;
    free(w->c);  /* the first block pointer */
    free(w->mask);
    free(w->list);
    free(w);
}

/* ------------------------------------------------------------------ stages */
/* resample_polyline: p (n, 3) → out (R, 3), equal arc length, end points kept */
static void resample(const double *p, int n, int R, double *s, double *out) {
    s[0] = 0.0;
    for (int i = 1; i < n; i++) {
        double dx = p[3 * i] - p[3 * i - 3], dy = p[3 * i + 1] - p[3 * i - 2], dz = p[3 * i + 2] - p[3 * i - 1];
        s[i] = s[i - 1] + sqrt(dx * dx + dy * dy + dz * dz);
    }
    double total = s[n - 1] > 1e-12 ? s[n - 1] : 1e-12;
    int j = 0; /* u increases: walk to the last s[j] ≤ u (searchsorted(right) − 1) */
    for (int k = 0; k < R; k++) {
        double u = linspace01(R, k) * total;
        while (j > 0 && s[j] > u) j--;
        while (j + 1 < n && s[j + 1] <= u) j++;
        int i = j > n - 2 ? n - 2 : j;
        double d = s[i + 1] - s[i];
        double w = clamp((u - s[i]) / (d > 1e-12 ? d : 1e-12), 0.0, 1.0);
        for (int c = 0; c < 3; c++) out[3 * k + c] = p[3 * i + c] * (1 - w) + p[3 * i + 3 + c] * w;
    }
}

/* distance² from (qx, qy) to segment j and its clamped parameter */
static inline double seg_dist(const double *ax, const double *ay, const double *dx, const double *dy,
                              const double *iv, int j, double qx, double qy, double *t_out) {
    double rx = qx - ax[j], ry = qy - ay[j];
    double t = (rx * dx[j] + ry * dy[j]) * iv[j];
    t = t < 0.0 ? 0.0 : t;
    t = t > 1.0 ? 1.0 : t;
    double ex = rx - t * dx[j], ey = ry - t * dy[j];
    *t_out = t;
    return ex * ex + ey * ey;
}

/* Nearest point of the (θ, z) polyline prepared in seg (structure of arrays of stride ns: ax, ay,
 * dx, dy, 1/|d|², and each segment's bounding box θ-min, θ-max, z-min, z-max).  Exact over every
 * segment, folds included, and the same segment as the reference's argmin (the first at the
 * minimum).  The segments in a window around *hint (the previous section's, updated) are measured
 * first; if any segment outside it has a bounding box nearer than the best distance found, all
 * segments are measured (brute force, vectorised). */
#define NEAR_W 8
static inline void nearest(const double *seg, int ns, int nseg, double qx, double qy, int *hint, double *out) {
    const double *ax = seg, *ay = seg + ns, *dx = seg + 2 * ns, *dy = seg + 3 * ns, *iv = seg + 4 * ns;
    const double *tlo = seg + 5 * ns, *thi = seg + 6 * ns, *zlo = seg + 7 * ns, *zhi = seg + 8 * ns;
    int wn = nseg < NEAR_W ? nseg : NEAR_W;
    int j0 = *hint - NEAR_W / 2;
    j0 = j0 < 0 ? 0 : (j0 > nseg - wn ? nseg - wn : j0);
    double t, tb = 0, bd = INFINITY;
    int best = j0;
    for (int j = j0; j < j0 + wn; j++) {
        double d = seg_dist(ax, ay, dx, dy, iv, j, qx, qy, &t);
        if (d < bd) { bd = d; best = j; tb = t; }
    }
    const double bound = bd * (1.0 + 1e-9) + 1e-300; /* slack for rounding in the box test */
    int near = 0;
#pragma omp simd reduction(| : near)
    for (int j = 0; j < nseg; j++) {
        double gt = tlo[j] - qx > qx - thi[j] ? tlo[j] - qx : qx - thi[j];
        double gz = zlo[j] - qy > qy - zhi[j] ? zlo[j] - qy : qy - zhi[j];
        gt = gt > 0.0 ? gt : 0.0;
        gz = gz > 0.0 ? gz : 0.0;
        near |= (j < j0 || j >= j0 + wn) & (gt * gt + gz * gz <= bound);
    }
    if (near) { /* brute force */
        double m = INFINITY;
        for (int j = 0; j < nseg; j++) {
            double d = seg_dist(ax, ay, dx, dy, iv, j, qx, qy, &t);
            if (d < m) { m = d; best = j; tb = t; }
        }
    }
    *hint = best;
    out[0] = ax[best] + tb * dx[best];
    out[1] = ay[best] + tb * dy[best];
}

static void prepare_inner(const Frame *f, const double *pts, int n, int ns, double r_ref, Work *w, double *qin,
                          double *seg) {
    cyl_batch(f, pts, 3, n, w->qr, w->qth, w->qz);
#pragma omp simd
    for (int i = 0; i < n; i++) {
        qin[2 * i] = w->qth[i] * r_ref;
        qin[2 * i + 1] = w->qz[i];
    }
    for (int j = 0; j < n - 1; j++) {
        double dx = qin[2 * j + 2] - qin[2 * j], dy = qin[2 * j + 3] - qin[2 * j + 1];
        double l2 = dx * dx + dy * dy;
        seg[j] = qin[2 * j];
        seg[ns + j] = qin[2 * j + 1];
        seg[2 * ns + j] = dx;
        seg[3 * ns + j] = dy;
        seg[4 * ns + j] = 1.0 / (l2 > 1e-18 ? l2 : 1e-18);
        seg[5 * ns + j] = dx > 0 ? qin[2 * j] : qin[2 * j + 2];
        seg[6 * ns + j] = dx > 0 ? qin[2 * j + 2] : qin[2 * j];
        seg[7 * ns + j] = dy > 0 ? qin[2 * j + 1] : qin[2 * j + 3];
        seg[8 * ns + j] = dy > 0 ? qin[2 * j + 3] : qin[2 * j + 1];
    }
}

/* interp_monotone of ys over non-decreasing xs (n) at non-decreasing xq (m) into out: one merge
 * walk, the same segments as searchsorted(right) − 1 clamped to [0, n − 2] */
static inline void interp_walk(const double *xs, const double *ys, int n, const double *xq, int m, double *out) {
    int j = 0;
    for (int i = 0; i < m; i++) {
        while (j + 1 < n && xs[j + 1] <= xq[i]) j++;
        int k = j > n - 2 ? n - 2 : j;
        double w = interp_w(xs, k, xq[i]);
        out[i] = ys[k] * (1 - w) + ys[k + 1] * w;
    }
}

/* animate._overlap: margins q (S, 2) → pen/z_mid per strip position */
static void overlap(const double *q, const int *su, int nu, const int *sl, int nl, Work *w) {
    double zu_raw[nu], zl_raw[nl], zl_at[nu], zu_at[nl];
    double run = -INFINITY;
    for (int i = 0; i < nu; i++) { double t = q[2 * su[i]]; run = t > run ? t : run; w->tu[i] = run; zu_raw[i] = q[2 * su[i] + 1]; }
    run = -INFINITY;
    for (int i = 0; i < nl; i++) { double t = q[2 * sl[i]]; run = t > run ? t : run; w->tl[i] = run; zl_raw[i] = q[2 * sl[i] + 1]; }
    interp_walk(w->tl, zl_raw, nl, w->tu, nu, zl_at);
    interp_walk(w->tu, zu_raw, nu, w->tl, nl, zu_at);
    for (int i = 0; i < nu; i++) {
        w->pu[i] = zl_at[i] - zu_raw[i];
        w->zu[i] = 0.5 * (zu_raw[i] + zl_at[i]);
    }
    for (int i = 0; i < nl; i++) {
        w->pl[i] = zl_raw[i] - zu_at[i];
        w->zl[i] = 0.5 * (zl_raw[i] + zu_at[i]);
    }
}

static inline double strip_max(const double *v, int n) {
    double m = -INFINITY;
    for (int i = 0; i < n; i++) m = v[i] > m ? v[i] : m;
    return m;
}

/* the M curve samples of section s: P_o + a·(d·e_d) + b·(h·e_h), ab (S, M, 2) → verts (S·M, 3) */
static inline void section_samples(const Work *w, int s, const double *e_h, const double *h, const double *ab_all,
                                   int M, double *verts) {
    V3 po = v3(w->p_o + 3 * s), aa = scale(v3(w->e_d + 3 * s), w->depth[s]), bb = scale(v3(e_h + 3 * s), h[s]);
    const double *ab = ab_all + (size_t)2 * M * s;
    double *out = verts + (size_t)3 * M * s;
    for (int m = 0; m < M; m++) {
        double a = ab[2 * m], b = ab[2 * m + 1];
        out[3 * m] = po.x + a * aa.x + b * bb.x;
        out[3 * m + 1] = po.y + a * aa.y + b * bb.y;
        out[3 * m + 2] = po.z + a * aa.z + b * bb.z;
    }
}

/* ------------------------------------------------------------------ one frame */
typedef struct {
    int S, nu, nl;        /* sections; strip lengths (n + 2) */
    int *su, *sl;         /* strip section indices */
    int *prev, *next;     /* smoothing neighbours */
    Frame f;
} Layout;

static void frame(const Rig *g, const Layout *L, Work *w, double *verts, uint8_t *flagged, uint8_t *corrected,
                  double *pen_b, double *pen_a) {
    const int S = L->S, R = g->R, M = g->M, nu = g->n_upper, cb = nu + 1, G = g->G;
    const Frame *f = &L->f;
    const int N3 = 3 * (g->n_ou + g->n_ol + g->n_iu + g->n_il);
    /* 1. contours from the PCA */
    memcpy(w->pts, g->mean, sizeof(double) * N3);
    for (int p = 0; p < g->P; p++) {
        const double cp = w->c[p], *row = g->comp + (size_t)p * N3;
        for (int k = 0; k < N3; k++) w->pts[k] += cp * row[k];
    }
    const double *ou_raw = w->pts, *ol_raw = ou_raw + 3 * g->n_ou;
    const double *iu = ol_raw + 3 * g->n_ol, *il = iu + 3 * g->n_iu;
    /* 2. resampling */
    resample(ou_raw, g->n_ou, R, w->s, w->ou);
    resample(ol_raw, g->n_ol, R, w->s, w->ol);
    /* 3. section planes (sections.section_geometry, basic_height=False) */
    cyl_batch(f, w->ou, 3, R, w->ru, w->xu, w->zz);
    cyl_batch(f, w->ol, 3, R, w->rl, w->xl, w->zz);
    double r_sum_u = 0, r_sum_l = 0;
    for (int i = 0; i < R; i++) {
        r_sum_u += w->ru[i];
        r_sum_l += w->rl[i];
    }
    const double th0 = 0.5 * (w->xu[0] + w->xl[0]), th1 = 0.5 * (w->xu[R - 1] + w->xl[R - 1]);
    const double span = th1 - th0;
    double mu = -INFINITY, ml = -INFINITY;
    for (int i = 0; i < R; i++) {
        double a = (w->xu[i] - th0) / span, b = (w->xl[i] - th0) / span;
        mu = a > mu ? a : mu;
        ml = b > ml ? b : ml;
        w->xu[i] = mu;
        w->xl[i] = ml;
    }
    const double r_ref = 0.5 * (r_sum_u / R + r_sum_l / R);
    /* unit tangents of the resampled contours (central differences, one-sided at the ends) */
    for (int side = 0; side < 2; side++) {
        const double *poly = side ? w->ol : w->ou;
        double *tg = side ? w->tgl : w->tgu;
#pragma omp simd
        for (int i = 0; i < R; i++) {
            int ia = i == 0 ? 0 : (i == R - 1 ? R - 2 : i - 1), ib = i == 0 ? 1 : (i == R - 1 ? R - 1 : i + 1);
            double dx = poly[3 * ib] - poly[3 * ia], dy = poly[3 * ib + 1] - poly[3 * ia + 1];
            double dz = poly[3 * ib + 2] - poly[3 * ia + 2];
            double n = sqrt(dx * dx + dy * dy + dz * dz + 1e-30);
            tg[3 * i] = dx / n;
            tg[3 * i + 1] = dy / n;
            tg[3 * i + 2] = dz / n;
        }
    }
    /* P_o and the contour tangent there, interpolated at each section's x */
    double *tan_s = w->cd; /* (S, 3) scratch until the correction */
    for (int s = 0; s < S; s++) {
        if (s == 0 || s == cb) { /* corners: P_o between the two contours' ends (tangent unused) */
            const int i = s == 0 ? 0 : R - 1;
            for (int c = 0; c < 3; c++) {
                w->p_o[3 * s + c] = 0.5 * (w->ou[3 * i + c] + w->ol[3 * i + c]);
                tan_s[3 * s + c] = w->tgu[3 * i + c];
            }
            continue;
        }
        const double *poly = s < cb ? w->ou : w->ol, *xs = s < cb ? w->xu : w->xl, *tg = s < cb ? w->tgu : w->tgl;
        int i = segment(xs, R, g->x[s]);
        double wt = interp_w(xs, i, g->x[s]);
        for (int c = 0; c < 3; c++) {
            w->p_o[3 * s + c] = poly[3 * i + c] * (1 - wt) + poly[3 * i + 3 + c] * wt;
            tan_s[3 * s + c] = tg[3 * i + c] * (1 - wt) + tg[3 * i + 3 + c] * wt;
        }
    }
    /* radial unit vectors n_r (e_d = −n_r) */
    {
        const double ox = f->o.x, oy = f->o.y, oz = f->o.z, ux = f->up.x, uy = f->up.y, uz = f->up.z;
#pragma omp simd
        for (int s = 0; s < S; s++) {
            double dx = w->p_o[3 * s] - ox, dy = w->p_o[3 * s + 1] - oy, dz = w->p_o[3 * s + 2] - oz;
            double du = dx * ux + dy * uy + dz * uz;
            dx -= du * ux;
            dy -= du * uy;
            dz -= du * uz;
            double n = sqrt(dx * dx + dy * dy + dz * dz + 1e-30);
            w->e_d[3 * s] = -(dx / n);
            w->e_d[3 * s + 1] = -(dy / n);
            w->e_d[3 * s + 2] = -(dz / n);
        }
    }
    /* corner planes: halfway between the two lips' planes */
    V3 nr0 = neg(v3(w->e_d)), nrb = neg(v3(w->e_d + 3 * cb));
    V3 ca = unit(add(neg(cross(nr0, v3(w->tgu))), cross(nr0, v3(w->tgl))));
    V3 cbd = unit(add(neg(cross(nrb, v3(w->tgu + 3 * (R - 1)))), cross(nrb, v3(w->tgl + 3 * (R - 1)))));
    {
        const double blend = g->blend_x, dc = g->depth_c;
#pragma omp simd
        for (int s = 0; s < S; s++) {
            const double nx = -w->e_d[3 * s], ny = -w->e_d[3 * s + 1], nz = -w->e_d[3 * s + 2];
            const double tx = tan_s[3 * s], ty = tan_s[3 * s + 1], tz = tan_s[3 * s + 2];
            const double sg = s < cb ? -1.0 : 1.0; /* toward the opening: −(r̂ × t) upper, +(r̂ × t) lower */
            double hx = sg * (ny * tz - nz * ty), hy = sg * (nz * tx - nx * tz), hz = sg * (nx * ty - ny * tx);
            double hn = sqrt(hx * hx + hy * hy + hz * hz + 1e-30);
            hx /= hn;
            hy /= hn;
            hz /= hn;
            const double x = g->x[s];
            const int near_a = x <= 0.5;
            const double cx = near_a ? ca.x : cbd.x, cy = near_a ? ca.y : cbd.y, cz = near_a ? ca.z : cbd.z;
            double sb = (x < 1 - x ? x : 1 - x) / blend;
            sb = sb < 0.0 ? 0.0 : (sb > 1.0 ? 1.0 : sb);
            const double wb = sb * sb * (3 - 2 * sb); /* 0 at the corners: e_h is the corner plane's */
            hx = wb * hx + (1 - wb) * cx;
            hy = wb * hy + (1 - wb) * cy;
            hz = wb * hz + (1 - wb) * cz;
            const double hr = hx * nx + hy * ny + hz * nz;
            hx -= hr * nx;
            hy -= hr * ny;
            hz -= hr * nz;
            hn = sqrt(hx * hx + hy * hy + hz * hz + 1e-30);
            w->e_h[3 * s] = hx / hn;
            w->e_h[3 * s + 1] = hy / hn;
            w->e_h[3 * s + 2] = hz / hn;
            w->depth[s] = dc - 20.0 * (x - 0.5) * (x - 0.5);
        }
    }
    /* 4. correspondences (thickness.correspondences) */
    {
        double *qi = w->qi;
        const int ns = g->n_iu > g->n_il ? g->n_iu : g->n_il;
        prepare_inner(f, iu, g->n_iu, ns, r_ref, w, w->qin, w->seg);
        double cu0x = w->qin[0], cu0y = w->qin[1];
        double cu1x = w->qin[2 * (g->n_iu - 1)], cu1y = w->qin[2 * (g->n_iu - 1) + 1];
        double *qo_th = w->tt, *qo_z = w->tz; /* q_o of every section, θ·r_ref and z */
        cyl_batch(f, w->p_o, 3, S, w->r_t, qo_th, qo_z);
        int hint = 0;
        for (int s = 1; s < cb; s++)
            nearest(w->seg, ns, g->n_iu - 1, qo_th[s] * r_ref, qo_z[s], &hint, qi + 2 * s);
        prepare_inner(f, il, g->n_il, ns, r_ref, w, w->qin, w->seg);
        double cl0x = w->qin[0], cl0y = w->qin[1];
        double cl1x = w->qin[2 * (g->n_il - 1)], cl1y = w->qin[2 * (g->n_il - 1) + 1];
        hint = 0;
        for (int s = cb + 1; s < S; s++)
            nearest(w->seg, ns, g->n_il - 1, qo_th[s] * r_ref, qo_z[s], &hint, qi + 2 * s);
        qi[0] = 0.5 * (cu0x + cl0x);
        qi[1] = 0.5 * (cu0y + cl0y);
        qi[2 * cb] = 0.5 * (cu1x + cl1x);
        qi[2 * cb + 1] = 0.5 * (cu1y + cl1y);
        memcpy(w->qs, qi, sizeof(double) * 2 * S);
        double tmp[2 * S];
        for (int pass = 0; pass < g->smooth_passes; pass++) {
            for (int s = 0; s < S; s++)
                for (int c = 0; c < 2; c++)
                    tmp[2 * s + c] = 0.25 * w->qs[2 * L->prev[s] + c] + 0.5 * w->qs[2 * s + c] + 0.25 * w->qs[2 * L->next[s] + c];
            memcpy(w->qs, tmp, sizeof tmp);
        }
        for (int s = 0; s < S; s++) {
            double sx = w->qs[2 * s] - qi[2 * s], sy = w->qs[2 * s + 1] - qi[2 * s + 1];
            double nrm = sqrt(sx * sx + sy * sy + 1e-30);
            double k = g->max_shift / nrm;
            k = k < 1.0 ? k : 1.0;
            qi[2 * s] += sx * k;
            qi[2 * s + 1] += sy * k;
        }
    }
    /* 5. turn toward P_i (thickness.turn_toward) */
    for (int s = 0; s < S; s++) {
        w->tt[s] = w->qi[2 * s];
        w->tz[s] = w->qi[2 * s + 1];
    }
    turn_batch(f, r_ref, g->turn_iters, S, w->p_o, w->e_d, w->depth, w->tt, w->tz, g->plane_ext, w->e_h, w->height,
               w->r_t, w->sn, w->cs);
    /* 6. curve samples: P_o + a·(d·e_d) + b·(h·e_h) */
    for (int s = 0; s < S; s++)
        section_samples(w, s, w->e_h, w->height, g->ab_fit, M, verts);
    memset(flagged, 0, (size_t)G * G);
    memset(corrected, 0, (size_t)(unsigned)S);
    *pen_b = 0.0;
    *pen_a = 0.0;
    if (!g->contact) return;
    /* 7. contact detection: margins, sheared group boxes */
    cyl_batch(f, verts + (size_t)3 * (g->mv - 1), 3 * M, S, w->qr, w->qth, w->qz);
    for (int s = 0; s < S; s++) {
        w->q[2 * s] = w->qth[s] * r_ref;
        w->q[2 * s + 1] = w->qz[s];
    }
    const double *q = w->q;
    {
        double ax = q[0], az = q[1], bx = q[2 * cb], bz = q[2 * cb + 1];
        double den = bx - ax > 1e-9 ? bx - ax : 1e-9;
        double slope = (bz - az) / den;
        double ulo[G][2], uhi[G][2], llo[G][2], lhi[G][2];
        for (int k = 0; k < G; k++) {
            ulo[k][0] = ulo[k][1] = llo[k][0] = llo[k][1] = INFINITY;
            uhi[k][0] = uhi[k][1] = lhi[k][0] = lhi[k][1] = -INFINITY;
        }
        for (int side = 0; side < 2; side++) {
            const int *st = side ? L->sl : L->su;
            int n = side ? L->nl : L->nu;
            const uint8_t *mem = side ? g->grp_lower : g->grp_upper;
            for (int i = 0; i < n; i++) {
                /* the corners on the chord at exactly 0 (as the reference: a 1-ulp residue at
                 * corner b would flag boxes that only share a corner) */
                double t = q[2 * st[i]], zz = st[i] == cb ? 0.0 : q[2 * st[i] + 1] - az - slope * (t - ax);
                for (int k = 0; k < G; k++) {
                    if (!mem[i * G + k]) continue;
                    double (*lo)[2] = side ? llo : ulo, (*hi)[2] = side ? lhi : uhi;
                    if (t < lo[k][0]) lo[k][0] = t;
                    if (t > hi[k][0]) hi[k][0] = t;
                    if (zz < lo[k][1]) lo[k][1] = zz;
                    if (zz > hi[k][1]) hi[k][1] = zz;
                }
            }
        }
        int any = 0;
        for (int a = 0; a < G; a++)
            for (int b = 0; b < G; b++) {
                int hit = ulo[a][0] <= lhi[b][0] && llo[b][0] <= uhi[a][0] && ulo[a][1] < lhi[b][1];
                flagged[a * G + b] = (uint8_t)hit;
                any |= hit;
            }
        if (!any) return;
    }
    /* 8. contact correction (animate.LipAnimator._correct) */
    const int *su = L->su, *sl = L->sl, n_su = L->nu, n_sl = L->nl;
    uint8_t *mask = w->mask, *fix = w->fix, *fixu = w->fixu, *fixl = w->fixl;
    memset(mask, 0, S);
    memcpy(w->eh_c, w->e_h, sizeof(double) * 3 * S);
    memcpy(w->h_c, w->height, sizeof(double) * S);
    overlap(w->q, su, n_su, sl, n_sl, w);
    double mu_ = strip_max(w->pu, n_su), ml_ = strip_max(w->pl, n_sl);
    double before = mu_ > ml_ ? mu_ : ml_;
    const double tol = g->tol;
    for (int pass = 0; pass < g->contact_passes; pass++) {
        int any = 0;
        for (int i = 0; i < n_su; i++) {
            fixu[i] = w->pu[i] > tol || (mask[su[i]] && fabs(w->pu[i]) > tol);
            any |= fixu[i];
        }
        for (int i = 0; i < n_sl; i++) {
            fixl[i] = w->pl[i] > tol || (mask[sl[i]] && fabs(w->pl[i]) > tol);
            any |= fixl[i];
        }
        if (!any) break;
        for (int s = 0; s < S; s++) w->zmid[s] = w->q[2 * s + 1];
        memset(fix, 0, S);
        for (int i = 0; i < n_su; i++) if (fixu[i]) { w->zmid[su[i]] = w->zu[i]; fix[su[i]] = 1; }
        for (int i = 0; i < n_sl; i++) if (fixl[i]) { w->zmid[sl[i]] = w->zl[i]; fix[sl[i]] = 1; }
        int nfix = 0, *list = w->list;
        for (int s = 0; s < S; s++) {
            list[nfix] = s;
            nfix += fix[s];
        }
        for (int k = 0; k < nfix; k++) { /* compact the sections being fixed */
            const int s = list[k];
            for (int c = 0; c < 3; c++) {
                w->cp[3 * k + c] = w->p_o[3 * s + c];
                w->cd[3 * k + c] = w->e_d[3 * s + c];
            }
            w->cdep[k] = w->depth[s];
            w->cab[2 * k] = g->meet_ext[2 * s];
            w->cab[2 * k + 1] = g->meet_ext[2 * s + 1];
            w->tt[k] = w->q[2 * s];
            w->tz[k] = w->zmid[s];
        }
        turn_batch(f, r_ref, g->turn_iters, nfix, w->cp, w->cd, w->cdep, w->tt, w->tz, w->cab, w->ceh, w->ch,
                   w->r_t, w->sn, w->cs);
        for (int k = 0; k < nfix; k++) { /* margins: P_o + a*·d·e_d + b*·h·e_h */
            const double ad = w->cab[2 * k] * w->cdep[k], bh = w->cab[2 * k + 1] * w->ch[k];
            for (int c = 0; c < 3; c++)
                w->zz[3 * k + c] = w->cp[3 * k + c] + ad * w->cd[3 * k + c] + bh * w->ceh[3 * k + c];
        }
        cyl_batch(f, w->zz, 3, nfix, w->qr, w->qth, w->qz);
        for (int k = 0; k < nfix; k++) {
            const int s = list[k];
            for (int c = 0; c < 3; c++) w->eh_c[3 * s + c] = w->ceh[3 * k + c];
            w->h_c[s] = w->ch[k];
            mask[s] = 1;
            w->q[2 * s] = w->qth[k] * r_ref;
            w->q[2 * s + 1] = w->qz[k];
        }
        overlap(w->q, su, n_su, sl, n_sl, w);
    }
    mu_ = strip_max(w->pu, n_su);
    ml_ = strip_max(w->pl, n_sl);
    double after = mu_ > ml_ ? mu_ : ml_;
    *pen_b = before > 0 ? before : 0.0;
    *pen_a = after > 0 ? after : 0.0;
    for (int s = 0; s < S; s++) {
        if (!mask[s]) continue;
        corrected[s] = 1;
        section_samples(w, s, w->eh_c, w->h_c, g->ab_meet, M, verts);
    }
}

/* ------------------------------------------------------------------ entry point */
/* coeffs (T, P), verts (T, S·M, 3), pen_b/pen_a (T): float32 (is_double = 0) or float64;
 * flagged (T, G, G), corrected (T, S): bytes 0/1.  Returns 0, or −1 if out of memory. */
int lipanim_run(const Rig *g, const void *coeffs, int is_double, int64_t T, int threads, void *verts,
                uint8_t *flagged, uint8_t *corrected, void *pen_b, void *pen_a) {
    const int S = g->n_upper + g->n_lower + 2, V3n = 3 * S * g->M, G = g->G, P = g->P;
    Layout L;
    L.S = S;
    L.nu = g->n_upper + 2;
    L.nl = g->n_lower + 2;
    int su[L.nu], sl[L.nl], prev[S], next[S];
    su[0] = 0; su[L.nu - 1] = g->n_upper + 1;
    for (int i = 1; i <= g->n_upper; i++) su[i] = i;
    sl[0] = 0; sl[L.nl - 1] = g->n_upper + 1;
    for (int i = 1; i <= g->n_lower; i++) sl[i] = g->n_upper + 1 + i;
    for (int s = 0; s < S; s++) prev[s] = next[s] = s;
    for (int i = 1; i < L.nu - 1; i++) { prev[su[i]] = su[i - 1]; next[su[i]] = su[i + 1]; }
    for (int i = 1; i < L.nl - 1; i++) { prev[sl[i]] = sl[i - 1]; next[sl[i]] = sl[i + 1]; }
    L.su = su; L.sl = sl; L.prev = prev; L.next = next;
    L.f.o = v3(g->origin);
    L.f.up = v3(g->up);
    L.f.front = v3(g->front);
    L.f.side = cross(L.f.up, L.f.front);
    int failed = 0;
#pragma omp parallel num_threads(threads > 0 ? threads : 1) reduction(| : failed)
    {
        Work *w = work_new(g);
        double *vbuf = w ? (double *)malloc(sizeof(double) * V3n) : NULL;
        if (!w || !vbuf) failed = 1;
#pragma omp for schedule(dynamic, 16)
        for (int64_t t = 0; t < T; t++) {
            if (!w || !vbuf) continue;
            double pb, pa;
            if (is_double) {
                memcpy(w->c, (const double *)coeffs + t * P, sizeof(double) * P);
                frame(g, &L, w, (double *)verts + t * V3n, flagged + t * G * G, corrected + t * S, &pb, &pa);
                ((double *)pen_b)[t] = pb;
                ((double *)pen_a)[t] = pa;
            } else {
                const float *cf = (const float *)coeffs + t * P;
                for (int p = 0; p < P; p++) w->c[p] = cf[p];
                frame(g, &L, w, vbuf, flagged + t * G * G, corrected + t * S, &pb, &pa);
                float *vo = (float *)verts + t * V3n;
                for (int k = 0; k < V3n; k++) vo[k] = (float)vbuf[k];
                ((float *)pen_b)[t] = (float)pb;
                ((float *)pen_a)[t] = (float)pa;
            }
        }
        free(vbuf);
        work_free(w);
    }
    return failed ? -1 : 0;
}
