// Element-wise kernels. `T` is float or double (see launch.rs).

#define MAX_DIMS 8

// Element strides of the inputs of a broadcast, per output dimension
// (0 where an input is broadcast along it).
struct Broadcast {
    i64 shape[MAX_DIMS];
    i64 stride[3][MAX_DIMS];
    int ndim;
};

__device__ __forceinline__ i64 offset_of(const Broadcast& b, int input, i64 i) {
    i64 off = 0;
    for (int d = b.ndim - 1; d >= 0; --d) {
        i64 size = b.shape[d];
        off += (i % size) * b.stride[input][d];
        i /= size;
    }
    return off;
}

// Op codes match UnaryOp's order in elementwise.rs.
__device__ __forceinline__ T unary_op(int op, T x, T a, T b) {
    switch (op) {
    case 0: return -x;
    case 1: return exp(x);
    case 2: return log(x);
    case 3: return fabs(x);
    case 4: return sqrt(x);
    case 5: return (T)1 / x;
    case 6: return x * x;
    case 7: return x > (T)0 ? (T)1 : (x < (T)0 ? (T)-1 : (T)0);
    case 8: return pow(x, a);
    case 9: return fmin(fmax(x, a), b);
    case 10: return x * a + b;
    case 11: return x > (T)0 ? x : x * a;
    case 12: return x > (T)0 ? (T)1 : a;
    case 13: return (x >= a && x <= b) ? (T)1 : (T)0;
    }
    return x;
}

extern "C" __global__ void unary(const T* x, T* y, i64 n, int op, T a, T b) {
    FOR_EACH(i, n) y[i] = unary_op(op, x[i], a, b);
}

extern "C" __global__ void mul_unary(const T* g, const T* x, T* y, i64 n, int op, T a, T b) {
    FOR_EACH(i, n) y[i] = g[i] * unary_op(op, x[i], a, b);
}

// Op codes match BinaryOp's order in elementwise.rs. NaN propagates
// through maximum and minimum, as in PyTorch.
__device__ __forceinline__ T binary_op(int op, T x, T y) {
    switch (op) {
    case 0: return x + y;
    case 1: return x - y;
    case 2: return x * y;
    case 3: return x / y;
    case 4: return (x != x || x > y) ? x : y;
    case 5: return (x != x || x < y) ? x : y;
    case 6: return x == y ? (T)1 : (T)0;
    case 7: return x != y ? (T)1 : (T)0;
    case 8: return x < y ? (T)1 : (T)0;
    case 9: return x <= y ? (T)1 : (T)0;
    case 10: return x > y ? (T)1 : (T)0;
    case 11: return x >= y ? (T)1 : (T)0;
    }
    return x;
}

extern "C" __global__ void binary_same(const T* a, const T* b, T* y, i64 n, int op) {
    FOR_EACH(i, n) y[i] = binary_op(op, a[i], b[i]);
}

extern "C" __global__ void binary_broadcast(const T* a, const T* b, T* y, i64 n, int op, Broadcast bc) {
    FOR_EACH(i, n) y[i] = binary_op(op, a[offset_of(bc, 0, i)], b[offset_of(bc, 1, i)]);
}

extern "C" __global__ void where_cond(const T* c, const T* a, const T* b, T* y, i64 n, Broadcast bc) {
    FOR_EACH(i, n) y[i] = c[offset_of(bc, 0, i)] != (T)0 ? a[offset_of(bc, 1, i)] : b[offset_of(bc, 2, i)];
}

extern "C" __global__ void fill(T* y, i64 n, T v) {
    FOR_EACH(i, n) y[i] = v;
}

extern "C" __global__ void to_f32(const T* x, float* y, i64 n) {
    FOR_EACH(i, n) y[i] = (float)x[i];
}

extern "C" __global__ void to_f64(const T* x, double* y, i64 n) {
    FOR_EACH(i, n) y[i] = (double)x[i];
}
