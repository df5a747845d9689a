//! Convolutions through cuDNN (its legacy convolution API).
//!
//! One handle per device, created on first use and bound to the device's
//! stream; its use is serialised by a lock, as cuDNN requires. Each problem
//! (shapes, parameters, element type, TF32 switch) keeps its descriptors
//! and, per direction, the algorithm that `cudnnFind*AlgorithmEx` measured
//! fastest on its first call (like PyTorch's `cudnn.benchmark = True`),
//! with at most `WORKSPACE_LIMIT` bytes of workspace, taken from the
//! stream-ordered pool at each call. The fastest may sum with atomics, so
//! that f32 results vary in their last bits from run to run; under
//! `set_conv_deterministic(true)` only deterministic algorithms are taken
//! (on an H100 the fastest of those was up to 30 times slower for some
//! gradients: 17.9 ms against 0.56 ms for the input gradient of a 3×3×3
//! stride-2 convolution 32 → 64 channels at 48×64×128).
//!
//! f32 is strict by default: the descriptor's math type is
//! `CUDNN_FMA_MATH`, which keeps cuDNN off TF32 tensor cores (its default
//! math allows TF32 on Ampere and later), and only algorithms reporting FMA
//! math are taken. With `set_allow_tf32(true)` the search runs under
//! `CUDNN_TENSOR_OP_MATH` and takes the fastest algorithm, a tensor-op one
//! where it is within 10% of the fastest (a near tie, as PyTorch's TF32
//! switch permits tensor cores rather than requiring them). Two costs
//! measured on an H100 set that rule. Left to the fastest of all, small
//! forward convolutions went to FMA kernels by a hair, so that
//! `--precision tf32` seemed not to reach them (64 → 64 channels 3×3 at
//! 32×32: implicit GEMM, default math, 0.051 ms against the tensor-op
//! algorithm 1's 0.054 ms). Always taking a tensor-op algorithm made the
//! paper preset's 3-D forward convolutions at 384×1280 slower than in FP32
//! (28 of them: 53.0 ms against 40.2 ms) and a 2-D input gradient twice as
//! slow (0.068 ms against 0.036 ms).
//!
//! `set_cudnn_log(true)` prints each search's outcome (algorithm, math,
//! workspace, time) on stderr.

use std::collections::HashMap;
use std::ffi::{c_int, c_void};
use std::sync::{Arc, Mutex, OnceLock};

use cudarc::cudnn::{result, sys};

use crate::cuda::cudnn::check;
use crate::cuda::{settings, CudaDevice, CudaStorage};
use crate::descriptors::Geometry;
use crate::dtype::DType;

/// Most workspace one algorithm may use, and what the search offers it.
const WORKSPACE_LIMIT: usize = 256 << 20;

/// The three directions of a convolution, each with its own algorithm. The
/// buffers are always (x, w, y): forward reads x and w and writes y, `Data`
/// reads y's gradient and w and writes x's, `Filter` reads x and y's
/// gradient and writes w's.
#[derive(Copy, Clone, Debug)]
pub(super) enum Op {
    Forward = 0,
    Data = 1,
    Filter = 2,
}

impl Op {
    /// cuDNN's number of algorithms for this direction.
    fn algorithms(self) -> u32 {
        match self {
            Op::Forward => sys::cudnnConvolutionFwdAlgo_t::CUDNN_CONVOLUTION_FWD_ALGO_COUNT as u32,
            Op::Data => {
                sys::cudnnConvolutionBwdDataAlgo_t::CUDNN_CONVOLUTION_BWD_DATA_ALGO_COUNT as u32
            }
            Op::Filter => {
                sys::cudnnConvolutionBwdFilterAlgo_t::CUDNN_CONVOLUTION_BWD_FILTER_ALGO_COUNT as u32
            }
        }
    }
}

/// cuDNN's algorithm performance record (the three directions share this
/// layout) with its enums read as plain integers, so a value this binding
/// does not know cannot be misread.
#[repr(C)]
#[derive(Copy, Clone, Default, Debug)]
struct Perf {
    algo: u32,
    status: u32,
    time: f32,
    memory: usize,
    determinism: u32,
    math: u32,
    reserved: [c_int; 3],
}

