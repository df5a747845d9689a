// The horizontal warp of SPEC §3 (CPU twin: ops/warp.rs): sample an
// N×C×H×W map at (x + sign·D(x, y), y), linearly along x, the position
// clamped to [0, W − 1]. Forward and both gradients, all gathers (no
// atomics): the image gradient of pixel x' sums, in ascending x as the
// CPU twin does, the outputs x of its row that sample next to it; they lie
// within the row's reach max|sign·D| + 3 of it.

__device__ __forceinline__ float mul_rn(float a, float b) { return __fmul_rn(a, b); }
__device__ __forceinline__ double mul_rn(double a, double b) { return __dmul_rn(a, b); }
__device__ __forceinline__ float add_rn(float a, float b) { return __fadd_rn(a, b); }
__device__ __forceinline__ double add_rn(double a, double b) { return __dadd_rn(a, b); }

// Where column x samples: the left neighbour, the fraction towards the
// right one, and whether the position lies strictly inside (0, W − 1)
// (a clamped position reads one pixel and passes no gradient to the
// disparity). Rounded as the CPU twin: no fused multiply-add.
__device__ __forceinline__ bool sample(i64 x, T d, T sign, i64 w, i64* x0, T* f) {
    T p = add_rn((T)x, mul_rn(sign, d));
    T last = (T)(w - 1);
    if (p > (T)0 && p < last) {
        *x0 = (i64)p;
        *f = p - (T)*x0;
        return true;
    }
    *x0 = p >= last ? w - 1 : 0;
    *f = (T)0;
    return false;
}

// n = N·C·H·W outputs; disp is N×1×H×W.
extern "C" __global__ void warp_fwd(const T* img, const T* disp, T* out, i64 n, i64 c, i64 h, i64 w, T sign) {
    FOR_EACH(i, n) {
        i64 row = i / w, x = i - row * w;
        i64 y = row % h, b = row / (c * h);
        i64 x0;
        T f;
        bool inside = sample(x, disp[(b * h + y) * w + x], sign, w, &x0, &f);
        const T* src = img + row * w;
        out[i] = ((T)1 - f) * src[x0] + f * src[x0 + (inside ? 1 : 0)];
    }
}

#define REACH_BLOCK 256

// Per row of the disparity (N·H rows), how far a sample can land from its
// column: floor(max|sign·D|) + 3, or the width where a value is not finite
// (NaN and ±inf positions clamp to an edge from anywhere).
extern "C" __global__ void warp_reach(const T* disp, double* reach, i64 rows, i64 w, T sign) {
    __shared__ double top[REACH_BLOCK];
    for (i64 row = blockIdx.x; row < rows; row += gridDim.x) {
        double m = 0.0;
        for (i64 x = threadIdx.x; x < w; x += blockDim.x) {
            double v = fabs((double)mul_rn(sign, disp[row * w + x]));
            m = v <= 1e300 ? fmax(m, v) : (double)w;
        }
        top[threadIdx.x] = m;
        __syncthreads();
        for (int s = blockDim.x / 2; s > 0; s >>= 1) {
            if (threadIdx.x < s) top[threadIdx.x] = fmax(top[threadIdx.x], top[threadIdx.x + s]);
            __syncthreads();
        }
        if (threadIdx.x == 0) reach[row] = fmin(floor(top[0]) + 3.0, (double)w);
        __syncthreads();
    }
}

// One thread per pixel (n, y, x') of the image gradient, all channels.
extern "C" __global__ void warp_bwd_image(const T* g, const T* disp, const double* reach, T* gi,
                                          i64 n, i64 c, i64 h, i64 w, T sign) {
    i64 plane = h * w;
    FOR_EACH(i, n * h * w) {
        i64 row = i / w, xt = i - row * w;
        i64 y = row % h, b = row / h;
        i64 r = (i64)reach[row];
        i64 lo = max(xt - r, (i64)0), hi = min(xt + r, w - 1);
        i64 base = (b * c * h + y) * w;
        for (i64 ch = 0; ch < c; ++ch) gi[base + ch * plane + xt] = (T)0;
        for (i64 x = lo; x <= hi; ++x) {
            i64 x0;
            T f;
            bool inside = sample(x, disp[row * w + x], sign, w, &x0, &f);
            T weight;
            if (x0 == xt) weight = (T)1 - f;
            else if (inside && x0 + 1 == xt) weight = f;
            else continue;
            for (i64 ch = 0; ch < c; ++ch)
                gi[base + ch * plane + xt] += weight * g[base + ch * plane + x];
        }
    }
}

// One thread per disparity value: the slope of the interpolation times
// sign, summed over channels; zero where the position is clamped.
extern "C" __global__ void warp_bwd_disp(const T* img, const T* disp, const T* g, T* gd,
                                         i64 n, i64 c, i64 h, i64 w, T sign) {
    i64 plane = h * w;
    FOR_EACH(i, n * h * w) {
        i64 row = i / w, x = i - row * w;
        i64 y = row % h, b = row / h;
        i64 x0;
        T f;
        if (!sample(x, disp[i], sign, w, &x0, &f)) {
            gd[i] = (T)0;
            continue;
        }
        i64 base = (b * c * h + y) * w;
        T acc = (T)0;
        for (i64 ch = 0; ch < c; ++ch) {
            const T* p = img + base + ch * plane;
            acc += g[base + ch * plane + x] * (p[x0 + 1] - p[x0]);
        }
        gd[i] = acc * sign;
    }
}
