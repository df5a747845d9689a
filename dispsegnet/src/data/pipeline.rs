//! Training data pipeline: random crops and background loading.
//!
//! A [`Loader`] runs `workers` background threads; worker `w` reads (or
//! generates) the samples at positions `w, w + workers, ...` of the sequence
//! and sends them down its own bounded channel (`prefetch` deep). The consumer
//! takes them round-robin, so the order, the crops and therefore training are
//! the same for a seed whatever the timing, while reading, decoding and
//! generating overlap with training. The work runs in the loader's own rayon
//! pool of `workers` threads, so the renderer's parallel rows never queue in
//! the global pool in front of the training step's kernels.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

use tensor::Rng;

use super::{DataError, Dataset, StereoSample};

/// How a [`Loader`] draws samples.
#[derive(Debug, Clone)]
pub struct LoaderConfig {
    /// Crop size (height, width); `None` yields whole images.
    pub crop: Option<(usize, usize)>,
    /// Seed of the order and the crops.
    pub seed: u64,
    /// Shuffle the order each epoch (otherwise 0, 1, 2, ...).
    pub shuffle: bool,
    /// Samples prepared ahead per worker.
    pub prefetch: usize,
    /// Background threads.
    pub workers: usize,
    /// Stop after this many passes; `None` runs forever.
    pub epochs: Option<usize>,
    /// Position in the sample sequence to start at: sample k (its index and
    /// its crop) depends only on the seed and k, so a resumed run that starts
    /// at k sees what the uninterrupted run saw.
    pub start: usize,
}

impl Default for LoaderConfig {
    fn default() -> Self {
        LoaderConfig {
            crop: Some((256, 512)),
            seed: 0,
            shuffle: true,
            prefetch: 4,
            workers: 2,
            epochs: None,
            start: 0,
        }
    }
}

/// Cuts an `h × w` window at (`y0`, `x0`) out of a sample. Where the window
/// runs past the image, images are padded by replicating the border,
/// disparity with 0 (no ground truth) and labels with 255 (ignore).
pub fn crop_at(s: &StereoSample, y0: usize, x0: usize, h: usize, w: usize) -> StereoSample {
    let (sh, sw) = (s.height, s.width);
    let n_in = sh * sw;
    let n_out = h * w;
    let img = |src: &[f32]| {
        let mut out = vec![0.0f32; 3 * n_out];
        if n_in == 0 {
            return out;
        }
        for c in 0..3 {
            for y in 0..h {
                let ys = (y0 + y).min(sh - 1);
                for x in 0..w {
                    let xs = (x0 + x).min(sw - 1);
                    out[c * n_out + y * w + x] = src[c * n_in + ys * sw + xs];
                }
            }
        }
        out
    };
    #[allow(clippy::too_many_arguments)]
    fn map<T: Copy>(
        src: &[T],
        sh: usize,
        sw: usize,
        y0: usize,
        x0: usize,
        h: usize,
        w: usize,
        fill: T,
    ) -> Vec<T> {
        let mut out = vec![fill; h * w];
        for y in 0..h {
            let ys = y0 + y;
            if ys >= sh {
                break;
            }
            for x in 0..w {
                let xs = x0 + x;
                if xs >= sw {
                    break;
                }
                out[y * w + x] = src[ys * sw + xs];
            }
        }
        out
    }
    StereoSample {
        height: h,
        width: w,
        left: img(&s.left),
        right: img(&s.right),
        disp_occ: s
            .disp_occ
            .as_ref()
            .map(|d| map(d, sh, sw, y0, x0, h, w, 0.0)),
        disp_noc: s
            .disp_noc
            .as_ref()
            .map(|d| map(d, sh, sw, y0, x0, h, w, 0.0)),
        labels: s.labels.as_ref().map(|l| map(l, sh, sw, y0, x0, h, w, 255)),
        name: s.name.clone(),
    }
}

/// A random `h × w` crop (uniform over positions; padded when the image is
/// smaller than the crop).
pub fn crop_sample(s: &StereoSample, h: usize, w: usize, rng: &mut Rng) -> StereoSample {
    let y0 = rng.below(s.height.saturating_sub(h) + 1);
    let x0 = rng.below(s.width.saturating_sub(w) + 1);
    crop_at(s, y0, x0, h, w)
}

