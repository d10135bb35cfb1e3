/* SimAM forward for inference, fused into one C pass per channel plane.

   Eager PyTorch spends 6-7 passes over the activation (mean, subtract, square, sum, scale,
   sigmoid, multiply) and its sigmoid is exp-bound; on a 2-core CPU that made SimAM cost
   +12-16 % latency on the RGB model. Here each plane is read three times (mean, variance,
   gate) and written once, and the gate's exponential is a short polynomial that the compiler
   vectorises.

   out = x * sigmoid(e),  e = (x - mu)^2 / (4 (v + lambda)) + 0.5,  v = sum((x - mu)^2) / n,
   n = max(HW - 1, 1)  (lightlab.models.attention.SimAM is the reference definition).
   Since e >= 0.5, sigmoid(e) = 1 / (1 + 2^y) with y = -e log2(e) <= -0.72, and only 2^y for
   y <= 0 is needed. Agreement with the eager module: relative error < 2e-6 (tested). */
#include <stdint.h>
#include <string.h>

#define LOG2E 1.4426950408889634

/* 2^y for y <= 0: y = k + f with k = rint(y), |f| <= 0.5; 2^f = exp(f ln 2) by its degree-6
   Taylor polynomial (truncation < 1.3e-7 relative for |f ln 2| <= 0.347); 2^k by the
   exponent bits. y is clamped at -126 so the result stays a normal float (there 1 + 2^y
   rounds to 1 anyway). */
static inline float exp2_nonpositive(float y) {
    if (y < -126.0f) y = -126.0f;
    const float k = __builtin_rintf(y);
    const float f = (y - k) * 0.69314718055994531f;
    const float p = 1.0f + f * (1.0f + f * (0.5f + f * (1.0f / 6 + f * (1.0f / 24 + f * (1.0f / 120 + f * (1.0f / 720))))));
    const int32_t bits = ((int32_t)k + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

/* sum of (x - mu) or (x - mu)^2 over one plane, with 32 independent partial sums: a single
   accumulator makes the loop latency-bound (it was a third of the kernel's time). */
static double plane_sum(const float *x, long n, float mu, int squared) {
    float acc[32] = {0};
    long i = 0;
    for (; i + 32 <= n; i += 32) {
#pragma omp simd
        for (int j = 0; j < 32; ++j) {
            const float d = x[i + j] - mu;
            acc[j] += squared ? d * d : d;
        }
    }
    double s = 0.0;
    for (int j = 0; j < 32; ++j) s += acc[j];
    for (; i < n; ++i) {
        const float d = x[i] - mu;
        s += squared ? d * d : d;
    }
    return s;
}

/* x, out: `planes` contiguous planes of `hw` floats each (N*C planes of an NCHW tensor);
   out may alias x. gate_moments: NULL, or two doubles to which the sum and the sum of squares
   of every gate value are added (the statistics lightlab logs per light level), so that
   recording them does not need the slow eager path. */
void lightlab_simam_forward(const float *x, float *out, long planes, long hw, float lam, double *gate_moments) {
    for (long p = 0; p < planes; ++p) {
        const float *xp = x + p * hw;
        float *op = out + p * hw;
        const float mu = (float)(plane_sum(xp, hw, 0.0f, 0) / (double)hw);
        const double v = plane_sum(xp, hw, mu, 1) / (double)(hw > 1 ? hw - 1 : 1);
        const float a = (float)(-0.25 * LOG2E / (v + (double)lam));
        const float b = (float)(-0.5 * LOG2E);
        if (!gate_moments) {
#pragma omp simd
            for (long i = 0; i < hw; ++i) {
                const float d = xp[i] - mu;
                op[i] = xp[i] / (1.0f + exp2_nonpositive(d * d * a + b));
            }
            continue;
        }
        float g_sum = 0.0f, g_sq = 0.0f;  /* per plane: at most hw values in [0.62, 1] */
#pragma omp simd reduction(+ : g_sum, g_sq)
        for (long i = 0; i < hw; ++i) {
            const float d = xp[i] - mu;
            const float g = 1.0f / (1.0f + exp2_nonpositive(d * d * a + b));
            op[i] = xp[i] * g;
            g_sum += g;
            g_sq += g * g;
        }
        gate_moments[0] += g_sum;
        gate_moments[1] += g_sq;
    }
}
