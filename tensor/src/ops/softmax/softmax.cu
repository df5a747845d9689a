// Softmax and log-softmax along the middle of [outer, len, inner], and
// their backward. `T` is float or double (see launch.rs).
//
// Rows (inner == 1) get a warp or a block each; other dims a thread per
// (outer, inner) position looping over len, which coalesces over the
// contiguous inner positions. The forward takes the maximum and the sum of
// exponentials in one online pass (the sum rescaled when the maximum
// grows), then writes: two reads and one write of each value. As on the
// CPU, a maximum that is not finite (all -inf, or +inf present) is taken
// as 0; those softmaxes are summed again plainly.

typedef double ACC;

__device__ __forceinline__ T neg_inf() {
    return (T)__longlong_as_double(0xfff0000000000000LL);
}

// Fold x into the running maximum m and sum s of exp(· - m). NaN never
// becomes the maximum (as Rust's max) but makes the sum NaN.
__device__ __forceinline__ void online(T& m, T& s, T x) {
    if (x > m) {
        s = s * exp(m - x) + (T)1;
        m = x;
    } else if (x != neg_inf()) {
        s += exp(x - m);
    }
}

// Combine two (max, sum) pairs; symmetric, so a butterfly leaves every
// lane with the same bits.
__device__ __forceinline__ void merge(T& m, T& s, T m2, T s2) {
    const T mm = m2 > m ? m2 : m;
    const T a = m == mm ? s : s * exp(m - mm);
    const T b = m2 == mm ? s2 : s2 * exp(m2 - mm);
    m = mm;
    s = a + b;
}

// Every thread of the group (a warp, or the whole block when BLOCK) ends
// with the combined value.
template <bool BLOCK> __device__ void group_merge(T& m, T& s) {
    for (int o = 16; o > 0; o >>= 1) {
        const T m2 = __shfl_xor_sync(0xffffffffu, m, o), s2 = __shfl_xor_sync(0xffffffffu, s, o);
        merge(m, s, m2, s2);
    }
    if constexpr (BLOCK) {
        __shared__ T pm[32], ps[32];
        const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, nw = blockDim.x >> 5;
        if (lane == 0) {
            pm[warp] = m;
            ps[warp] = s;
        }
        __syncthreads();
        m = pm[0];
        s = ps[0];
        for (int w = 1; w < nw; ++w) merge(m, s, pm[w], ps[w]);
        __syncthreads();
    }
}

template <bool BLOCK, typename V> __device__ void group_sum(V& v) {
    for (int o = 16; o > 0; o >>= 1) v += __shfl_xor_sync(0xffffffffu, v, o);
    if constexpr (BLOCK) {
        __shared__ V p[32];
        const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, nw = blockDim.x >> 5;
        if (lane == 0) p[warp] = v;
        __syncthreads();
        v = p[0];
        for (int w = 1; w < nw; ++w) v += p[w];
        __syncthreads();
    }
}

// The task loop of the row kernels: `t` is this group's row, `tid` and
// `nt` its thread index and size.
#define ROW_LOOP(BLOCK, rows)                                                              \
    const int tid = BLOCK ? threadIdx.x : (threadIdx.x & 31);                              \
    const int nt = BLOCK ? blockDim.x : 32;                                                \
    const i64 first = BLOCK ? (i64)blockIdx.x : (i64)blockIdx.x * (blockDim.x >> 5) + (threadIdx.x >> 5); \
    const i64 step = BLOCK ? (i64)gridDim.x : (i64)gridDim.x * (blockDim.x >> 5);          \
    for (i64 t = first; t < (rows); t += step)

template <bool BLOCK, bool LOG> __device__ void rows_fwd(const T* x, T* y, i64 rows, i64 len) {
    ROW_LOOP(BLOCK, rows) {
        const T* xr = x + t * len;
        T* yr = y + t * len;
        T m = neg_inf(), s = (T)0;
        for (i64 j = tid; j < len; j += nt) online(m, s, xr[j]);
        group_merge<BLOCK>(m, s);
        if (!isfinite(m)) {
            m = (T)0;
            s = (T)0;
            for (i64 j = tid; j < len; j += nt) s += exp(xr[j]);
            group_sum<BLOCK>(s);
        }
        if (LOG) {
            const T shift = log(s) + m;
            for (i64 j = tid; j < len; j += nt) yr[j] = xr[j] - shift;
        } else {
            for (i64 j = tid; j < len; j += nt) yr[j] = exp(xr[j] - m) / s;
        }
    }
}

