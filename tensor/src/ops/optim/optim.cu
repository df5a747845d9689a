// One fused Adam step. `T` is float or double (see launch.rs).
//
// Every operation is an explicitly rounded intrinsic, so the compiler
// cannot fuse a multiply and an add: the results are bit-identical to the
// CPU's, which evaluates the same expressions left to right.

__device__ __forceinline__ float add_rn(float a, float b) { return __fadd_rn(a, b); }
__device__ __forceinline__ float sub_rn(float a, float b) { return __fsub_rn(a, b); }
__device__ __forceinline__ float mul_rn(float a, float b) { return __fmul_rn(a, b); }
__device__ __forceinline__ float div_rn(float a, float b) { return __fdiv_rn(a, b); }
__device__ __forceinline__ float sqrt_rn(float a) { return __fsqrt_rn(a); }
__device__ __forceinline__ double add_rn(double a, double b) { return __dadd_rn(a, b); }
__device__ __forceinline__ double sub_rn(double a, double b) { return __dsub_rn(a, b); }
__device__ __forceinline__ double mul_rn(double a, double b) { return __dmul_rn(a, b); }
__device__ __forceinline__ double div_rn(double a, double b) { return __ddiv_rn(a, b); }
__device__ __forceinline__ double sqrt_rn(double a) { return __dsqrt_rn(a); }

// m ← m + (1−β₁)(g − m); v ← β₂v + (1−β₂)g²;
// p_out ← p + (−lr/(1−β₁ᵗ))·m / (√v / √(1−β₂ᵗ) + ε).
extern "C" __global__ void adam(const T* p, const T* g, T* m, T* v, T* out, i64 n, T one_m_b1, T b2,
                                T one_m_b2, T neg_step, T bias2_sqrt, T eps) {
    FOR_EACH(i, n) {
        const T gi = g[i];
        const T mi = add_rn(m[i], mul_rn(one_m_b1, sub_rn(gi, m[i])));
        const T vi = add_rn(mul_rn(v[i], b2), mul_rn(mul_rn(one_m_b2, gi), gi));
        m[i] = mi;
        v[i] = vi;
        const T denom = add_rn(div_rn(sqrt_rn(vi), bias2_sqrt), eps);
        out[i] = add_rn(p[i], div_rn(mul_rn(neg_step, mi), denom));
    }
}
