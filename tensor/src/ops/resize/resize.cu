// Bilinear and trilinear resizing (PyTorch's interpolate, linear modes) of
// N×C×[D×]H×W, forward and backward. A 4-D input is resized as a 5-D one
// with D = 1. Taps follow the CPU twin (ops/resize.rs): source coordinates
// in double without fused multiply-adds, so the same taps and weights come
// out; an axis whose size does not change is copied (one tap).

struct Resize {
    i64 planes;      // N·C
    i64 in[3];       // D, H, W of the input
    i64 out[3];      // and of the output
    int align;       // align_corners
};

// The left tap of output index i along an axis and the fraction towards
// the right tap (PyTorch's area_pixel_compute_source_index, linear).
__device__ __forceinline__ i64 left_tap(i64 in, i64 out, int align, i64 i, double* lambda) {
    double s;
    if (align) {
        double scale = out > 1 ? (double)(in - 1) / (double)(out - 1) : 0.0;
        s = __dmul_rn(scale, (double)i);
    } else {
        double scale = (double)in / (double)out;
        s = fmax(__dadd_rn(__dmul_rn(scale, (double)i + 0.5), -0.5), 0.0);
    }
    i64 a = min((i64)floor(s), in - 1);
    *lambda = fmin(fmax(s - (double)a, 0.0), 1.0);
    return a;
}

// Output `i`'s weight on input `j` along an axis of changing size.
__device__ __forceinline__ T tap_weight(i64 in, i64 out, int align, i64 i, i64 j) {
    double lambda;
    i64 a = left_tap(in, out, align, i, &lambda);
    i64 b = min(a + 1, in - 1);
    T w = (T)0;
    if (a == j) w += (T)(1.0 - lambda);
    if (b == j) w += (T)lambda;
    return w;
}

// The first output index whose left tap is at least t (out if none).
__device__ i64 first_reaching(i64 in, i64 out, int align, i64 t) {
    if (t <= 0) return 0;
    if (t > in - 1) return out;
    double est;
    if (align) {
        double scale = out > 1 ? (double)(in - 1) / (double)(out - 1) : 0.0;
        est = scale > 0.0 ? ceil((double)t / scale) : (double)out;
    } else {
        est = ceil(((double)t + 0.5) * (double)out / (double)in - 0.5);
    }
    i64 i = (i64)fmin(fmax(est, 0.0), (double)out);
    double l;
    while (i > 0 && left_tap(in, out, align, i - 1, &l) >= t) --i;
    while (i < out && left_tap(in, out, align, i, &l) < t) ++i;
    return i;
}

// Taps of output index i along axis a: sources and weights, 1 or 2 of them.
__device__ __forceinline__ int taps(const Resize& r, int a, i64 i, i64 src[2], T w[2]) {
    if (r.in[a] == r.out[a]) {
        src[0] = i;
        w[0] = (T)1;
        return 1;
    }
    double lambda;
    src[0] = left_tap(r.in[a], r.out[a], r.align, i, &lambda);
    src[1] = min(src[0] + 1, r.in[a] - 1);
    w[0] = (T)(1.0 - lambda);
    w[1] = (T)lambda;
    return 2;
}

extern "C" __global__ void resize_fwd(const T* x, T* y, Resize r) {
    i64 od = r.out[0], oh = r.out[1], ow = r.out[2];
    i64 n = r.planes * od * oh * ow;
    FOR_EACH(i, n) {
        i64 q = i / ow, c = i - q * ow;
        i64 q2 = q / oh, b = q - q2 * oh;
        i64 plane = q2 / od, a = q2 - plane * od;
        i64 sd[2], sh[2], sw[2];
        T wd[2], wh[2], ww[2];
        int nd = taps(r, 0, a, sd, wd), nh = taps(r, 1, b, sh, wh), nw = taps(r, 2, c, sw, ww);
        const T* xp = x + plane * r.in[0] * r.in[1] * r.in[2];
        T acc = (T)0;
        for (int u = 0; u < nd; ++u) {
            T su = (T)0;
            for (int v = 0; v < nh; ++v) {
                const T* row = xp + (sd[u] * r.in[1] + sh[v]) * r.in[2];
                T sv = (T)0;
                for (int k = 0; k < nw; ++k) sv += ww[k] * row[sw[k]];
                su += wh[v] * sv;
            }
            acc += wd[u] * su;
        }
        y[i] = acc;
    }
}

// The outputs [lo, hi) that read input j along axis a.
__device__ __forceinline__ void readers(const Resize& r, int a, i64 j, i64* lo, i64* hi) {
    if (r.in[a] == r.out[a]) {
        *lo = j;
        *hi = j + 1;
        return;
    }
    *lo = first_reaching(r.in[a], r.out[a], r.align, j - 1);
    *hi = first_reaching(r.in[a], r.out[a], r.align, j + 1);
}

__device__ __forceinline__ T weight_on(const Resize& r, int a, i64 i, i64 j) {
    if (r.in[a] == r.out[a]) return (T)1;
    return tap_weight(r.in[a], r.out[a], r.align, i, j);
}

#define W_CACHE 16

// One thread per input element gathers the gradients of the outputs that
// read it (no atomics: deterministic).
extern "C" __global__ void resize_bwd(const T* g, T* gx, Resize r) {
    i64 id = r.in[0], ih = r.in[1], iw = r.in[2];
    i64 n = r.planes * id * ih * iw;
    FOR_EACH(i, n) {
        i64 q = i / iw, c = i - q * iw;
        i64 q2 = q / ih, b = q - q2 * ih;
        i64 plane = q2 / id, a = q2 - plane * id;
        i64 d0, d1, h0, h1, w0, w1;
        readers(r, 0, a, &d0, &d1);
        readers(r, 1, b, &h0, &h1);
        readers(r, 2, c, &w0, &w1);
        // The innermost weights are reused for every (d, h) pair.
        T wc[W_CACHE];
        bool cached = w1 - w0 <= W_CACHE;
        if (cached)
            for (i64 k = w0; k < w1; ++k) wc[k - w0] = weight_on(r, 2, k, c);
        const T* gp = g + plane * r.out[0] * r.out[1] * r.out[2];
        T acc = (T)0;
        for (i64 u = d0; u < d1; ++u) {
            T wu = weight_on(r, 0, u, a);
            T su = (T)0;
            for (i64 v = h0; v < h1; ++v) {
                T wv = weight_on(r, 1, v, b);
                const T* row = gp + (u * r.out[1] + v) * r.out[2];
                T sv = (T)0;
                for (i64 k = w0; k < w1; ++k)
                    sv += (cached ? wc[k - w0] : weight_on(r, 2, k, c)) * row[k];
                su += wv * sv;
            }
            acc += wu * su;
        }
        gx[i] = acc;
    }
}
