// Reductions. `T` is float or double (see launch.rs). Every value is
// combined in double (ACC), as the CPU kernels accumulate in f64, and
// intermediate passes keep double partials. Each output (or partial) is
// combined in a fixed order (a sequential loop per thread, then a fixed
// shuffle tree), so results are the same run to run: no atomics.
//
// The host splits a reduction into passes over tensors viewed as
// [outer, len, inner]: `rows_*` when inner == 1 (a warp or a block per
// output, reading along the row), `cols` otherwise (a thread per output,
// coalesced over inner). A pass may cut `len` into `splits` chunks of
// `chunk`, writing [outer, splits, inner] partials that a later pass
// combines.

typedef double ACC;

// Op codes: 0 sum (mean sums and scales at the last pass), 2 max, 3 min.
template <int OP> __device__ __forceinline__ ACC ident() {
    if constexpr (OP == 2) return __longlong_as_double(0xfff0000000000000LL);  // -inf
    else if constexpr (OP == 3) return __longlong_as_double(0x7ff0000000000000LL);  // +inf
    else return 0.0;
}

// NaN propagates through max and min, as on the CPU.
template <int OP> __device__ __forceinline__ ACC comb(ACC a, ACC b) {
    if constexpr (OP == 2) return (b > a || b != b) ? b : a;
    else if constexpr (OP == 3) return (b < a || b != b) ? b : a;
    else return a + b;
}

template <int OP> __device__ __forceinline__ ACC warp_reduce(ACC v) {
    for (int o = 16; o > 0; o >>= 1) v = comb<OP>(v, __shfl_down_sync(0xffffffffu, v, o));
    return v;
}

// One warp per (row, split).
template <int OP, typename In, typename Out>
__device__ void rows_warp(const In* x, Out* y, i64 len, i64 splits, i64 chunk, i64 ntasks, ACC scale) {
    const int lane = threadIdx.x & 31;
    const i64 wpb = blockDim.x >> 5;
    for (i64 t = blockIdx.x * wpb + (threadIdx.x >> 5); t < ntasks; t += (i64)gridDim.x * wpb) {
        const i64 row = t / splits, s = t % splits;
        const i64 b = s * chunk, e = min(len, b + chunk);
        const In* r = x + row * len;
        ACC acc = ident<OP>();
#pragma unroll 4
        for (i64 j = b + lane; j < e; j += 32) acc = comb<OP>(acc, (ACC)r[j]);
        acc = warp_reduce<OP>(acc);
        if (lane == 0) y[t] = (Out)(acc * scale);
    }
}

// One block per (row, split), for long rows.
template <int OP, typename In, typename Out>
__device__ void rows_block(const In* x, Out* y, i64 len, i64 splits, i64 chunk, i64 ntasks, ACC scale) {
    __shared__ ACC part[32];
    const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, nw = blockDim.x >> 5;
    for (i64 t = blockIdx.x; t < ntasks; t += gridDim.x) {
        const i64 row = t / splits, s = t % splits;
        const i64 b = s * chunk, e = min(len, b + chunk);
        const In* r = x + row * len;
        ACC acc = ident<OP>();
#pragma unroll 4
        for (i64 j = b + threadIdx.x; j < e; j += blockDim.x) acc = comb<OP>(acc, (ACC)r[j]);
        acc = warp_reduce<OP>(acc);
        if (lane == 0) part[warp] = acc;
        __syncthreads();
        if (warp == 0) {
            acc = lane < nw ? part[lane] : ident<OP>();
            acc = warp_reduce<OP>(acc);
            if (lane == 0) y[t] = (Out)(acc * scale);
        }
        __syncthreads();
    }
}

// One thread per (outer, split, inner).
template <int OP, typename In, typename Out>
__device__ void cols(const In* x, Out* y, i64 outer, i64 len, i64 inner, i64 splits, i64 chunk, ACC scale) {
    FOR_EACH(t, outer * splits * inner) {
        const i64 i = t % inner, q = t / inner;
        const i64 s = q % splits, o = q / splits;
        const i64 b = s * chunk, e = min(len, b + chunk);
        const In* p = x + o * len * inner + i;
        ACC acc = ident<OP>();
#pragma unroll 4
        for (i64 r = b; r < e; ++r) acc = comb<OP>(acc, (ACC)p[r * inner]);
        y[t] = (Out)(acc * scale);
    }
}

