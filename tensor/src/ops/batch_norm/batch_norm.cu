// Batch normalisation over N×C×S (S: the spatial positions of a plane),
// statistics per channel; CPU twin: ops/batch_norm. Every sum is taken in
// double in a fixed order (per-block partial sums over fixed slices, a
// tree in shared memory, then the partials in order), so results do not
// vary from run to run. Per-channel statistics are double vectors [C].

#define BN_BLOCK 256

// Launch: grid (parts, C), BN_BLOCK threads. Block `part` of channel `ch`
// covers, in every plane, positions part·BN_BLOCK + t, stepping by
// parts·BN_BLOCK.
__device__ __forceinline__ void reduce_pair(double* a, double* b, double s1, double s2) {
    int t = threadIdx.x;
    a[t] = s1;
    b[t] = s2;
    __syncthreads();
    for (int k = BN_BLOCK / 2; k > 0; k >>= 1) {
        if (t < k) {
            a[t] += a[t + k];
            b[t] += b[t + k];
        }
        __syncthreads();
    }
}

// Partial Σ(x − x₀) and Σ(x − x₀)² per block, x₀ the channel's first
// value (a shift that keeps the variance from cancelling).
extern "C" __global__ void bn_stats_partial(const T* x, double* partial, i64 n, i64 c, i64 s) {
    __shared__ double a[BN_BLOCK], b[BN_BLOCK];
    i64 ch = blockIdx.y, part = blockIdx.x, parts = gridDim.x;
    double shift = (double)x[ch * s];
    double s1 = 0.0, s2 = 0.0;
    for (i64 p = 0; p < n; ++p) {
        const T* xp = x + (p * c + ch) * s;
        for (i64 j = part * BN_BLOCK + threadIdx.x; j < s; j += parts * BN_BLOCK) {
            double v = (double)xp[j] - shift;
            s1 += v;
            s2 += v * v;
        }
    }
    reduce_pair(a, b, s1, s2);
    if (threadIdx.x == 0) {
        partial[(ch * parts + part) * 2] = a[0];
        partial[(ch * parts + part) * 2 + 1] = b[0];
    }
}

// One thread per channel: mean, biased variance and 1/sqrt(var + eps).
extern "C" __global__ void bn_stats_finish(const T* x, const double* partial, double* mean, double* var,
                                           double* invstd, i64 c, i64 s, i64 count, i64 parts, double eps) {
    FOR_EACH(ch, c) {
        double s1 = 0.0, s2 = 0.0;
        for (i64 k = 0; k < parts; ++k) {
            s1 += partial[(ch * parts + k) * 2];
            s2 += partial[(ch * parts + k) * 2 + 1];
        }
        double m = s1 / (double)count;
        double v = fmax(s2 / (double)count - m * m, 0.0);
        mean[ch] = (double)x[ch * s] + m;
        var[ch] = v;
        invstd[ch] = 1.0 / sqrt(v + eps);
    }
}

// 1/sqrt(var + eps) of a variance vector of the element type.
extern "C" __global__ void bn_invstd(const T* var, double* invstd, i64 c, double eps) {
    FOR_EACH(ch, c) invstd[ch] = 1.0 / sqrt((double)var[ch] + eps);
}

// Launch: grid (N·C, chunks), BN_BLOCK threads; block (plane, chunk)
// covers positions chunk·BN_BLOCK + t of its plane, stepping by
// chunks·BN_BLOCK.
#define PLANE_LOOP(j, s) \
    for (i64 j = (i64)blockIdx.y * BN_BLOCK + threadIdx.x; j < (s); j += (i64)gridDim.y * BN_BLOCK)

