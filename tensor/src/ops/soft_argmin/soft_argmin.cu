// Fused level upsampling + softmax(−cost) + expected disparity (see
// ops/soft_argmin.rs). One thread per pixel; the level taps of the D
// disparities are computed once per block into shared memory, exactly as
// the host computes them (double precision, half-pixel centres).

struct Taps {
    int* l0;
    T* w0;
    T* w1;
};

__device__ __forceinline__ Taps load_taps(int L, int D) {
    extern __shared__ unsigned char smem[];
    Taps t;
    t.w0 = (T*)smem;
    t.w1 = t.w0 + D;
    t.l0 = (int*)(t.w1 + D);
    for (int d = threadIdx.x; d < D; d += blockDim.x) {
        double scale = (double)L / (double)D;
        double s = scale * ((double)d + 0.5) - 0.5;
        if (s < 0.0) s = 0.0;
        int a = (int)floor(s);
        if (a > L - 1) a = L - 1;
        double lam = s - (double)a;
        lam = lam < 0.0 ? 0.0 : (lam > 1.0 ? 1.0 : lam);
        t.l0[d] = a;
        t.w0[d] = (T)(1.0 - lam);
        t.w1[d] = (T)lam;
    }
    __syncthreads();
    return t;
}

__device__ __forceinline__ T level_cost(const T* xp, i64 plane, int L, const Taps& t, int d) {
    int a = t.l0[d];
    int b = a + 1 < L ? a + 1 : L - 1;
    return t.w0[d] * xp[a * plane] + t.w1[d] * xp[b * plane];
}

// Maximum and normaliser of −cost over the levels, and the expected level.
__device__ __forceinline__ void pixel_stats(const T* xp, i64 plane, int L, int D, const Taps& t,
                                            T* m_out, T* s_out, T* e_out) {
    T m = -level_cost(xp, plane, L, t, 0);
    for (int d = 1; d < D; ++d) m = fmax(m, -level_cost(xp, plane, L, t, d));
    T s = 0, e = 0;
    for (int d = 0; d < D; ++d) {
        T p = exp(-level_cost(xp, plane, L, t, d) - m);
        s += p;
        e += (T)d * p;
    }
    *m_out = m;
    *s_out = s;
    *e_out = e / s;
}

extern "C" __global__ void soft_argmin_forward(const T* x, T* y, i64 pixels, i64 plane, int L, int D) {
    Taps t = load_taps(L, D);
    FOR_EACH(i, pixels) {
        i64 b = i / plane, p = i % plane;
        const T* xp = x + b * L * plane + p;
        T m, s, e;
        pixel_stats(xp, plane, L, D, t, &m, &s, &e);
        y[i] = e;
    }
}

extern "C" __global__ void soft_argmin_backward(const T* x, const T* g, T* gx, i64 pixels, i64 plane, int L, int D) {
    Taps t = load_taps(L, D);
    FOR_EACH(i, pixels) {
        i64 b = i / plane, p = i % plane;
        const T* xp = x + b * L * plane + p;
        T* gp = gx + b * L * plane + p;
        for (int l = 0; l < L; ++l) gp[l * plane] = 0;
        T m, s, e;
        pixel_stats(xp, plane, L, D, t, &m, &s, &e);
        T gi = g[i];
        for (int d = 0; d < D; ++d) {
            T q = -gi * (exp(-level_cost(xp, plane, L, t, d) - m) / s) * ((T)d - e);
            int a = t.l0[d];
            int c = a + 1 < L ? a + 1 : L - 1;
            gp[a * plane] += t.w0[d] * q;
            gp[c * plane] += t.w1[d] * q;
        }
    }
}