/// The sample index at sequence position `k`.
fn index_at(
    k: usize,
    n: usize,
    seed: u64,
    shuffle: bool,
    cache: &mut Option<(usize, Vec<usize>)>,
) -> usize {
    let epoch = k / n;
    let j = k % n;
    if !shuffle {
        return j;
    }
    let fresh = !matches!(cache, Some((e, _)) if *e == epoch);
    if fresh {
        let mut perm: Vec<usize> = (0..n).collect();
        Rng::derive(seed, 0x5_u64 << 40 | epoch as u64).shuffle(&mut perm);
        *cache = Some((epoch, perm));
    }
    match cache {
        Some((_, perm)) => perm[j],
        None => j,
    }
}

type Item = Result<StereoSample, DataError>;

/// Background loader; an iterator of (cropped) samples.
pub struct Loader {
    receivers: Vec<Receiver<Item>>,
    handles: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    next: usize,
    len: Option<usize>,
}

impl Loader {
    /// Starts the workers over all samples of `ds`. Fails only when the
    /// threads cannot be started.
    pub fn new(ds: Arc<dyn Dataset>, cfg: LoaderConfig) -> Result<Loader, DataError> {
        let n = ds.len();
        let workers = cfg.workers.max(1);
        let total = if n == 0 {
            Some(0)
        } else {
            cfg.epochs.map(|e| e * n)
        };
        let no_threads =
            |e: String| DataError::Invalid(format!("cannot start the loader threads: {e}"));
        let pool = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(workers)
                .thread_name(|i| format!("loader-pool-{i}"))
                .build()
                .map_err(|e| no_threads(e.to_string()))?,
        );
        let stop = Arc::new(AtomicBool::new(false));
        let mut loader = Loader {
            receivers: Vec::with_capacity(workers),
            handles: Vec::with_capacity(workers),
            stop: Arc::clone(&stop),
            next: 0,
            len: total.map(|t| t.saturating_sub(cfg.start)),
        };
        for w in 0..workers {
            let (tx, rx) = sync_channel::<Item>(cfg.prefetch.max(1));
            loader.receivers.push(rx);
            let (ds, stop, pool, cfg) = (
                Arc::clone(&ds),
                Arc::clone(&stop),
                Arc::clone(&pool),
                cfg.clone(),
            );
            let work = move || {
                let mut cache = None;
                let mut k = cfg.start + w;
                while total.is_none_or(|t| k < t) && !stop.load(Ordering::Relaxed) {
                    let i = index_at(k, n, cfg.seed, cfg.shuffle, &mut cache);
                    let item = pool.install(|| {
                        ds.get(i).map(|s| match cfg.crop {
                            Some((h, cw)) => {
                                let mut rng = Rng::derive(cfg.seed, 0xc0 << 40 | k as u64);
                                crop_sample(&s, h, cw, &mut rng)
                            }
                            None => s,
                        })
                    });
                    if tx.send(item).is_err() {
                        break;
                    }
                    k += workers;
                }
            };
            // On failure `loader` is dropped here, which stops the workers
            // already started.
            let handle = std::thread::Builder::new()
                .name(format!("loader-{w}"))
                .spawn(work)
                .map_err(|e| no_threads(e.to_string()))?;
            loader.handles.push(handle);
        }
        Ok(loader)
    }

    /// Number of samples this loader yields in all, from `start` on
    /// (`None`: endless).
    pub fn total(&self) -> Option<usize> {
        self.len
    }
}

impl Iterator for Loader {
    type Item = Item;
    fn next(&mut self) -> Option<Item> {
        if self.len.is_some_and(|t| self.next >= t) || self.receivers.is_empty() {
            return None;
        }
        let r = &self.receivers[self.next % self.receivers.len()];
        let item = r.recv().ok()?;
        self.next += 1;
        Some(item)
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Dropping the receivers makes any blocked send fail, so workers end.
        self.receivers.clear();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}
