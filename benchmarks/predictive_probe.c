/* A hand-written timing probe for benchmarks/predictive_trial.py: its Gauss-Newton step
 * on the pendulum (differences for the Jacobian, as the trial), in C.
 *     gcc -O2 -o /tmp/probe benchmarks/predictive_probe.c -lm && /tmp/probe
 * It times the planning alone (the warm start by the flat-input law is left out). */
#include <math.h>
#include <stdio.h>
#include <time.h>
#define N 20
#define NX 3
static void rhs(const double *x, double u, double *d) { d[0] = x[1]; d[1] = -cos(x[2]) + x[0]*u*u; d[2] = u; }
static double predict(const double *x0, const double *U, double dt, double *Y) {
    double x[NX], k1[NX], k2[NX], k3[NX], k4[NX], t[NX], h = dt / 2, worst = 1e300;
    for (int i = 0; i < NX; i++) x[i] = x0[i];
    for (int j = 0; j < N; j++) {
        for (int s = 0; s < 2; s++) {
            rhs(x, U[j], k1); for (int i = 0; i < NX; i++) t[i] = x[i] + h/2*k1[i];
            rhs(t, U[j], k2); for (int i = 0; i < NX; i++) t[i] = x[i] + h/2*k2[i];
            rhs(t, U[j], k3); for (int i = 0; i < NX; i++) t[i] = x[i] + h*k3[i];
            rhs(t, U[j], k4); for (int i = 0; i < NX; i++) x[i] += h/6*(k1[i] + 2*k2[i] + 2*k3[i] + k4[i]);
        }
        Y[j] = x[0];
        double m = fmin(x[2], M_PI - x[2]); if (m < worst) worst = m;
    }
    return worst;
}
static double cost(const double *x, const double *U, const double *target, double prev, double dt) {
    double Y[N]; double w = predict(x, U, dt, Y), c = 0, p = prev;
    if (!(w >= 0.02)) return INFINITY;
    for (int j = 0; j < N; j++) { double e = Y[j] - target[j]; c += e*e + 1e-5*(U[j]-p)*(U[j]-p); p = U[j]; }
    return c;
}
static void gn(const double *x, double *U, const double *target, double prev, double dt, int iters) {
    double best = cost(x, U, target, prev, dt);
    for (int it = 0; it < iters; it++) {
        double Y0[N], Y[N], J[N][N], M[N][N], g[N], d[N], eps[N];
        predict(x, U, dt, Y0);
        for (int k = 0; k < N; k++) {
            double Uk[N]; for (int j = 0; j < N; j++) Uk[j] = U[j];
            eps[k] = 1e-6*(1 + fabs(U[k])); Uk[k] += eps[k];
            predict(x, Uk, dt, Y);
            for (int i = 0; i < N; i++) J[i][k] = (Y[i] - Y0[i]) / eps[k];
        }
        /* normal equations with the rate term: M = J'J + rho D'D + 1e-12 I */
        double r[N], rate[N];
        for (int i = 0; i < N; i++) { r[i] = Y0[i] - target[i]; rate[i] = U[i] - (i ? U[i-1] : prev); }
        for (int a = 0; a < N; a++) {
            double s = 0; for (int i = 0; i < N; i++) s += J[i][a]*r[i];
            s += 1e-5*(rate[a] - (a < N-1 ? rate[a+1] : 0)); g[a] = s;
            for (int b = 0; b <= a; b++) {
                double m = 0; for (int i = 0; i < N; i++) m += J[i][a]*J[i][b];
                if (a == b) m += 1e-5*(a < N-1 ? 2 : 1) + 1e-12; else if (a == b+1) m -= 1e-5;
                M[a][b] = M[b][a] = m;
            }
        }
        /* Cholesky */
        for (int a = 0; a < N; a++) {
            for (int b = 0; b <= a; b++) {
                double s = M[a][b]; for (int k = 0; k < b; k++) s -= M[a][k]*M[b][k];
                M[a][b] = (a == b) ? sqrt(s) : s / M[b][b];
            }
        }
        for (int a = 0; a < N; a++) { double s = -g[a]; for (int k = 0; k < a; k++) s -= M[a][k]*d[k]; d[a] = s / M[a][a]; }
        for (int a = N-1; a >= 0; a--) { double s = d[a]; for (int k = a+1; k < N; k++) s -= M[k][a]*d[k]; d[a] = s / M[a][a]; }
        double len = 1, tried[N]; int moved = 0;
        for (int l = 0; l < 5; l++, len /= 2) {
            for (int j = 0; j < N; j++) tried[j] = U[j] + len*d[j];
            double c = cost(x, tried, target, prev, dt);
            if (c < best) { best = c; for (int j = 0; j < N; j++) U[j] = tried[j]; moved = 1; break; }
        }
        if (!moved) break;
    }
}
int main(void) {
    double x[NX] = {0, 0.25, M_PI/2}, U[N], target[N], dt = 0.1;
    for (int j = 0; j < N; j++) { U[j] = -0.064; target[j] = 0.5*sin(0.5*(j+1)*dt); }
    for (int iters = 1; iters <= 5; iters += 4) {
        int reps = 2000; double U2[N];
        struct timespec a, b; clock_gettime(CLOCK_MONOTONIC, &a);
        for (int r = 0; r < reps; r++) { for (int j = 0; j < N; j++) U2[j] = U[j] + 1e-3*((r+j)%7); gn(x, U2, target, -0.064, dt, iters); }
        clock_gettime(CLOCK_MONOTONIC, &b);
        printf("iterations %d: %.1f us per step (u0 %.6f)\n", iters, ((b.tv_sec-a.tv_sec)*1e9 + (b.tv_nsec-a.tv_nsec))/reps/1e3, U2[0]);
    }
    return 0;
}
