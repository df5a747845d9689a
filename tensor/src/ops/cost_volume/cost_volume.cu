// The concatenation cost volume of SPEC §2 (CPU twin: ops/cost_volume.rs)
// from features N×F×H×W, a volume N×2F×L×H×W. `own` is the view's own
// features, `other` the other view's. Left view (right = 0): level d,
// column x holds own(x) and other(x − d), zero where x − d < 0. Right view
// (right = 1): own(x) and other(x + d), zero where x + d ≥ W.

// Whether level d has a value at column x.
__device__ __forceinline__ bool valid(int right, i64 x, i64 d, i64 w) {
    return right ? x + d < w : x >= d;
}

extern "C" __global__ void cost_volume_fwd(const T* own, const T* other, T* out,
                                           i64 n, i64 f, i64 levels, i64 h, i64 w, int right) {
    i64 total = n * 2 * f * levels * h * w;
    FOR_EACH(i, total) {
        i64 q = i / w, x = i - q * w;
        i64 y = q % h;
        q /= h;
        i64 d = q % levels;
        q /= levels;
        i64 k = q % (2 * f), b = q / (2 * f);
        T v = (T)0;
        if (valid(right, x, d, w)) {
            if (k < f) v = own[((b * f + k) * h + y) * w + x];
            else v = other[((b * f + k - f) * h + y) * w + (right ? x + d : x - d)];
        }
        out[i] = v;
    }
}

// One thread per feature element: the sums over levels of the volume's
// gradient at the places that copied it, in ascending level as the CPU
// twin adds them.
extern "C" __global__ void cost_volume_bwd(const T* g, T* own_grad, T* other_grad,
                                           i64 n, i64 f, i64 levels, i64 h, i64 w, int right) {
    i64 total = n * f * h * w;
    i64 plane = h * w;
    FOR_EACH(i, total) {
        i64 q = i / w, x = i - q * w;
        i64 y = q % h;
        q /= h;
        i64 k = q % f, b = q / f;
        const T* mine = g + (b * 2 * f + k) * levels * plane + y * w;
        const T* theirs = g + (b * 2 * f + f + k) * levels * plane + y * w;
        T a = (T)0, o = (T)0;
        for (i64 d = 0; d < levels; ++d) {
            if (valid(right, x, d, w)) a += mine[d * plane + x];
            // The output column that copied this feature into the second half.
            i64 xo = right ? x - d : x + d;
            if (xo >= 0 && xo < w) o += theirs[d * plane + xo];
        }
        own_grad[i] = a;
        other_grad[i] = o;
    }
}
