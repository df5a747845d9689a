// 2-D max and average pooling over N×C×H×W, forward and backward, with the
// window geometry of the CPU twin (ops/pool.rs). One thread per output
// (forward) or per input element (backward: a gather over the windows that
// hold it, in the CPU twin's order, so no atomics are needed).

struct Pool {
    i64 planes;          // N·C
    i64 ih, iw, oh, ow;  // input and output plane sizes
    i64 kh, kw, sh, sw, ph, pw;
};

// Window `o` along one axis in padded coordinates [start, end), end
// clipped to the padded input (a ceil-mode overhang is not part of it).
__device__ __forceinline__ void padded(i64 o, i64 k, i64 s, i64 p, i64 in, i64* start, i64* end) {
    *start = o * s - p;
    *end = min(*start + k, in + p);
}

// The outputs [lo, hi] whose window holds input index i (empty if lo > hi).
__device__ __forceinline__ void windows_of(i64 i, i64 k, i64 s, i64 p, i64 out, i64* lo, i64* hi) {
    i64 num = i + p - k + 1;
    *lo = num <= 0 ? 0 : (num + s - 1) / s;
    *hi = min((i + p) / s, out - 1);
}

// Row-major scan; the first maximum wins, a NaN wins and propagates (the
// last NaN's index), the index starting at the window's first element.
extern "C" __global__ void max_pool2d_fwd(const T* x, T* y, unsigned* idx, Pool p) {
    i64 n = p.planes * p.oh * p.ow;
    FOR_EACH(i, n) {
        i64 ow = i % p.ow, oh = (i / p.ow) % p.oh, plane = i / (p.ow * p.oh);
        i64 hs, he, ws, we;
        padded(oh, p.kh, p.sh, p.ph, p.ih, &hs, &he);
        padded(ow, p.kw, p.sw, p.pw, p.iw, &ws, &we);
        hs = max(hs, (i64)0); ws = max(ws, (i64)0);
        he = min(he, p.ih); we = min(we, p.iw);
        const T* xp = x + plane * p.ih * p.iw;
        T best = (T)-__longlong_as_double(0x7ff0000000000000LL);  // −∞
        i64 at = hs * p.iw + ws;
        for (i64 r = hs; r < he; ++r) {
            for (i64 c = ws; c < we; ++c) {
                T v = xp[r * p.iw + c];
                if (v > best || v != v) {
                    best = v;
                    at = r * p.iw + c;
                }
            }
        }
        y[i] = best;
        idx[i] = (unsigned)at;
    }
}

// Each input element sums the gradients of the outputs whose maximum it
// is, in output order.
extern "C" __global__ void max_pool2d_bwd(const T* g, const unsigned* idx, T* gx, Pool p) {
    i64 n = p.planes * p.ih * p.iw;
    FOR_EACH(i, n) {
        i64 c = i % p.iw, r = (i / p.iw) % p.ih, plane = i / (p.iw * p.ih);
        i64 oh0, oh1, ow0, ow1;
        windows_of(r, p.kh, p.sh, p.ph, p.oh, &oh0, &oh1);
        windows_of(c, p.kw, p.sw, p.pw, p.ow, &ow0, &ow1);
        unsigned me = (unsigned)(r * p.iw + c);
        const T* gp = g + plane * p.oh * p.ow;
        const unsigned* ip = idx + plane * p.oh * p.ow;
        T acc = (T)0;
        for (i64 oh = oh0; oh <= oh1; ++oh) {
            for (i64 ow = ow0; ow <= ow1; ++ow) {
                i64 o = oh * p.ow + ow;
                if (ip[o] == me) acc += gp[o];
            }
        }
        gx[i] = acc;
    }
}

// Padded zeros count in the divisor (count_include_pad), the ceil-mode
// overhang does not.
__device__ __forceinline__ i64 divisor(const Pool& p, i64 oh, i64 ow) {
    i64 hs, he, ws, we;
    padded(oh, p.kh, p.sh, p.ph, p.ih, &hs, &he);
    padded(ow, p.kw, p.sw, p.pw, p.iw, &ws, &we);
    return (he - hs) * (we - ws);
}

extern "C" __global__ void avg_pool2d_fwd(const T* x, T* y, Pool p) {
    i64 n = p.planes * p.oh * p.ow;
    FOR_EACH(i, n) {
        i64 ow = i % p.ow, oh = (i / p.ow) % p.oh, plane = i / (p.ow * p.oh);
        i64 hs, he, ws, we;
        padded(oh, p.kh, p.sh, p.ph, p.ih, &hs, &he);
        padded(ow, p.kw, p.sw, p.pw, p.iw, &ws, &we);
        hs = max(hs, (i64)0); ws = max(ws, (i64)0);
        he = min(he, p.ih); we = min(we, p.iw);
        const T* xp = x + plane * p.ih * p.iw;
        T acc = (T)0;
        for (i64 r = hs; r < he; ++r)
            for (i64 c = ws; c < we; ++c) acc += xp[r * p.iw + c];
        y[i] = acc / (T)divisor(p, oh, ow);
    }
}

// Output rows in ascending order, columns in descending order: the order
// in which the CPU twin adds each window's share.
extern "C" __global__ void avg_pool2d_bwd(const T* g, T* gx, Pool p) {
    i64 n = p.planes * p.ih * p.iw;
    FOR_EACH(i, n) {
        i64 c = i % p.iw, r = (i / p.iw) % p.ih, plane = i / (p.iw * p.ih);
        i64 oh0, oh1, ow0, ow1;
        windows_of(r, p.kh, p.sh, p.ph, p.oh, &oh0, &oh1);
        windows_of(c, p.kw, p.sw, p.pw, p.ow, &ow0, &ow1);
        const T* gp = g + plane * p.oh * p.ow;
        T acc = (T)0;
        for (i64 oh = oh0; oh <= oh1; ++oh)
            for (i64 ow = ow1; ow >= ow0; --ow)
                acc += gp[oh * p.ow + ow] / (T)divisor(p, oh, ow);
        gx[i] = acc;
    }
}