const _: () = {
    use std::mem::size_of;
    assert!(size_of::<Perf>() == size_of::<sys::cudnnConvolutionFwdAlgoPerf_t>());
    assert!(size_of::<Perf>() == size_of::<sys::cudnnConvolutionBwdDataAlgoPerf_t>());
    assert!(size_of::<Perf>() == size_of::<sys::cudnnConvolutionBwdFilterAlgoPerf_t>());
};

const FMA_MATH: u32 = sys::cudnnMathType_t::CUDNN_FMA_MATH as u32;
const TENSOR_OP_MATH: u32 = sys::cudnnMathType_t::CUDNN_TENSOR_OP_MATH as u32;
/// How much slower than the fastest algorithm a tensor-op one may be and
/// still be taken under TF32.
const TENSOR_OP_MARGIN: f32 = 1.1;
/// Tensor cores with f32 data converted to f16: never taken.
const CONVERSION_MATH: u32 = sys::cudnnMathType_t::CUDNN_TENSOR_OP_MATH_ALLOW_CONVERSION as u32;
const DETERMINISTIC: u32 = sys::cudnnDeterminism_t::CUDNN_DETERMINISTIC as u32;

/// The algorithm taken for one direction of one problem.
#[derive(Copy, Clone, Debug)]
struct Choice {
    algo: u32,
    math: sys::cudnnMathType_t,
    workspace: usize,
}

/// What identifies a problem.
#[derive(Clone, PartialEq, Eq, Hash)]
struct Key {
    dtype: DType,
    tf32: bool,
    deterministic: bool,
    spatial: usize,
    sizes: [usize; 3],
    axes: [[usize; 3]; 5],
}

impl Key {
    fn new(g: &Geometry, spatial: usize, dtype: DType, tf32: bool, deterministic: bool) -> Key {
        Key {
            dtype,
            tf32,
            deterministic,
            spatial,
            sizes: [g.batch, g.c_in, g.c_out],
            axes: [g.input, g.kernel, g.stride, g.padding, g.dilation],
        }
    }
}

struct TensorDesc(sys::cudnnTensorDescriptor_t);
struct FilterDesc(sys::cudnnFilterDescriptor_t);
struct ConvDesc(sys::cudnnConvolutionDescriptor_t);

impl Drop for TensorDesc {
    fn drop(&mut self) {
        // SAFETY: created by cudnnCreateTensorDescriptor, destroyed once.
        let _ = unsafe { result::destroy_tensor_descriptor(self.0) };
    }
}

impl Drop for FilterDesc {
    fn drop(&mut self) {
        // SAFETY: created by cudnnCreateFilterDescriptor, destroyed once.
        let _ = unsafe { result::destroy_filter_descriptor(self.0) };
    }
}

impl Drop for ConvDesc {
    fn drop(&mut self) {
        // SAFETY: created by cudnnCreateConvolutionDescriptor, destroyed once.
        let _ = unsafe { result::destroy_convolution_descriptor(self.0) };
    }
}

/// `v` as cuDNN's 32-bit integers.
fn ints(v: &[usize]) -> Result<Vec<c_int>, String> {
    v.iter()
        .map(|&x| c_int::try_from(x).map_err(|_| format!("size {x} exceeds 32 bits")))
        .collect()
}

/// A packed N×C×spatial tensor descriptor.
fn tensor_desc(dims: &[usize], dt: sys::cudnnDataType_t) -> Result<TensorDesc, String> {
    if dims.iter().product::<usize>() >= 1 << 31 {
        return Err(format!("tensor {dims:?} has 2^31 elements or more"));
    }
    let mut strides = vec![1; dims.len()];
    for i in (0..dims.len() - 1).rev() {
        strides[i] = strides[i + 1] * dims[i + 1];
    }
    let (d, s) = (ints(dims)?, ints(&strides)?);
    let desc = TensorDesc(result::create_tensor_descriptor().map_err(|e| e.to_string())?);
    // SAFETY: the descriptor is live; the arrays hold `d.len()` values.
    unsafe {
        result::set_tensornd_descriptor(desc.0, dt, d.len() as c_int, d.as_ptr(), s.as_ptr())
            .map_err(|e| e.to_string())?
    };
    Ok(desc)
}