template <bool LOG> __device__ void cols_fwd(const T* x, T* y, i64 outer, i64 len, i64 inner) {
    FOR_EACH(t, outer * inner) {
        const i64 i = t % inner, o = t / inner;
        const T* p = x + o * len * inner + i;
        T* q = y + o * len * inner + i;
        T m = neg_inf(), s = (T)0;
#pragma unroll 4
        for (i64 k = 0; k < len; ++k) online(m, s, p[k * inner]);
        if (!isfinite(m)) {
            m = (T)0;
            s = (T)0;
            for (i64 k = 0; k < len; ++k) s += exp(p[k * inner]);
        }
        if (LOG) {
            const T shift = log(s) + m;
            for (i64 k = 0; k < len; ++k) q[k * inner] = p[k * inner] - shift;
        } else {
            for (i64 k = 0; k < len; ++k) q[k * inner] = exp(p[k * inner] - m) / s;
        }
    }
}

// Backward, given the forward's output y and the upstream gradient g:
// softmax: y ⊙ (g − Σ g ⊙ y) as g ⊙ y − y ⊙ s; log-softmax: g − exp(y) ⊙ Σ g.
// The sum is taken in double and rounded, as the CPU's composed ops do.
template <bool LOG> __device__ __forceinline__ ACC bw_term(T y, T g) {
    return LOG ? (ACC)g : (ACC)(g * y);
}
template <bool LOG> __device__ __forceinline__ T bw_out(T y, T g, T s) {
    return LOG ? g - exp(y) * s : g * y - y * s;
}

template <bool BLOCK, bool LOG> __device__ void rows_bwd(const T* y, const T* g, T* dx, i64 rows, i64 len) {
    ROW_LOOP(BLOCK, rows) {
        const T* yr = y + t * len;
        const T* gr = g + t * len;
        ACC acc = 0.0;
        for (i64 j = tid; j < len; j += nt) acc += bw_term<LOG>(yr[j], gr[j]);
        group_sum<BLOCK>(acc);
        const T s = (T)acc;
        for (i64 j = tid; j < len; j += nt) dx[t * len + j] = bw_out<LOG>(yr[j], gr[j], s);
    }
}

template <bool LOG> __device__ void cols_bwd(const T* y, const T* g, T* dx, i64 outer, i64 len, i64 inner) {
    FOR_EACH(t, outer * inner) {
        const i64 i = t % inner, o = t / inner;
        const i64 base = o * len * inner + i;
        ACC acc = 0.0;
#pragma unroll 4
        for (i64 k = 0; k < len; ++k) acc += bw_term<LOG>(y[base + k * inner], g[base + k * inner]);
        const T s = (T)acc;
        for (i64 k = 0; k < len; ++k) {
            const i64 j = base + k * inner;
            dx[j] = bw_out<LOG>(y[j], g[j], s);
        }
    }
}

// Entry points; `log` selects log-softmax.
extern "C" __global__ void fwd_rows_warp(const T* x, T* y, i64 rows, i64 len, int log) {
    if (log) rows_fwd<false, true>(x, y, rows, len);
    else rows_fwd<false, false>(x, y, rows, len);
}
extern "C" __global__ void fwd_rows_block(const T* x, T* y, i64 rows, i64 len, int log) {
    if (log) rows_fwd<true, true>(x, y, rows, len);
    else rows_fwd<true, false>(x, y, rows, len);
}
extern "C" __global__ void fwd_cols(const T* x, T* y, i64 outer, i64 len, i64 inner, int log) {
    if (log) cols_fwd<true>(x, y, outer, len, inner);
    else cols_fwd<false>(x, y, outer, len, inner);
}
extern "C" __global__ void bwd_rows_warp(const T* y, const T* g, T* dx, i64 rows, i64 len, int log) {
    if (log) rows_bwd<false, true>(y, g, dx, rows, len);
    else rows_bwd<false, false>(y, g, dx, rows, len);
}
extern "C" __global__ void bwd_rows_block(const T* y, const T* g, T* dx, i64 rows, i64 len, int log) {
    if (log) rows_bwd<true, true>(y, g, dx, rows, len);
    else rows_bwd<true, false>(y, g, dx, rows, len);
}
extern "C" __global__ void bwd_cols(const T* y, const T* g, T* dx, i64 outer, i64 len, i64 inner, int log) {
    if (log) cols_bwd<true>(y, g, dx, outer, len, inner);
    else cols_bwd<false>(y, g, dx, outer, len, inner);
}