// y = (x − mean)·(weight·invstd) + bias, the coefficients rounded to T
// as the CPU twin does.
extern "C" __global__ void bn_apply(const T* x, const double* mean, const double* invstd, const T* weight,
                                    const T* bias, T* y, i64 c, i64 s) {
    i64 plane = blockIdx.x, ch = plane % c;
    T m = (T)mean[ch];
    T a = (T)((double)weight[ch] * invstd[ch]);
    T sh = bias[ch];
    const T* xp = x + plane * s;
    T* yp = y + plane * s;
    PLANE_LOOP(j, s) yp[j] = (xp[j] - m) * a + sh;
}

// Partial Σg and Σg·(x − mean) per block (the layout of bn_stats_partial).
extern "C" __global__ void bn_bwd_partial(const T* x, const T* g, const double* mean, double* partial,
                                          i64 n, i64 c, i64 s) {
    __shared__ double a[BN_BLOCK], b[BN_BLOCK];
    i64 ch = blockIdx.y, part = blockIdx.x, parts = gridDim.x;
    double m = mean[ch];
    double sg = 0.0, sgx = 0.0;
    for (i64 p = 0; p < n; ++p) {
        i64 base = (p * c + ch) * s;
        for (i64 j = part * BN_BLOCK + threadIdx.x; j < s; j += parts * BN_BLOCK) {
            double gv = (double)g[base + j];
            sg += gv;
            sgx += gv * ((double)x[base + j] - m);
        }
    }
    reduce_pair(a, b, sg, sgx);
    if (threadIdx.x == 0) {
        partial[(ch * parts + part) * 2] = a[0];
        partial[(ch * parts + part) * 2 + 1] = b[0];
    }
}

// One thread per channel: the weight and bias gradients and the three
// coefficients of the input gradient A·g + B·(x − mean) + C (B and C are
// zero when the statistics are constants).
extern "C" __global__ void bn_bwd_finish(const double* partial, const double* invstd, const T* weight,
                                         double* coef, T* gw, T* gb, i64 c, i64 count, i64 parts,
                                         int batch_stats) {
    FOR_EACH(ch, c) {
        double sg = 0.0, sgx = 0.0;
        for (i64 k = 0; k < parts; ++k) {
            sg += partial[(ch * parts + k) * 2];
            sgx += partial[(ch * parts + k) * 2 + 1];
        }
        double is = invstd[ch];
        double a = (double)weight[ch] * is;
        double bb = 0.0, cc = 0.0;
        if (batch_stats) {
            bb = -a * is * is * sgx / (double)count;
            cc = -a * sg / (double)count;
        }
        coef[ch * 3] = a;
        coef[ch * 3 + 1] = bb;
        coef[ch * 3 + 2] = cc;
        gw[ch] = (T)(sgx * is);
        gb[ch] = (T)sg;
    }
}

// The input gradient (launch as bn_apply).
extern "C" __global__ void bn_bwd_input(const T* x, const T* g, const double* mean, const double* coef,
                                        T* gx, i64 c, i64 s) {
    i64 plane = blockIdx.x, ch = plane % c;
    T a = (T)coef[ch * 3], bb = (T)coef[ch * 3 + 1], cc = (T)coef[ch * 3 + 2];
    T m = (T)mean[ch];
    const T* xp = x + plane * s;
    const T* gp = g + plane * s;
    T* out = gx + plane * s;
    PLANE_LOOP(j, s) out[j] = a * gp[j] + bb * (xp[j] - m) + cc;
}

// The running statistics after a batch: (1 − momentum)·old + momentum·batch,
// the batch variance scaled by `unbias`; rounded as the CPU twin.
extern "C" __global__ void bn_update_running(const T* old_mean, const T* old_var, const double* mean,
                                             const double* var, T* new_mean, T* new_var, i64 c,
                                             double momentum, double unbias) {
    FOR_EACH(ch, c) {
        double keep = 1.0 - momentum;
        new_mean[ch] = (T)__dadd_rn(__dmul_rn(keep, (double)old_mean[ch]), momentum * mean[ch] * 1.0);
        new_var[ch] = (T)__dadd_rn(__dmul_rn(keep, (double)old_var[ch]), momentum * var[ch] * unbias);
    }
}