/// The descriptors of one problem and the algorithms found for it.
struct Problem {
    x: TensorDesc,
    w: FilterDesc,
    y: TensorDesc,
    conv: ConvDesc,
    /// The shapes and parameters, for the search log.
    label: String,
    /// Per direction: not searched yet (`None`), or the search's answer
    /// (`Some(None)`: the im2col path serves it, because no algorithm is
    /// usable or because it was timed faster).
    choices: [Option<Option<Choice>>; 3],
}

impl Problem {
    fn new(g: &Geometry, spatial: usize, dtype: DType) -> Result<Problem, String> {
        let dt = match dtype {
            DType::F32 => sys::cudnnDataType_t::CUDNN_DATA_FLOAT,
            DType::F64 => sys::cudnnDataType_t::CUDNN_DATA_DOUBLE,
        };
        let axes = |v: &[usize; 3]| v[3 - spatial..].to_vec();
        let shape = |a: usize, b: usize, sp: &[usize; 3]| {
            let mut s = vec![a, b];
            s.extend(axes(sp));
            s
        };
        let x = tensor_desc(&shape(g.batch, g.c_in, &g.input), dt)?;
        let y = tensor_desc(&shape(g.batch, g.c_out, &g.output), dt)?;
        let wdims = ints(&shape(g.c_out, g.c_in, &g.kernel))?;
        let w = FilterDesc(result::create_filter_descriptor().map_err(|e| e.to_string())?);
        // SAFETY: the descriptor is live; the array holds `wdims.len()` values.
        unsafe {
            result::set_filternd_descriptor(
                w.0,
                dt,
                sys::cudnnTensorFormat_t::CUDNN_TENSOR_NCHW,
                wdims.len() as c_int,
                wdims.as_ptr(),
            )
            .map_err(|e| e.to_string())?
        };
        let (pad, stride, dil) = (
            ints(&axes(&g.padding))?,
            ints(&axes(&g.stride))?,
            ints(&axes(&g.dilation))?,
        );
        let conv = ConvDesc(result::create_convolution_descriptor().map_err(|e| e.to_string())?);
        // SAFETY: the descriptor is live; each array holds `spatial` values.
        unsafe {
            result::set_convolutionnd_descriptor(
                conv.0,
                spatial as c_int,
                pad.as_ptr(),
                stride.as_ptr(),
                dil.as_ptr(),
                sys::cudnnConvolutionMode_t::CUDNN_CROSS_CORRELATION,
                dt,
            )
            .map_err(|e| e.to_string())?
        };
        Ok(Problem {
            x,
            w,
            y,
            conv,
            label: format!(
                "x {:?} w {:?} stride {stride:?} padding {pad:?} dilation {dil:?}",
                shape(g.batch, g.c_in, &g.input),
                wdims
            ),
            choices: [None; 3],
        })
    }

    fn set_math(&self, math: sys::cudnnMathType_t) -> Result<(), String> {
        // SAFETY: the descriptor is live.
        unsafe { result::set_convolution_math_type(self.conv.0, math) }.map_err(|e| e.to_string())
    }
}

/// A device's handle and problems.
struct State {
    handle: sys::cudnnHandle_t,
    problems: HashMap<Key, Problem>,
}

// SAFETY: the handle and descriptors are only used under the state's lock,
// with the device's context bound to the calling thread.
unsafe impl Send for State {}

impl State {
    fn new(dev: &CudaDevice) -> Result<State, String> {
        let handle = crate::cuda::cudnn::create_handle(dev)?;
        Ok(State {
            handle,
            problems: HashMap::new(),
        })
    }
}

type Shared = Arc<Mutex<State>>;

/// The device's cuDNN state, created on first use; `None` (said once on
/// stderr) where the library loads but cannot serve this device.
fn state(dev: &CudaDevice) -> Option<Shared> {
    static STATES: OnceLock<Mutex<HashMap<usize, Option<Shared>>>> = OnceLock::new();
    let mut map = STATES
        .get_or_init(Default::default)
        .lock()
        .expect("cuDNN table lock");
    map.entry(dev.ordinal())
        .or_insert_with(|| match State::new(dev) {
            Ok(s) => Some(Arc::new(Mutex::new(s))),
            Err(e) => {
                eprintln!(
                    "cuda:{}: cuDNN cannot be used ({e}); convolutions take the im2col path",
                    dev.ordinal()
                );
                None
            }
        })
        .clone()
}

