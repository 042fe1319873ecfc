/* The C of the laws that more than one extension runs (adbsmc_ros.core._kernels, which wraps each for
 * Python, and adbsmc_ros.experiments._loop_kernels, the offline 2-DOF closed loop): one copy of the
 * arithmetic, so both run the same operations in the same order (docs/speed.md, "The compiled path"). */
#ifndef ADBSMC_LAW_KERNELS_H
#define ADBSMC_LAW_KERNELS_H

#include "_kernels_common.h"

/* out = tau_full - G (robot adds gravity) or tau_full; tau_last = tau_full only when out is finite (G at any
 * alignment: every law's kernel shares this) */
static inline int finish(int n, const double *tau_full, kin G, int rag, double *out, double *tau_last)
{
    int ok = 1;
    for (int i = 0; i < n; i++) {
        double v = rag ? tau_full[i] - KI(G, i) : tau_full[i];
        out[i] = v;
        if (!isfinite(v))
            ok = 0;
    }
    if (ok)
        for (int i = 0; i < n; i++)
            tau_last[i] = tau_full[i];
    return ok;
}

/* ADBSMC._law (with its observer), τ − G and the applied torque: adbsmc_law's arithmetic (see there for
 * the buffers); *h_hat_out = ĥ; returns whether out is finite */
static inline int adbsmc_law_core(npy_intp n, const double *X, double *B, double *W6, kmat M, const double *nle,
                                  const double *G, const double *C, double *K, double *z, double *xi,
                                  const double *ta, double *tau, double *out, double *tl, double dt, long mode,
                                  int rag, double d0, double d1, double d2, double *h_hat_out)
{
    const npy_intp n2 = 2 * n, o = 11 * n;
    const double *dq = X + n, *ddq_d = X + 4 * n;
    /* |E|^(γ−1) and α sig^γ1(e), β sig^γ2(ė) (W6[0:2n], W6[2n:4n]); ‖E‖ */
    double ss = 0.0;
    for (npy_intp i = 0; i < n2; i++) {
        double Ei = B[i];
        double A = pow(fabs(Ei), C[i]);
        W6[i] = A;
        W6[n2 + i] = (Ei * A) * C[n2 + i];
        ss += Ei * Ei;
    }
    const double norm_E = sqrt(ss);
    ss = 0.0;
    for (npy_intp i = 0; i < n; i++) { /* Eq. 20 */
        double s = (B[i] + W6[n2 + i]) + W6[n2 + n + i];
        B[n2 + i] = s;
        ss += s * s;
    }
    const double norm_s = sqrt(ss);
    double k0 = K[0], k1 = K[1], k2 = K[2];
    if (dt > 0.0) { /* Eq. 27, exact for a frozen input over dt */
        k0 = k0 * d0 + (1.0 - d0) * norm_s / C[o + 2];
        k1 = k1 * d1 + (1.0 - d1) * (norm_s * norm_E) / C[o + 3];
        k2 = k2 * d2 + (1.0 - d2) * (norm_s * pow(norm_E, 2.0)) / C[o + 4];
        K[0] = k0, K[1] = k1, K[2] = k2;
    }
    const double h_hat = k0 + k1 * norm_E + k2 * pow(norm_E, 2.0); /* Eq. 26 */
    /* observer: r = nle − τ − p, z+ = r + M (M + dt X⁻¹)⁻¹ (z − r), ξ̂ = z + p, p = X⁻¹ q̇ */
    const double *Xinv = C + o + 5;
    int solved = 1;
    if (mode == 1) {
        if (dt > 0.0) {
            double r[KMAXN], w[KMAXN], L[KMAXN * KMAXN];
            for (npy_intp i = 0; i < n; i++) {
                r[i] = (nle[i] - ta[i]) - Xinv[i] * dq[i];
                w[i] = z[i] - r[i];
            }
            /* Cholesky of A = M + dt X⁻¹ (lower triangle of the symmetric M), then A w = (z − r) */
            for (npy_intp j = 0; j < n && solved; j++) {
                double d = KM(M, j, j) + dt * Xinv[j];
                for (npy_intp k = 0; k < j; k++)
                    d -= L[j * n + k] * L[j * n + k];
                if (!(d > 0.0)) {
                    solved = 0;
                    break;
                }
                d = sqrt(d);
                L[j * n + j] = d;
                for (npy_intp i = j + 1; i < n; i++) {
                    double v = KM(M, i, j);
                    for (npy_intp k = 0; k < j; k++)
                        v -= L[i * n + k] * L[j * n + k];
                    L[i * n + j] = v / d;
                }
            }
            if (solved) {
                for (npy_intp i = 0; i < n; i++) {
                    double v = w[i];
                    for (npy_intp k = 0; k < i; k++)
                        v -= L[i * n + k] * w[k];
                    w[i] = v / L[i * n + i];
                }
                for (npy_intp i = n - 1; i >= 0; i--) {
                    double v = w[i];
                    for (npy_intp k = i + 1; k < n; k++)
                        v -= L[k * n + i] * w[k];
                    w[i] = v / L[i * n + i];
                }
                for (npy_intp i = 0; i < n; i++) {
                    double acc = 0.0;
                    for (npy_intp j = 0; j < n; j++)
                        acc += KM(M, i, j) * w[j];
                    z[i] = r[i] + acc;
                }
            } else { /* M + dt X⁻¹ not positive definite (a broken model): no estimate, no torque */
                for (npy_intp i = 0; i < n; i++)
                    z[i] = NAN;
            }
        }
        for (npy_intp i = 0; i < n; i++)
            xi[i] = z[i] + Xinv[i] * dq[i];
    } else if (mode == 0) {
        for (npy_intp i = 0; i < n; i++)
            xi[i] = 0.0;
    }
    /* fal(ė, 2−γ2, δ), fal(s, a, δ) on F = [ė, s] (W6[4n:6n]) */
    for (npy_intp i = 0; i < n2; i++) {
        double F = B[n + i], af = fabs(F), dl = C[9 * n + i];
        if (af < dl)
            af = dl;
        W6[2 * n2 + i] = F * pow(af, C[2 * n2 + i]);
    }
    const double coef_s = -C[o + 1] * (C[o] + h_hat);
    double v[KMAXN];
    for (npy_intp i = 0; i < n; i++) {
        double coef_de = W6[i] * C[3 * n2 + i] - C[7 * n + i];
        v[i] = ((ddq_d[i] + coef_de * W6[2 * n2 + i]) + coef_s * W6[2 * n2 + n + i]) + B[n2 + i] * C[8 * n + i];
    }
    for (npy_intp i = 0; i < n; i++) { /* Eqs. 28-30: M (q̈_d − shaping + τ_adp) + C q̇ + G − ξ̂ */
        double acc = 0.0;
        for (npy_intp j = 0; j < n; j++)
            acc += KM(M, i, j) * v[j];
        tau[i] = (acc + nle[i]) - xi[i];
    }
    *h_hat_out = h_hat;
    const kin Gk = {(const char *)G};
    return finish((int)n, tau, Gk, rag, out, tl);
}

