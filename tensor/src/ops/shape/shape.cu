// Shape operations: strided copies (permute, narrow, flip, broadcast,
// the zero-padding gradient), a tiled transpose, gathers and scatters
// along one dimension, padding. `T` is float or double (see launch.rs).

#define MAX_DIMS 8
#define TILE 32

// Source strides (any sign, 0 for broadcasting) of a contiguous output.
struct Strided {
    i64 shape[MAX_DIMS];
    i64 stride[MAX_DIMS];
    int ndim;
};

__device__ __forceinline__ i64 source_offset(const Strided& s, i64 i) {
    i64 off = 0;
    for (int d = s.ndim - 1; d >= 0; --d) {
        const i64 size = s.shape[d];
        off += (i % size) * s.stride[d];
        i /= size;
    }
    return off;
}

// y[i] = x[base + offset of i], a thread per element (short last dims).
extern "C" __global__ void copy_flat(const T* x, T* y, i64 n, i64 base, Strided s) {
    FOR_EACH(i, n) y[i] = x[base + source_offset(s, i)];
}

// The same for rows of `cols` elements of source stride `col_stride`:
// the row offset is computed once per block row (`s` describes the
// dimensions before the last).
extern "C" __global__ void copy_rows(const T* x, T* y, i64 rows, i64 cols, i64 col_stride, i64 base, Strided s) {
    for (i64 r = blockIdx.y; r < rows; r += gridDim.y) {
        const T* xr = x + base + source_offset(s, r);
        T* yr = y + r * cols;
        for (i64 c = (i64)blockIdx.x * blockDim.x + threadIdx.x; c < cols; c += (i64)gridDim.x * blockDim.x)
            yr[c] = xr[c * col_stride];
    }
}

// Dimensions of a permutation other than the two tiled ones, with their
// input and output strides.
struct Batch {
    i64 shape[MAX_DIMS];
    i64 in_stride[MAX_DIMS];
    i64 out_stride[MAX_DIMS];
    int ndim;
};

// A permutation moving the input's contiguous dimension (output dim `a`,
// na entries, output stride a_stride) away from the end: 32×32 tiles read
// along a and written along the output's last dimension (nb entries,
// input stride b_stride), both coalesced. Blocks of 32×8 threads.
extern "C" __global__ void transpose_tiled(const T* x, T* y, i64 na, i64 nb, i64 a_stride, i64 b_stride,
                                           i64 base, i64 nbatch, Batch bt) {
    __shared__ T tile[TILE][TILE + 1];
    const i64 ta = (na + TILE - 1) / TILE, tb = (nb + TILE - 1) / TILE;
    const i64 ntiles = nbatch * ta * tb;
    for (i64 t = blockIdx.x; t < ntiles; t += gridDim.x) {
        const i64 jb = t % tb, q = t / tb;
        const i64 ja = q % ta;
        i64 rem = q / ta, in_off = base, out_off = 0;
        for (int d = bt.ndim - 1; d >= 0; --d) {
            const i64 c = rem % bt.shape[d];
            rem /= bt.shape[d];
            in_off += c * bt.in_stride[d];
            out_off += c * bt.out_stride[d];
        }
        const i64 a0 = ja * TILE, b0 = jb * TILE;
        for (int k = threadIdx.y; k < TILE; k += blockDim.y) {
            const i64 a = a0 + threadIdx.x, b = b0 + k;
            if (a < na && b < nb) tile[k][threadIdx.x] = x[in_off + a + b * b_stride];
        }
        __syncthreads();
        for (int k = threadIdx.y; k < TILE; k += blockDim.y) {
            const i64 a = a0 + k, b = b0 + threadIdx.x;
            if (a < na && b < nb) y[out_off + a * a_stride + b] = tile[threadIdx.x][k];
        }
        __syncthreads();
    }
}

// [outer, w_src] written into columns [off, off + w_src) of [outer, w_dst].
extern "C" __global__ void copy_into(const T* x, T* y, i64 outer, i64 w_src, i64 w_dst, i64 off) {
    FOR_EACH(i, outer * w_src) {
        const i64 o = i / w_src, j = i % w_src;
        y[o * w_dst + off + j] = x[i];
    }
}

// y = x[:, idx, :] of x viewed as [outer, size, inner].
extern "C" __global__ void index_select(const T* x, T* y, const i64* idx, i64 outer, i64 size, i64 count, i64 inner) {
    FOR_EACH(i, outer * count * inner) {
        const i64 c = i % inner, q = i / inner;
        const i64 k = q % count, o = q / count;
        y[i] = x[(o * size + idx[k]) * inner + c];
    }
}

// The gradient of index_select without atomics: entry j of y sums the
// rows src[start[j]..start[j+1]) of g (those k with idx[k] == j, in
// increasing k, the order the CPU adds them in).
extern "C" __global__ void index_add(const T* g, T* y, const i64* start, const i64* src, i64 outer, i64 count,
                                     i64 size, i64 inner) {
    FOR_EACH(i, outer * size * inner) {
        const i64 c = i % inner, q = i / inner;
        const i64 j = q % size, o = q / size;
        T acc = (T)0;
        for (i64 p = start[j]; p < start[j + 1]; ++p) acc += g[(o * count + src[p]) * inner + c];
        y[i] = acc;
    }
}

struct Pad {
    i64 in_shape[MAX_DIMS];
    i64 out_shape[MAX_DIMS];
    i64 out_stride[MAX_DIMS];
    i64 before[MAX_DIMS];
    int ndim;
};

// Each output entry from its source, or zero outside the input (replicate:
// the nearest edge entry).
extern "C" __global__ void pad(const T* x, T* y, i64 n, int replicate, Pad p) {
    FOR_EACH(i, n) {
        i64 rem = i, off = 0, stride = 1;
        bool zero = false;
        for (int d = p.ndim - 1; d >= 0; --d) {
            const i64 c = rem % p.out_shape[d];
            rem /= p.out_shape[d];
            i64 j = c - p.before[d];
            if (j < 0 || j >= p.in_shape[d]) {
                if (replicate) j = j < 0 ? 0 : p.in_shape[d] - 1;
                else zero = true;
            }
            off += j * stride;
            stride *= p.in_shape[d];
        }
        y[i] = zero ? (T)0 : x[off];
    }
}

// The gradient of a replicate pad: each input entry sums the box of output
// entries copied from it (the edge entries take the whole border), in
// row-major order as the CPU adds them.
extern "C" __global__ void pad_replicate_backward(const T* g, T* dx, i64 n, Pad p) {
    FOR_EACH(i, n) {
        i64 lo[MAX_DIMS], hi[MAX_DIMS], c[MAX_DIMS];
        i64 rem = i;
        for (int d = p.ndim - 1; d >= 0; --d) {
            const i64 j = rem % p.in_shape[d];
            rem /= p.in_shape[d];
            lo[d] = j == 0 ? 0 : j + p.before[d];
            hi[d] = j == p.in_shape[d] - 1 ? p.out_shape[d] - 1 : j + p.before[d];
            c[d] = lo[d];
        }
        T acc = (T)0;
        for (;;) {
            i64 off = 0;
            for (int d = 0; d < p.ndim; ++d) off += c[d] * p.out_stride[d];
            acc += g[off];
            int d = p.ndim - 1;
            while (d >= 0 && c[d] == hi[d]) {
                c[d] = lo[d];
                --d;
            }
            if (d < 0) break;
            ++c[d];
        }
        dx[i] = acc;
    }
}