/// Run direction `op` of the convolution `g` on the buffers (x, w, y) (see
/// `Op`), overwriting the one it writes. Returns false where cuDNN cannot
/// take the problem (sizes beyond its 32-bit limits, no algorithm, no usable
/// library) or where `im2col`, the same direction by the im2col path, was
/// timed faster on the first call: the caller then takes the im2col path,
/// which overwrites whatever the timing runs left in the output. So the
/// first call gives the same result as every later one.
pub(super) fn run(
    op: Op,
    g: &Geometry,
    spatial: usize,
    [x, w, y]: [&CudaStorage; 3],
    im2col: Option<&dyn Fn()>,
) -> bool {
    let dev = x.device();
    let Some(shared) = state(dev) else {
        return false;
    };
    // A panic while the lock was held (out of memory in a timing run, say)
    // left at most a direction unsearched; the next call searches again.
    let mut state = shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let handle = state.handle;
    let dtype = x.dtype();
    let tf32 = dtype == DType::F32 && settings::allow_tf32();
    let deterministic = settings::conv_deterministic();
    let key = Key::new(g, spatial, dtype, tf32, deterministic);
    let problem = match state.problems.entry(key) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => match Problem::new(g, spatial, dtype) {
            Ok(p) => e.insert(p),
            Err(_) => return false,
        },
    };
    dev.context().bind_to_thread().expect("bind context");
    let choice = match problem.choices[op as usize] {
        Some(c) => c,
        None => {
            let c = search(
                handle,
                problem,
                op,
                dev,
                (dtype, tf32, deterministic),
                [x, w, y],
            )
            .filter(|best| {
                !im2col.is_some_and(|f| {
                    im2col_is_faster(handle, problem, op, *best, dev, (dtype, tf32), [x, w, y], f)
                })
            });
            problem.choices[op as usize] = Some(c);
            c
        }
    };
    let Some(choice) = choice else {
        return false;
    };
    execute(handle, problem, op, choice, dev, dtype, [x, w, y]);
    true
}