/* TwoLinkModel.dynamics's formulas operation for operation: M (2x2, row-major), nle, G
 * (P = [m1, m2, l1, l2, J2, g, l1², l2²]) */
static inline void two_link_core(const double *P, const double *q, const double *dq, double *M, double *nle, double *G)
{
    const double q1 = q[0], q2 = q[1], v1 = dq[0], v2 = dq[1];
    const double m1 = P[0], m2 = P[1], l1 = P[2], l2 = P[3], J2 = P[4], g = P[5], l1s = P[6], l2s = P[7];
    double c2 = cos(q2);
    double m11 = (m1 + m2) * l1s + m2 * l2s + 2.0 * l1 * l2 * m2 * c2;
    double m12 = m2 * l2s + m2 * l1 * l2 * c2;
    double m22 = m2 * l2s + J2;
    double h = m2 * l1 * l2 * sin(q2);
    double c12 = cos(q1 + q2);
    double g2 = m2 * l2 * g * c12;
    double g1 = (m1 * l2 + m2 * l1) * g * cos(q1) + g2;
    M[0] = m11, M[1] = m12, M[2] = m12, M[3] = m22;
    nle[0] = -h * v2 * v1 - h * (v1 + v2) * v2 + g1;
    nle[1] = h * v1 * v1 + g2;
    G[0] = g1, G[1] = g2;
}

#endif