#define BY_OP(op, CALL) \
    switch (op) {       \
    case 0: CALL(0); break; \
    case 2: CALL(2); break; \
    default: CALL(3); break; \
    }

// Suffix: element type of the input and output, t = T, a = ACC.
#define REDUCE_KERNELS(SUF, IN, OUT)                                                                   \
    extern "C" __global__ void rows_warp_##SUF(const IN* x, OUT* y, i64 len, i64 splits, i64 chunk,    \
                                               i64 ntasks, int op, ACC scale) {                        \
        BY_OP(op, ROWS_WARP_CALL)                                                                      \
    }                                                                                                  \
    extern "C" __global__ void rows_block_##SUF(const IN* x, OUT* y, i64 len, i64 splits, i64 chunk,   \
                                                i64 ntasks, int op, ACC scale) {                       \
        BY_OP(op, ROWS_BLOCK_CALL)                                                                     \
    }                                                                                                  \
    extern "C" __global__ void cols_##SUF(const IN* x, OUT* y, i64 outer, i64 len, i64 inner,          \
                                          i64 splits, i64 chunk, int op, ACC scale) {                  \
        BY_OP(op, COLS_CALL)                                                                           \
    }

#define ROWS_WARP_CALL(K) rows_warp<K>(x, y, len, splits, chunk, ntasks, scale)
#define ROWS_BLOCK_CALL(K) rows_block<K>(x, y, len, splits, chunk, ntasks, scale)
#define COLS_CALL(K) cols<K>(x, y, outer, len, inner, splits, chunk, scale)

REDUCE_KERNELS(tt, T, T)
REDUCE_KERNELS(ta, T, ACC)
REDUCE_KERNELS(at, ACC, T)
REDUCE_KERNELS(aa, ACC, ACC)

// Does (vb, ib) beat (va, ia) for argmax? The first NaN wins, else the
// first largest value; ia < 0 marks "no element yet".
__device__ __forceinline__ bool beats(T va, i64 ia, T vb, i64 ib) {
    if (ib < 0) return false;
    if (ia < 0) return true;
    const bool na = va != va, nb = vb != vb;
    if (na || nb) return nb && (!na || ib < ia);
    return vb > va || (vb == va && ib < ia);
}

// Argmax along len of [outer, len, inner], a thread per output.
extern "C" __global__ void argmax_cols(const T* x, T* y, i64 outer, i64 len, i64 inner) {
    FOR_EACH(t, outer * inner) {
        const i64 i = t % inner, o = t / inner;
        const T* p = x + o * len * inner + i;
        T bv = p[0];
        i64 best = 0;
        for (i64 k = 1; k < len; ++k) {
            const T v = p[k * inner];
            if (v > bv || (v != v && bv == bv)) {
                best = k;
                bv = v;
            }
        }
        y[t] = (T)best;
    }
}

// Argmax along contiguous rows, a warp per row.
extern "C" __global__ void argmax_rows(const T* x, T* y, i64 rows, i64 len) {
    const int lane = threadIdx.x & 31;
    const i64 wpb = blockDim.x >> 5;
    for (i64 row = blockIdx.x * wpb + (threadIdx.x >> 5); row < rows; row += (i64)gridDim.x * wpb) {
        const T* r = x + row * len;
        T bv = (T)0;
        i64 bi = -1;
        for (i64 j = lane; j < len; j += 32) {
            const T v = r[j];
            if (beats(bv, bi, v, j)) {
                bv = v;
                bi = j;
            }
        }
        for (int o = 16; o > 0; o >>= 1) {
            const T ov = __shfl_down_sync(0xffffffffu, bv, o);
            const i64 oi = __shfl_down_sync(0xffffffffu, bi, o);
            if (beats(bv, bi, ov, oi)) {
                bv = ov;
                bi = oi;
            }
        }
        if (lane == 0) y[row] = (T)bi;
    }
}