/// Measure every algorithm of direction `op` on the real buffers and take
/// the fastest that fits (and is deterministic, if asked); `None` where
/// none runs.
fn search(
    handle: sys::cudnnHandle_t,
    p: &Problem,
    op: Op,
    dev: &Arc<CudaDevice>,
    (dtype, tf32, deterministic): (DType, bool, bool),
    [x, w, y]: [&CudaStorage; 3],
) -> Option<Choice> {
    let strict = dtype == DType::F32 && !tf32;
    let start_math = if strict {
        sys::cudnnMathType_t::CUDNN_FMA_MATH
    } else if tf32 {
        sys::cudnnMathType_t::CUDNN_TENSOR_OP_MATH
    } else {
        sys::cudnnMathType_t::CUDNN_DEFAULT_MATH
    };
    p.set_math(start_math).ok()?;
    let ws = CudaStorage::alloc(dev, DType::F32, WORKSPACE_LIMIT / 4);
    // The search times kernels with its own synchronisation: let the
    // queued work that fills the inputs (and the workspace's allocation)
    // finish first.
    dev.synchronize();
    let wsp = ws.device_ptr() as *mut c_void;
    let (xp, wp, yp) = (
        x.device_ptr() as *mut c_void,
        w.device_ptr() as *mut c_void,
        y.device_ptr() as *mut c_void,
    );
    let mut perf = [Perf::default(); 8];
    let mut found: c_int = 0;
    let want = op.algorithms() as c_int;
    // SAFETY: descriptors are live and describe the buffers; `perf` holds
    // at least `want` records of cuDNN's layout; the workspace holds
    // WORKSPACE_LIMIT bytes.
    let status = unsafe {
        match op {
            Op::Forward => sys::cudnnFindConvolutionForwardAlgorithmEx(
                handle,
                p.x.0,
                xp,
                p.w.0,
                wp,
                p.conv.0,
                p.y.0,
                yp,
                want,
                &mut found,
                perf.as_mut_ptr() as *mut sys::cudnnConvolutionFwdAlgoPerf_t,
                wsp,
                WORKSPACE_LIMIT,
            ),
            Op::Data => sys::cudnnFindConvolutionBackwardDataAlgorithmEx(
                handle,
                p.w.0,
                wp,
                p.y.0,
                yp,
                p.conv.0,
                p.x.0,
                xp,
                want,
                &mut found,
                perf.as_mut_ptr() as *mut sys::cudnnConvolutionBwdDataAlgoPerf_t,
                wsp,
                WORKSPACE_LIMIT,
            ),
            Op::Filter => sys::cudnnFindConvolutionBackwardFilterAlgorithmEx(
                handle,
                p.x.0,
                xp,
                p.y.0,
                yp,
                p.conv.0,
                p.w.0,
                wp,
                want,
                &mut found,
                perf.as_mut_ptr() as *mut sys::cudnnConvolutionBwdFilterAlgoPerf_t,
                wsp,
                WORKSPACE_LIMIT,
            ),
        }
    };
    drop(ws);
    if let Err(e) = check(status) {
        if settings::cudnn_log() {
            eprintln!(
                "cuDNN {op:?} {dtype} {}: search failed ({e}); im2col path",
                p.label
            );
        }
        return None;
    }
    let records = &perf[..found.clamp(0, want) as usize];
    if settings::cudnn_log() {
        let all: Vec<String> = records
            .iter()
            .map(|r| {
                format!(
                    "{}: status {} math {} {:.3} ms {} B",
                    r.algo, r.status, r.math, r.time, r.memory
                )
            })
            .collect();
        eprintln!(
            "cuDNN {op:?} {dtype} {}: measured [{}]",
            p.label,
            all.join("; ")
        );
    }
    let usable: Vec<&Perf> = records
        .iter()
        .filter(|r| {
            r.status == 0
                && r.algo < op.algorithms()
                && r.memory <= WORKSPACE_LIMIT
                && r.math <= FMA_MATH
                && r.math != CONVERSION_MATH
                && (!strict || r.math == FMA_MATH)
                && (!deterministic || r.determinism == DETERMINISTIC)
        })
        .collect();
    // The records come fastest first; under TF32 a tensor-core one within
    // `TENSOR_OP_MARGIN` of the fastest is taken before it.
    let best = match (tf32, usable.first()) {
        (true, Some(fastest)) => usable
            .iter()
            .find(|r| r.math == TENSOR_OP_MATH && r.time <= TENSOR_OP_MARGIN * fastest.time)
            .or(Some(fastest)),
        (_, fastest) => fastest,
    };
    let Some(best) = best else {
        if settings::cudnn_log() {
            eprintln!(
                "cuDNN {op:?} {dtype} {}: none of {found} algorithms usable; im2col path",
                p.label
            );
        }
        return None;
    };
    // SAFETY: the value is one of cudnnMathType_t's (checked above).
    let math = unsafe { std::mem::transmute::<u32, sys::cudnnMathType_t>(best.math) };
    if settings::cudnn_log() {
        eprintln!(
            "cuDNN {op:?} {dtype}{} {}: algorithm {} ({math:?}, {}), {} B workspace, {:.3} ms; {} of {found} usable",
            if tf32 { " tf32" } else { "" },
            p.label,
            best.algo,
            if best.determinism == DETERMINISTIC { "deterministic" } else { "non-deterministic" },
            best.memory,
            best.time,
            usable.len(),
        );
    }
    Some(Choice {
        algo: best.algo,
        math,
        workspace: best.memory,
    })
}

