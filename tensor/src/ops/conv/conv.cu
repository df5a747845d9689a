// Convolution kernels: the column matrix of the im2col fallback (vol2col),
// its adjoint as a gather (col2vol), and the bias add and bias gradient
// that both paths share. `T` is float or double (see launch.rs).

// Mirror of `ConvGeom` in conv/fallback.rs: spatial axes as depth, height,
// width (depth 1 for a 2-D problem).
struct ConvGeom {
    i64 c_in;
    i64 in[3];
    i64 k[3];
    i64 out[3];
    i64 stride[3];
    i64 pad[3];
    i64 dil[3];
};

// cols[b][r][j] = x[n0 + b] at the input position that kernel offset r
// (= c, kd, kh, kw) reads for output position p0 + j, 0 in the padding;
// b < nb, j < len, r < c_in * k_vol.
extern "C" __global__ void vol2col(const T* x, T* cols, ConvGeom g, i64 n0, i64 nb, i64 p0, i64 len) {
    const i64 k_vol = g.k[0] * g.k[1] * g.k[2];
    const i64 rows = g.c_in * k_vol;
    const i64 in_vol = g.in[0] * g.in[1] * g.in[2];
    FOR_EACH(i, nb * rows * len) {
        const i64 j = i % len;
        const i64 t = i / len;
        const i64 r = t % rows;
        const i64 b = t / rows;
        const i64 p = p0 + j;
        const i64 ow = p % g.out[2], oh = (p / g.out[2]) % g.out[1], od = p / (g.out[2] * g.out[1]);
        const i64 kw = r % g.k[2], kh = (r / g.k[2]) % g.k[1], kd = (r / (g.k[2] * g.k[1])) % g.k[0];
        const i64 c = r / k_vol;
        const i64 id = od * g.stride[0] - g.pad[0] + kd * g.dil[0];
        const i64 ih = oh * g.stride[1] - g.pad[1] + kh * g.dil[1];
        const i64 iw = ow * g.stride[2] - g.pad[2] + kw * g.dil[2];
        T v = (T)0;
        if (id >= 0 && id < g.in[0] && ih >= 0 && ih < g.in[1] && iw >= 0 && iw < g.in[2]) {
            v = x[((n0 + b) * g.c_in + c) * in_vol + (id * g.in[1] + ih) * g.in[2] + iw];
        }
        cols[i] = v;
    }
}

// Output index along one axis that kernel offset `kk` maps onto input
// index `i`, or -1 where none does.
__device__ __forceinline__ i64 source(i64 i, i64 kk, i64 pad, i64 dil, i64 stride, i64 out) {
    const i64 z = i + pad - kk * dil;
    if (z < 0 || z % stride != 0) return -1;
    const i64 o = z / stride;
    return o < out ? o : -1;
}

// dx[n0 + b][c0 + cl] = the sum, over kernel offsets, of the column
// gradient dcols[b][cl * k_vol + offset] at the output position that reads
// the element (b < nb, cl < ct). Each thread gathers one input element, so
// the sums need no atomics and run in a fixed order.
extern "C" __global__ void col2vol(const T* dcols, T* dx, ConvGeom g, i64 n0, i64 nb, i64 c0, i64 ct) {
    const i64 k_vol = g.k[0] * g.k[1] * g.k[2];
    const i64 in_vol = g.in[0] * g.in[1] * g.in[2];
    const i64 out_vol = g.out[0] * g.out[1] * g.out[2];
    FOR_EACH(i, nb * ct * in_vol) {
        const i64 v = i % in_vol;
        const i64 t = i / in_vol;
        const i64 cl = t % ct;
        const i64 b = t / ct;
        const i64 iw = v % g.in[2], ih = (v / g.in[2]) % g.in[1], id = v / (g.in[2] * g.in[1]);
        const T* base = dcols + (b * ct + cl) * k_vol * out_vol;
        T acc = (T)0;
        for (i64 kd = 0; kd < g.k[0]; ++kd) {
            const i64 od = source(id, kd, g.pad[0], g.dil[0], g.stride[0], g.out[0]);
            if (od < 0) continue;
            for (i64 kh = 0; kh < g.k[1]; ++kh) {
                const i64 oh = source(ih, kh, g.pad[1], g.dil[1], g.stride[1], g.out[1]);
                if (oh < 0) continue;
                for (i64 kw = 0; kw < g.k[2]; ++kw) {
                    const i64 ow = source(iw, kw, g.pad[2], g.dil[2], g.stride[2], g.out[2]);
                    if (ow < 0) continue;
                    acc += base[((kd * g.k[1] + kh) * g.k[2] + kw) * out_vol + (od * g.out[1] + oh) * g.out[2] + ow];
                }
            }
        }
        dx[((n0 + b) * g.c_in + c0 + cl) * in_vol + v] = acc;
    }
}

// y[n][ch][p] += bias[ch] for a tensor of n * c planes of vol values.
extern "C" __global__ void add_bias(T* y, const T* bias, i64 n, i64 c, i64 vol) {
    FOR_EACH(i, n * c * vol) y[i] += bias[(i / vol) % c];
}

#define SUM_THREADS 256

// Sum of a block's `v` (SUM_THREADS threads), valid in thread 0.
__device__ __forceinline__ double block_sum(double v) {
    __shared__ double part[SUM_THREADS];
    part[threadIdx.x] = v;
    __syncthreads();
    for (int s = SUM_THREADS / 2; s > 0; s >>= 1) {
        if (threadIdx.x < s) part[threadIdx.x] += part[threadIdx.x + s];
        __syncthreads();
    }
    return part[0];
}

// Bias gradient, first pass: block ((ch * n + img) * pieces + piece) sums
// values piece * chunk .. (piece + 1) * chunk of plane (img, ch) into
// partial[blockIdx.x], in double. Fixed pieces and a fixed tree keep the
// result the same from run to run.
extern "C" __global__ void channel_partials(const T* g, double* partial, i64 n, i64 c, i64 vol, i64 chunk, i64 pieces) {
    const i64 piece = blockIdx.x % pieces;
    const i64 plane = blockIdx.x / pieces;
    const i64 ch = plane / n, img = plane % n;
    const T* src = g + (img * c + ch) * vol;
    const i64 end = min(vol, (piece + 1) * chunk);
    double acc = 0.0;
    for (i64 e = piece * chunk + threadIdx.x; e < end; e += SUM_THREADS) acc += (double)src[e];
    const double s = block_sum(acc);
    if (threadIdx.x == 0) partial[blockIdx.x] = s;
}

// Bias gradient, second pass: block ch adds its channel's `per_channel`
// partial sums (n planes of `pieces` each).
extern "C" __global__ void channel_finish(const double* partial, T* out, i64 per_channel) {
    const i64 ch = blockIdx.x;
    double acc = 0.0;
    for (i64 p = threadIdx.x; p < per_channel; p += SUM_THREADS) acc += partial[ch * per_channel + p];
    const double s = block_sum(acc);
    if (threadIdx.x == 0) out[ch] = (T)s;
}
