"""The C source of the compiled reduced-space evaluator (:mod:`ocp.adjoint`): the RK4 rollout, its cost and its discrete adjoint.

Kept as text here (not a ``.c`` file beside it) so that every installation of the package has it.
:func:`ocp.adjoint.source` puts the four kernels in front of it.  The layout and the equations
are :mod:`ocp.adjoint`'s docstring.
"""

TEMPLATE = r"""
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef long long I;

/* ip: problem integers; dp: problem numbers (ocp/adjoint.py, _parameters, names each entry). */
enum { IM, IN, IAP, IP, ISUB, IK, IGUIDE, IFLOCK, IG, NIP };
enum { DTX, DTY, DWE, DWEV, DWD, DRW, DTIME, DINVM, DINVN, NDP };

/* xdot = f(y): y and k are structure-of-arrays, [px | py | vx | vy], each block Ap long (drivers, evaders, padding). */
static void rhs(const I* ip, const double* dp, const double* restrict nu, const double* restrict y,
                const double* restrict kp, const double* restrict kc, double* restrict k)
{
    const I M = ip[IM], N = ip[IN], Ap = ip[IAP], A = M + N;
    const double invM = dp[DINVM], invN = dp[DINVN];
    const double* restrict px = y;
    const double* restrict py = y + Ap;
    const double* restrict vx = y + 2 * Ap;
    const double* restrict vy = y + 3 * Ap;
    double* restrict kx = k;
    double* restrict ky = k + Ap;
    double* restrict ax = k + 2 * Ap;
    double* restrict ay = k + 3 * Ap;
    for (I a = 0; a < Ap; a++) {
        kx[a] = vx[a];
        ky[a] = vy[a];
        ax[a] = -nu[a] * vx[a];
        ay[a] = -nu[a] * vy[a];
    }
    double bx = 0.0, by = 0.0;
    for (I i = M; i < A; i++) {
        bx += px[i];
        by += py[i];
    }
    bx *= invN;
    by *= invN;
    for (I j = 0; j < M; j++) { /* pursuit of the barycenter and circumvention */
        const double wx = px[j] - bx, wy = py[j] - by;
        double d;
        const double f = kp[j] * gbr_fd(wx * wx + wy * wy, &d);
        ax[j] += -f * wx - kc[j] * wy;
        ay[j] += -f * wy + kc[j] * wx;
    }
    for (I j = 0; j < M; j++) { /* drivers repel each other: a_j -= (1/M) psi_d (d_l - d_j), a_l += the same */
        for (I l = j + 1; l < M; l++) {
            const double dx = px[l] - px[j], dy = py[l] - py[j];
            double d;
            const double phi = invM * gbr_psid(dx * dx + dy * dy, &d);
            ax[j] -= phi * dx;
            ay[j] -= phi * dy;
            ax[l] += phi * dx;
            ay[l] += phi * dy;
        }
    }
    for (I j = 0; j < M; j++) { /* evaders flee the drivers: a_i -= (1/M) f_e (d_j - e_i) */
        const double xj = px[j], yj = py[j];
        for (I i = M; i < A; i++) {
            const double dx = xj - px[i], dy = yj - py[i];
            double d;
            const double phi = invM * gbr_fe(dx * dx + dy * dy, &d);
            ax[i] -= phi * dx;
            ay[i] -= phi * dy;
        }
    }
    if (ip[IFLOCK]) { /* flocking, each pair once: a_i += (1/N) psi_e (e_m - e_i), a_m -= the same */
        for (I i = M; i < A; i++) {
            const double xi = px[i], yi = py[i];
            double sx = 0.0, sy = 0.0;
            for (I m = i + 1; m < A; m++) {
                const double dx = px[m] - xi, dy = py[m] - yi;
                double d;
                const double phi = invN * gbr_psie(dx * dx + dy * dy, &d);
                const double fx = phi * dx, fy = phi * dy;
                sx += fx;
                sy += fy;
                ax[m] -= fx;
                ay[m] -= fy;
            }
            ax[i] += sx;
            ay[i] += sy;
        }
    }
}

/* yb += (df/dy)^T w, kpb += (df/dkp)^T w, kcb += (df/dkc)^T w. */
static void rhs_vjp(const I* ip, const double* dp, const double* restrict nu, const double* restrict y,
                    const double* restrict kp, const double* restrict kc, const double* restrict w,
                    double* restrict yb, double* restrict kpb, double* restrict kcb)
{
    const I M = ip[IM], N = ip[IN], Ap = ip[IAP], A = M + N;
    const double invM = dp[DINVM], invN = dp[DINVN];
    const double* restrict px = y;
    const double* restrict py = y + Ap;
    const double* restrict wpx = w;
    const double* restrict wpy = w + Ap;
    const double* restrict Gx = w + 2 * Ap;
    const double* restrict Gy = w + 3 * Ap;
    double* restrict pbx = yb;
    double* restrict pby = yb + Ap;
    double* restrict vbx = yb + 2 * Ap;
    double* restrict vby = yb + 3 * Ap;
    for (I a = 0; a < Ap; a++) {
        vbx[a] += wpx[a] - nu[a] * Gx[a];
        vby[a] += wpy[a] - nu[a] * Gy[a];
    }
    double bx = 0.0, by = 0.0;
    for (I i = M; i < A; i++) {
        bx += px[i];
        by += py[i];
    }
    bx *= invN;
    by *= invN;
    double sbx = 0.0, sby = 0.0;
    for (I j = 0; j < M; j++) {
        const double wx = px[j] - bx, wy = py[j] - by, Wx = Gx[j], Wy = Gy[j];
        double d;
        const double fd = gbr_fd(wx * wx + wy * wy, &d);
        const double dot = Wx * wx + Wy * wy;
        kpb[j] += -fd * dot;
        kcb[j] += Wy * wx - Wx * wy;
        const double t = -2.0 * kp[j] * d * dot;
        const double wxb = -kp[j] * fd * Wx + t * wx + kc[j] * Wy;
        const double wyb = -kp[j] * fd * Wy + t * wy - kc[j] * Wx;
        pbx[j] += wxb;
        pby[j] += wyb;
        sbx += wxb;
        sby += wyb;
    }
    sbx *= invN;
    sby *= invN;
    for (I i = M; i < A; i++) { /* the barycenter is every evader's */
        pbx[i] -= sbx;
        pby[i] -= sby;
    }
    for (I j = 0; j < M; j++) {
        for (I l = j + 1; l < M; l++) {
            const double dx = px[l] - px[j], dy = py[l] - py[j];
            double d;
            const double phi = invM * gbr_psid(dx * dx + dy * dy, &d);
            const double gx = Gx[l] - Gx[j], gy = Gy[l] - Gy[j];
            const double t = 2.0 * invM * d * (gx * dx + gy * dy);
            const double ux = phi * gx + t * dx, uy = phi * gy + t * dy;
            pbx[l] += ux;
            pby[l] += uy;
            pbx[j] -= ux;
            pby[j] -= uy;
        }
    }
    for (I j = 0; j < M; j++) {
        const double xj = px[j], yj = py[j];
        double sx = 0.0, sy = 0.0;
        for (I i = M; i < A; i++) {
            const double dx = xj - px[i], dy = yj - py[i];
            double d;
            const double phi = invM * gbr_fe(dx * dx + dy * dy, &d);
            const double gx = -Gx[i], gy = -Gy[i];
            const double t = 2.0 * invM * d * (gx * dx + gy * dy);
            const double ux = phi * gx + t * dx, uy = phi * gy + t * dy;
            sx += ux;
            sy += uy;
            pbx[i] -= ux;
            pby[i] -= uy;
        }
        pbx[j] += sx;
        pby[j] += sy;
    }
    if (ip[IFLOCK]) {
        for (I i = M; i < A; i++) {
            const double xi = px[i], yi = py[i], Gxi = Gx[i], Gyi = Gy[i];
            double sx = 0.0, sy = 0.0;
            for (I m = i + 1; m < A; m++) {
                const double dx = px[m] - xi, dy = py[m] - yi;
                double d;
                const double phi = invN * gbr_psie(dx * dx + dy * dy, &d);
                const double gx = Gxi - Gx[m], gy = Gyi - Gy[m];
                const double t = 2.0 * invN * d * (gx * dx + gy * dy);
                const double ux = phi * gx + t * dx, uy = phi * gy + t * dy;
                pbx[m] += ux;
                pby[m] += uy;
                sx += ux;
                sy += uy;
            }
            pbx[i] -= sx;
            pby[i] -= sy;
        }
    }
}

/* The stabilisation integrands: l0 = (1/N) sum |e - target|^2, l1 = delta_state ((1/N) sum |e'|^2 + (F/M) sum |d - target|^2 + |d'|^2). */
static void stage_cost(const I* ip, const double* dp, const double* restrict y, double* l0, double* l1)
{
    const I M = ip[IM], N = ip[IN], Ap = ip[IAP], A = M + N;
    const double tx = dp[DTX], ty = dp[DTY];
    const double* restrict px = y;
    const double* restrict py = y + Ap;
    const double* restrict vx = y + 2 * Ap;
    const double* restrict vy = y + 3 * Ap;
    double se = 0.0, sv = 0.0, sd = 0.0;
    for (I i = M; i < A; i++) {
        const double ex = px[i] - tx, ey = py[i] - ty;
        se += ex * ex + ey * ey;
        sv += vx[i] * vx[i] + vy[i] * vy[i];
    }
    for (I j = 0; j < M; j++) {
        const double ex = px[j] - tx, ey = py[j] - ty;
        sd += ex * ex + ey * ey + vx[j] * vx[j] + vy[j] * vy[j];
    }
    *l0 = dp[DWE] * se;
    *l1 = dp[DWEV] * sv + dp[DWD] * sd;
}

/* yb += c grad(l0 + l1)(y). */
static void stage_cost_grad(const I* ip, const double* dp, const double* restrict y, double c, double* restrict yb)
{
    const I M = ip[IM], N = ip[IN], Ap = ip[IAP], A = M + N;
    const double tx = dp[DTX], ty = dp[DTY];
    const double ce = 2.0 * c * dp[DWE], cv = 2.0 * c * dp[DWEV], cd = 2.0 * c * dp[DWD];
    for (I i = M; i < A; i++) {
        yb[i] += ce * (y[i] - tx);
        yb[Ap + i] += ce * (y[Ap + i] - ty);
        yb[2 * Ap + i] += cv * y[2 * Ap + i];
        yb[3 * Ap + i] += cv * y[3 * Ap + i];
    }
    for (I j = 0; j < M; j++) {
        yb[j] += cd * (y[j] - tx);
        yb[Ap + j] += cd * (y[Ap + j] - ty);
        yb[2 * Ap + j] += cd * y[2 * Ap + j];
        yb[3 * Ap + j] += cd * y[3 * Ap + j];
    }
}

static void axpy(I n, double a, const double* restrict x, const double* restrict y, double* restrict out)
{
    for (I i = 0; i < n; i++) out[i] = y[i] + a * x[i];
}

static double dot(I n, const double* restrict a, const double* restrict b)
{
    double s = 0.0;
    for (I i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

/* Vectors stored per RK4 step for the reverse sweep: x, k1, k2, k3 (and k4 when t_f is a variable). */
static I stored(const I* ip) { return ip[IGUIDE] ? 5 : 4; }

I gbr_work_size(const I* ip, int gradient)
{
    const I n = 4 * ip[IAP];
    return (gradient ? ip[IP] * ip[ISUB] * stored(ip) * n : 0) + 8 * n;
}

int gbr_abi(void) { return GBR_ABI; }

/* The forward sweep: x ends as the final state (the reverse sweep starts from it); with tape, every step's x, k1, k2,
   k3 (k4) go to store.  Returns J. */
static double forward(const I* ip, const double* dp, const double* nu, const double* x0, const double* frac, const I* ctrl,
                      const double* U, double tf, int tape, double* terms, double* nodes, double* store, double* s)
{
    const I M = ip[IM], Ap = ip[IAP], P = ip[IP], m = ip[ISUB], K = ip[IK], g = ip[IG];
    const I n = 4 * Ap, NV = stored(ip), guide = ip[IGUIDE];
    double *x = s, *y = s + n, *k1 = s + 2 * n, *k2 = s + 3 * n, *k3 = s + 4 * n, *k4 = s + 5 * n;
    const double h = tf / (double)K;
    /* The quadrature summed step by step within a piece, then piece by piece: J's rounding stays near that of one
       piece (IPOPT's line search compares J's that differ by 1e-13 near the optimum). */
    double q0 = 0.0, q1 = 0.0, run = 0.0, a0, a1, s0 = 0.0, s1 = 0.0;
    memcpy(x, x0, sizeof(double) * n);
    if (nodes) memcpy(nodes, x, sizeof(double) * n);
    for (I p = 0; p < P; p++) {
        const double* kp = U + 2 * M * ctrl[p];
        const double* kc = kp + M;
        const double hp = frac[p] * h, dt = hp / (double)m;
        double kc2 = 0.0;
        for (I j = 0; j < M; j++) kc2 += kc[j] * kc[j];
        run += hp * kc2;
        double p0 = 0.0, p1 = 0.0;
        for (I st = 0; st < m; st++) {
            double *K1 = k1, *K2 = k2, *K3 = k3, *K4 = k4;
            if (tape) {
                double* base = store + (p * m + st) * NV * n;
                memcpy(base, x, sizeof(double) * n);
                K1 = base + n;
                K2 = base + 2 * n;
                K3 = base + 3 * n;
                if (NV == 5) K4 = base + 4 * n;
            }
            rhs(ip, dp, nu, x, kp, kc, K1);
            if (!guide) { stage_cost(ip, dp, x, &a0, &a1); s0 = a0; s1 = a1; }
            axpy(n, 0.5 * dt, K1, x, y);
            rhs(ip, dp, nu, y, kp, kc, K2);
            if (!guide) { stage_cost(ip, dp, y, &a0, &a1); s0 += 2.0 * a0; s1 += 2.0 * a1; }
            axpy(n, 0.5 * dt, K2, x, y);
            rhs(ip, dp, nu, y, kp, kc, K3);
            if (!guide) { stage_cost(ip, dp, y, &a0, &a1); s0 += 2.0 * a0; s1 += 2.0 * a1; }
            axpy(n, dt, K3, x, y);
            rhs(ip, dp, nu, y, kp, kc, K4);
            if (!guide) { stage_cost(ip, dp, y, &a0, &a1); p0 += dt / 6.0 * (s0 + a0); p1 += dt / 6.0 * (s1 + a1); }
            const double c = dt / 6.0;
            for (I i = 0; i < n; i++) x[i] += c * (K1[i] + 2.0 * K2[i] + 2.0 * K3[i] + K4[i]);
        }
        q0 += p0;
        q1 += p1;
        if (nodes && p >= g) memcpy(nodes + (p - g + 1) * n, x, sizeof(double) * n);
    }
    double terminal = 0.0;
    if (guide) {
        const I N = ip[IN], A = M + N;
        for (I i = M; i < A; i++) {
            const double ex = x[i] - dp[DTX], ey = x[Ap + i] - dp[DTY];
            terminal += ex * ex + ey * ey;
        }
        terminal *= dp[DWE];
        terms[0] = terminal;
        terms[1] = dp[DRW] * run;
        terms[2] = dp[DTIME] * tf;
    } else {
        terms[0] = q0;
        terms[1] = q1;
        terms[2] = dp[DRW] * run;
    }
    terms[3] = dp[DINVM] * run;
    return terms[0] + terms[1] + terms[2];
}

/* J of controls U (column c of the 2M x K matrix at U + 2M c: kappa_p then kappa_c) and final time tf.
   terms (4): the cost terms (ocp.costs.TERM_NAMES of the kind).  nodes (optional): the states at the K + 1 nodes.
   mode: GBR_VALUE the forward sweep alone; GBR_TAPE the forward sweep, keeping in work what the reverse sweep needs;
   GBR_GRADIENT both sweeps; GBR_REVERSE the reverse sweep alone, from the tape an earlier call left in work for the
   same U and tf (J is not recomputed: the return value is 0).  gU, gtf: dJ/dU and dJ/dtf (the two last modes). */
enum { GBR_VALUE, GBR_TAPE, GBR_GRADIENT, GBR_REVERSE };

double gbr_evaluate(const I* ip, const double* dp, const double* nu, const double* x0, const double* frac, const I* ctrl,
                    const double* U, double tf, int mode, double* terms, double* nodes, double* gU, double* gtf, double* work)
{
    const I M = ip[IM], Ap = ip[IAP], P = ip[IP], m = ip[ISUB], K = ip[IK];
    const I n = 4 * Ap, NV = stored(ip), guide = ip[IGUIDE];
    const int gradient = mode != GBR_VALUE;
    double* store = work;
    double* s = work + (gradient ? P * m * NV * n : 0);
    double *x = s, *y = s + n, *k1 = s + 2 * n, *k2 = s + 3 * n, *xb = s + 6 * n, *acc = s + 7 * n;
    const double h = tf / (double)K;
    double J = 0.0;
    if (mode != GBR_REVERSE) J = forward(ip, dp, nu, x0, frac, ctrl, U, tf, gradient, terms, nodes, store, s);
    if (mode == GBR_VALUE || mode == GBR_TAPE) return J;

    /* The reverse sweep: xb is the adjoint of the state after the current step, acc that of the state before it. */
    memset(gU, 0, sizeof(double) * 2 * M * K);
    memset(xb, 0, sizeof(double) * n);
    double gt = 0.0;
    if (guide) {
        const I N = ip[IN], A = M + N;
        for (I i = M; i < A; i++) {
            xb[i] = 2.0 * dp[DWE] * (x[i] - dp[DTX]);
            xb[Ap + i] = 2.0 * dp[DWE] * (x[Ap + i] - dp[DTY]);
        }
        gt = dp[DTIME];
    }
    double* yb = k1;
    double* wk = k2;
    for (I p = P - 1; p >= 0; p--) {
        const double* kp = U + 2 * M * ctrl[p];
        const double* kc = kp + M;
        double* kpb = gU + 2 * M * ctrl[p];
        double* kcb = kpb + M;
        const double hp = frac[p] * h, dt = hp / (double)m;
        double kc2 = 0.0;
        for (I j = 0; j < M; j++) {
            kc2 += kc[j] * kc[j];
            kcb[j] += 2.0 * dp[DRW] * hp * kc[j];
        }
        double dtb = 0.0;
        for (I st = m - 1; st >= 0; st--) {
            const double* X = store + (p * m + st) * NV * n;
            const double *K1 = X + n, *K2 = X + 2 * n, *K3 = X + 3 * n, *K4 = X + 4 * n;
            /* stage 4: y4 = x + dt k3 */
            axpy(n, dt, K3, X, y);
            memset(yb, 0, sizeof(double) * n);
            if (!guide) stage_cost_grad(ip, dp, y, dt / 6.0, yb);
            for (I i = 0; i < n; i++) wk[i] = dt / 6.0 * xb[i];
            rhs_vjp(ip, dp, nu, y, kp, kc, wk, yb, kpb, kcb);
            if (guide) dtb += dot(n, yb, K3);
            for (I i = 0; i < n; i++) { acc[i] = xb[i] + yb[i]; wk[i] = dt / 3.0 * xb[i] + dt * yb[i]; }
            /* stage 3: y3 = x + dt/2 k2 */
            axpy(n, 0.5 * dt, K2, X, y);
            memset(yb, 0, sizeof(double) * n);
            if (!guide) stage_cost_grad(ip, dp, y, dt / 3.0, yb);
            rhs_vjp(ip, dp, nu, y, kp, kc, wk, yb, kpb, kcb);
            if (guide) dtb += 0.5 * dot(n, yb, K2);
            for (I i = 0; i < n; i++) { acc[i] += yb[i]; wk[i] = dt / 3.0 * xb[i] + 0.5 * dt * yb[i]; }
            /* stage 2: y2 = x + dt/2 k1 */
            axpy(n, 0.5 * dt, K1, X, y);
            memset(yb, 0, sizeof(double) * n);
            if (!guide) stage_cost_grad(ip, dp, y, dt / 3.0, yb);
            rhs_vjp(ip, dp, nu, y, kp, kc, wk, yb, kpb, kcb);
            if (guide) dtb += 0.5 * dot(n, yb, K1);
            for (I i = 0; i < n; i++) { acc[i] += yb[i]; wk[i] = dt / 6.0 * xb[i] + 0.5 * dt * yb[i]; }
            /* stage 1: y1 = x */
            memset(yb, 0, sizeof(double) * n);
            if (!guide) stage_cost_grad(ip, dp, X, dt / 6.0, yb);
            rhs_vjp(ip, dp, nu, X, kp, kc, wk, yb, kpb, kcb);
            if (guide) {
                double sk = 0.0;
                for (I i = 0; i < n; i++) sk += xb[i] * (K1[i] + 2.0 * K2[i] + 2.0 * K3[i] + K4[i]);
                dtb += sk / 6.0;
            }
            for (I i = 0; i < n; i++) xb[i] = acc[i] + yb[i];
        }
        if (guide) gt += dtb * dt / tf + dp[DRW] * kc2 * frac[p] / (double)K;
    }
    if (gtf) *gtf = gt;
    return J;
}
"""