/// Whether the im2col path (`im2col`, run on the problem's own buffers)
/// beats cuDNN's `best` by at least 10% (so that near-ties keep one answer
/// from process to process). Both are timed the same way, on the host
/// around a run, launches included: the better of two runs after one that
/// warms cuBLAS, the pool and the workspace.
#[allow(clippy::too_many_arguments)]
fn im2col_is_faster(
    handle: sys::cudnnHandle_t,
    p: &Problem,
    op: Op,
    best: Choice,
    dev: &Arc<CudaDevice>,
    (dtype, tf32): (DType, bool),
    buffers: [&CudaStorage; 3],
    im2col: &dyn Fn(),
) -> bool {
    let time_ms = |run: &dyn Fn()| {
        run();
        dev.synchronize();
        (0..2)
            .map(|_| {
                let t = std::time::Instant::now();
                run();
                dev.synchronize();
                t.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::INFINITY, f64::min)
    };
    let cudnn_ms = time_ms(&|| execute(handle, p, op, best, dev, dtype, buffers));
    let im2col_ms = time_ms(im2col);
    let faster = im2col_ms < 0.9 * cudnn_ms;
    if settings::cudnn_log() {
        let tf32 = if tf32 { " tf32" } else { "" };
        eprintln!(
            "cuDNN {op:?} {dtype}{tf32} {}: im2col path {im2col_ms:.3} ms against algorithm {}'s {cudnn_ms:.3} ms: {}",
            p.label,
            best.algo,
            if faster { "im2col taken" } else { "cuDNN kept" }
        );
    }
    faster
}

/// Queue direction `op` with the chosen algorithm. cuDNN accepted the
/// problem and measured the algorithm, so a failure here is a bug: it
/// panics.
fn execute(
    handle: sys::cudnnHandle_t,
    p: &Problem,
    op: Op,
    c: Choice,
    dev: &Arc<CudaDevice>,
    dtype: DType,
    [x, w, y]: [&CudaStorage; 3],
) {
    let fail =
        |e: String| -> ! { panic!("cuda:{}: cuDNN convolution ({op:?}): {e}", dev.ordinal()) };
    p.set_math(c.math).unwrap_or_else(|e| fail(e));
    let ws =
        (c.workspace > 0).then(|| CudaStorage::alloc(dev, DType::F32, c.workspace.div_ceil(4)));
    let wsp = ws
        .as_ref()
        .map_or(std::ptr::null_mut(), |s| s.device_ptr() as *mut c_void);
    // Scaling factors are in the element type (double for double data).
    let (one32, zero32, one64, zero64) = (1f32, 0f32, 1f64, 0f64);
    let (alpha, beta): (*const c_void, *const c_void) = match dtype {
        DType::F32 => (
            &one32 as *const f32 as *const c_void,
            &zero32 as *const f32 as *const c_void,
        ),
        DType::F64 => (
            &one64 as *const f64 as *const c_void,
            &zero64 as *const f64 as *const c_void,
        ),
    };
    let (xp, wp, yp) = (
        x.device_ptr() as *mut c_void,
        w.device_ptr() as *mut c_void,
        y.device_ptr() as *mut c_void,
    );
    // SAFETY: descriptors are live and describe the buffers; the algorithm
    // number was checked against its enum's range by `search`; the
    // workspace holds `c.workspace` bytes and is freed in stream order
    // after the queued call.
    unsafe {
        match op {
            Op::Forward => result::convolution_forward(
                handle,
                alpha,
                p.x.0,
                xp,
                p.w.0,
                wp,
                p.conv.0,
                std::mem::transmute::<u32, sys::cudnnConvolutionFwdAlgo_t>(c.algo),
                wsp,
                c.workspace,
                beta,
                p.y.0,
                yp,
            ),
            Op::Data => result::convolution_backward_data(
                handle,
                alpha,
                p.w.0,
                wp,
                p.y.0,
                yp,
                p.conv.0,
                std::mem::transmute::<u32, sys::cudnnConvolutionBwdDataAlgo_t>(c.algo),
                wsp,
                c.workspace,
                beta,
                p.x.0,
                xp,
            ),
            Op::Filter => result::convolution_backward_filter(
                handle,
                alpha,
                p.x.0,
                xp,
                p.y.0,
                yp,
                p.conv.0,
                std::mem::transmute::<u32, sys::cudnnConvolutionBwdFilterAlgo_t>(c.algo),
                wsp,
                c.workspace,
                beta,
                p.w.0,
                wp,
            ),
        }
    }
    .unwrap_or_else(|e| fail(e.to_string()));
}
