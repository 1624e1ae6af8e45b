//! DIS optical flow: Dense Inverse Search (Kroeger, Timofte, Dai and Van Gool, "Fast Optical
//! Flow using Dense Inverse Search", ECCV 2016), faithful to OpenCV's `DISOpticalFlow`
//! (video/src/dis_flow.cpp) and its presets.
//!
//! Algorithm, per pyramid scale from the coarsest down to `finest_scale`:
//! 1. **Patch inverse search** (paper Sec. 2.1, Eq. 1-3): on a grid of `patch_size` patches
//!    every `patch_stride` pixels, an inverse-compositional Gauss-Newton search of the patch of
//!    the first frame in the second, with the Hessian of the first frame's patch precomputed
//!    (sums of Sobel products), optionally on mean-normalised intensities. Each patch starts from
//!    the coarser scale's dense flow at its centre; with spatial propagation the patch grid is
//!    swept forward then backward in 8 fixed horizontal stripes (OpenCV's count, so the result
//!    does not depend on threads), trying the neighbour's vector when its SSD is lower, and
//!    half of `grad_descent_iterations` per sweep. A step that wanders farther than
//!    `patch_size` from its start is discarded. The second frame is read with a 16-pixel
//!    replicated border, positions clamped as OpenCV.
//! 2. **Densification** (Sec. 2.2, Eq. 4): each pixel's flow is the average of the vectors of
//!    the patches covering it, weighted by `1 / max(1, |I1(x + u) - I0(x)|)`.
//! 3. **Variational refinement** (Sec. 2.3): `variational_refinement_iterations` fixed-point
//!    iterations of a Brox-style energy with a normalised colour-constancy term (`delta`), a
//!    normalised gradient-constancy term (`gamma`) and a robust smoothness term (`alpha`), each
//!    solved by 5 red-black SOR sweeps with relaxation 1.6 (OpenCV's `VariationalRefinement`).
//!    As OpenCV: derivatives are `[-1, 0, 1]` differences (`Sobel`, `ksize = 1`, no 1/2), every
//!    weight enters halved (`alpha / 2`, ...), and DIS hands the refinement its own robust
//!    epsilon, 0.01 since OpenCV 4.10 (`VariationalRefinement`'s own default is 0.001). With these
//!    three the refinement matches cv2 5.1's `VariationalRefinement::calcUV` to ~1e-6 px and the
//!    whole method its `DISOpticalFlow` on the test fixtures to the EPE's fourth digit.
//!
//! The dense flow is bilinearly upsampled (OpenCV `INTER_LINEAR`) and doubled for the next
//! scale, and finally resized to the frame and multiplied by `2^finest_scale`.
//!
//! The pyramid: the frame reduced by `2^finest_scale` with an area mean, then halved with an
//! area mean per level (OpenCV `INTER_AREA`); the number of levels is OpenCV's
//! `min(round(log2(max(w, h) / (4 patch_size))), floor(log2(min(w, h) / patch_size)))`.
//!
//! Deviations from OpenCV, all small: (a) a level whose size is odd drops its last row or
//! column when halved (OpenCV's `INTER_AREA` then uses fractional weights; even sizes are
//! reproduced exactly, rounding included); (b) patch sums of the
//! structure tensor are exact integer sums (OpenCV: running float sums); (c) the refinement's
//! derivatives and smoothness weights follow OpenCV's equations but its SIMD loop order is not
//! reproduced, so results differ in the last float bits; (d) an image too small for
//! `finest_scale` is an error (OpenCV silently picks other parameters). The inverse search sums
//! its 8x8 patches in OpenCV's SIMD lane order. On the test fixtures (forest, city, wall at
//! 256x192) every preset's EPE equals cv2 5.1's to four digits; the flows differ from cv2's by
//! less than 1e-4 px on average.
//!
//! Speed: the inverse search reads f32 copies of the frames and Sobel planes (exact
//! conversions, no per-pixel casts in the hot loop); the refinement computes its derivatives
//! in one row-local pass straight into OpenCV's red-black layout (all thirteen derivative and
//! product planes of a colour interleaved by row, one memory stream instead of thirteen), with
//! the base flow, and runs its weights, linear system
//! and SOR sweeps there on contiguous rows (row kernels dispatched through `pulp`; the weights,
//! the system and the sweep in explicit SIMD vectors, a row's last partial vector recomputed
//! overlapping the previous one instead of a scalar tail; no fused multiply-adds, so every path
//! gives the same bits), one rayon task and one dispatch per block of rows, both colours in one
//! parallel pass where they are independent; the increment-independent gradient-constancy
//! products are computed once per scale (ten of the eighteen divisions per pixel and
//! iteration). Patch structure-tensor sums are separable exact integer sums; densification
//! computes each patch's vertical sample weights once per row, and a block of rows is
//! densified once the search stripes it reads are done (`search_and_densify`: the workers
//! claim the stripes first, then the ready blocks), which fills the wait for the slowest
//! stripe (about 8% on 2 threads at 1280x720). The final upsampling writes
//! straight into the field, vectorised. Planes come from a process-wide pool (`Scratch`) so that
//! repeated calls do not pay page faults or zeroing for fresh memory. The whole computation
//! runs inside rayon's pool, with the other workers kept awake (`with_workers_awake`): called
//! from outside, each of its few hundred small parallel steps (rows of small pyramid levels,
//! SOR sweeps) would otherwise hand its work to a pool thread and wait for it (two context
//! switches, about as long as the work itself at these sizes). For a frame pair
//! (`compute`) the coarse levels' flow, whose small passes leave the second thread mostly
//! idle, runs alongside the finest level's frame data, which does not depend on it (this took
//! 1280x720 `fast` on 2 threads from 1.5x to 1.7x faster than on one; with the densification
//! overlapping the search and the workers kept awake, it is about 1.9x). Each optimised step
//! keeps a test against a plain reference version of itself.
//!
//! Conventions: flow from the first frame to the second, pixels, x right, y down. Every step
//! runs on rayon over stripes or rows with order-preserving writes, so output is the same for
//! any thread count. A stream ([`Dis::stream`]) keeps each frame's pyramid, gradients and patch
//! Hessians for the next pair; its output equals [`DenseFlow::compute`].

use datasets::{FlowField, GrayImage};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock, PoisonError};

use rayon::prelude::*;

use crate::error::MethodError;
use crate::features::corners::reflect101;
use crate::flow::registry::{MethodKind, MethodSpec, ParamSpec};
use crate::flow::{DenseFlow, DenseFlowStream, FlowMethod, compute_via_into};
use crate::imgproc::resize::linear_taps;
use crate::parallel::with_workers_awake;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "dis";

/// OpenCV's border of the second frame for the inverse search.
const BORDER: usize = 16;
/// Rows per rayon task for a `w x h` plane: about 4k pixels, in an even number of near-equal
/// tasks when there is more than one, so that two threads get about equal halves (160x90 in
/// tasks of 26 rows gave them 52 and 38 rows; 23 rows give 46 and 44; rounding can leave a
/// count odd for some sizes). Small enough that the two finest levels split (at 1280x720 and
/// `finest_scale` 2 they are 320x180 and 160x90, 94% of the per-level work), large enough that
/// the many small per-row loops of the coarsest levels run as one task each. (The whole
/// computation runs inside the pool, see [`with_workers_awake`], so a task costs a deque push,
/// not a thread hand-over.) Tasks only share out rows whose values do not depend on one
/// another, so the split never changes a result.
fn rows_per_task(w: usize, h: usize) -> usize {
    let rows = (1usize << 12).div_ceil(w.max(1));
    let tasks = h.div_ceil(rows);
    if tasks <= 1 {
        return rows;
    }
    h.div_ceil(tasks + tasks % 2)
}

/// f32 planes reused across calls: a frame pair allocates dozens of planes (about 5 MB at
/// 640x480, freed at the end of the call), and fresh memory costs a page fault
/// per 4 KiB (glibc, which returns the freed heap top to the OS) or a zeroing pass (allocators
/// that keep freed pages), about 2 ms a pair here, 15% of the method. A [`Scratch`] returns its
/// buffer to the process-wide pool when dropped; the pool keeps at most [`scratch::MAX_BUFFERS`]
/// buffers and [`scratch::MAX_BYTES`] bytes, dropping its smallest buffers first.
mod scratch {
    use std::collections::BTreeMap;
    use std::ops::{Deref, DerefMut};
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Mutex, PoisonError};

    /// Limits of the pool. A 1280x720 call on 2 threads has more than 128 planes and 32 MB
    /// live at once (the coarse levels run alongside the finest level's frame data); at those
    /// earlier limits, some 40 planes a call were dropped and allocated afresh.
    pub(super) const MAX_BUFFERS: usize = 1024;
    pub(super) const MAX_BYTES: usize = 128 << 20;

    /// The buffers kept, with their start offsets. One pool for all threads: with per-thread
    /// pools, a plane taken on one worker and dropped on the other (rayon moves the halves of
    /// a join freely) left one pool short and the other full, so that on 2 threads every call
    /// allocated 1-5 MB afresh (and a new process took some 25 calls to settle at all).
    static POOL: Kept = Mutex::new(Buffers::new());

    /// A pool.
    type Kept = Mutex<Buffers>;

    /// A pool's buffers with their start offsets, by usable length (after the offset).
    struct Buffers {
        by_len: BTreeMap<usize, Vec<(Vec<f32>, usize)>>,
        count: usize,
        bytes: usize,
    }

    impl Buffers {
        const fn new() -> Self {
            Self {
                by_len: BTreeMap::new(),
                count: 0,
                bytes: 0,
            }
        }

        /// The buffer of the smallest usable length in `range`, if any.
        fn take(&mut self, range: std::ops::RangeInclusive<usize>) -> Option<(Vec<f32>, usize)> {
            let (&usable, bufs) = self.by_len.range_mut(range).next()?;
            let buf = bufs.pop()?;
            if bufs.is_empty() {
                self.by_len.remove(&usable);
            }
            self.count -= 1;
            self.bytes -= buf.0.len() * 4;
            Some(buf)
        }

        /// Keeps `buf`; over a limit, the smallest buffers go first: the large ones are the
        /// expensive ones to get fresh, and a call frees its finest (largest) level's planes
        /// last, when a first-come pool would already be full.
        fn give(&mut self, buf: (Vec<f32>, usize)) {
            self.count += 1;
            self.bytes += buf.0.len() * 4;
            self.by_len.entry(buf.0.len() - buf.1).or_default().push(buf);
            while self.count > MAX_BUFFERS || self.bytes > MAX_BYTES {
                let smallest = self.by_len.keys().next().copied();
                let Some(dropped) = smallest.and_then(|usable| self.take(usable..=usable)) else {
                    break;
                };
                drop(dropped);
            }
        }
    }

    #[cfg(test)]
    thread_local! {
        /// A pool of the calling test's own (see [`with_private_pool`]).
        static PRIVATE: std::cell::Cell<Option<&'static Kept>> = const { std::cell::Cell::new(None) };
    }

    /// The pool that planes made on this thread come from and go back to.
    fn pool() -> &'static Kept {
        #[cfg(test)]
        if let Some(private) = PRIVATE.with(std::cell::Cell::get) {
            return private;
        }
        &POOL
    }

    /// Runs `f` with a fresh pool for the planes made on this thread, so that a test can
    /// check reuse without other tests' threads taking its buffers from the shared pool.
    #[cfg(test)]
    pub(super) fn with_private_pool<R>(f: impl FnOnce() -> R) -> R {
        let private: &'static Kept = Box::leak(Box::new(Mutex::new(Buffers::new())));
        PRIVATE.with(|p| p.set(Some(private)));
        let out = f();
        PRIVATE.with(|p| p.set(None));
        out
    }

    /// Start offsets of successive new buffers, in f32s: multiples of 64 bytes up to 4 KiB
    /// apart, so that the dozen planes a kernel streams through in lockstep do not all map to
    /// the same cache sets (allocators that align large blocks to pages would otherwise do that).
    const STAGGER_STEP: usize = 16;
    const STAGGER_STEPS: usize = 64;

    static NEXT_STAGGER: AtomicUsize = AtomicUsize::new(0);

    /// A pooled buffer seen as `len` f32s from `offset`. The vector itself is always
    /// initialised to its full length, so that a reused buffer never needs filling beyond what
    /// its user asks.
    pub(super) struct Scratch {
        buf: Vec<f32>,
        offset: usize,
        len: usize,
        /// Where the buffer goes back to.
        home: &'static Kept,
    }

    impl Default for Scratch {
        fn default() -> Self {
            Self::from_vec(Vec::new())
        }
    }

    impl Scratch {
        /// `len` zeros.
        pub(super) fn zeros(len: usize) -> Self {
            let mut out = Self::overwritten(len);
            out.fill(0.0);
            out
        }

        /// `len` values for a caller that overwrites every one of them: a reused buffer keeps
        /// its old values (any f32s), saving the zeroing pass.
        pub(super) fn overwritten(len: usize) -> Self {
            let home = pool();
            let (buf, offset) = take(home, len);
            Self {
                buf,
                offset,
                len,
                home,
            }
        }

        /// Adopts a vector (returned to the pool when dropped).
        pub(super) fn from_vec(buf: Vec<f32>) -> Self {
            let len = buf.len();
            Self {
                buf,
                offset: 0,
                len,
                home: pool(),
            }
        }
    }

    /// The smallest pooled buffer that holds `len` values after its offset (and at most about
    /// twice that), or a new one (zeroed by the allocator, often for free) with the next
    /// stagger.
    fn take(home: &Kept, len: usize) -> (Vec<f32>, usize) {
        let reused = home
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .take(len..=2 * len + 1024);
        reused.unwrap_or_else(|| {
            let k = NEXT_STAGGER.fetch_add(1, Ordering::Relaxed) % STAGGER_STEPS;
            // Successive offsets 0, 37, 10, ... (times 64 bytes): 37 is prime to 64.
            let offset = (k * 37) % STAGGER_STEPS * STAGGER_STEP;
            (vec![0.0; offset + len], offset)
        })
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let v = std::mem::take(&mut self.buf);
            if v.is_empty() || v.len() * 4 > MAX_BYTES {
                return;
            }
            let offset = self.offset;
            self.home
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .give((v, offset));
        }
    }

    impl Clone for Scratch {
        fn clone(&self) -> Self {
            let mut out = Self::overwritten(self.len);
            out.copy_from_slice(self);
            out
        }
    }

    impl std::fmt::Debug for Scratch {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_list().entries(self.iter()).finish()
        }
    }

    impl PartialEq for Scratch {
        fn eq(&self, other: &Self) -> bool {
            **self == **other
        }
    }

    impl Deref for Scratch {
        type Target = [f32];
        fn deref(&self) -> &[f32] {
            &self.buf[self.offset..self.offset + self.len]
        }
    }

    impl DerefMut for Scratch {
        fn deref_mut(&mut self) -> &mut [f32] {
            &mut self.buf[self.offset..self.offset + self.len]
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn the_pool_hands_out_the_smallest_fit_and_drops_the_smallest_when_full() {
            let mut pool = Buffers::new();
            for (len, offset) in [(100, 0), (300, 16), (150, 0), (90, 0)] {
                pool.give((vec![0.0; len], offset));
            }
            // Usable lengths 100, 284, 150, 90: for 95..=300 the smallest fit is 100.
            assert_eq!(pool.take(95..=300).map(|b| b.0.len()), Some(100));
            assert_eq!(pool.take(200..=300).map(|b| (b.0.len(), b.1)), Some((300, 16)));
            assert_eq!(pool.take(200..=300), None);
            assert_eq!((pool.count, pool.bytes), (2, (150 + 90) * 4));
            // Over the count limit, the smallest buffers go first.
            for len in 0..MAX_BUFFERS {
                pool.give((vec![0.0; 1000 + len], 0));
            }
            assert_eq!(pool.count, MAX_BUFFERS);
            assert_eq!(pool.take(0..=999), None, "the 90 and 150 buffers were dropped");
            assert_eq!(pool.take(1000..=1001).map(|b| b.0.len()), Some(1000));
            // One more over the limit drops the (now) smallest, 1001.
            pool.give((vec![0.0; 5000], 0));
            pool.give((vec![0.0; 5001], 0));
            assert_eq!(pool.count, MAX_BUFFERS);
            assert_eq!(pool.take(1001..=1002).map(|b| b.0.len()), Some(1002));
        }
    }
}

use scratch::Scratch;

/// `f(a, b)` element by element into a scratch plane, rows in parallel.
#[cfg(test)]
fn zip_map(a: &[f32], b: &[f32], w: usize, f: impl Fn(f32, f32) -> f32 + Sync) -> Scratch {
    let mut out = Scratch::overwritten(a.len());
    out.par_chunks_mut(w.max(1))
        .zip(a.par_chunks(w.max(1)).zip(b.par_chunks(w.max(1))))
        .with_min_len(rows_per_task(w, a.len() / w.max(1)))
        .for_each(|(o, (a, b))| {
            for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
                *o = f(a, b);
            }
        });
    out
}

/// OpenCV's fixed stripe count of the inverse search with spatial propagation.
const STRIPES: usize = 8;
const EPS: f32 = 0.001;
const INF: f32 = 1e10;

/// OpenCV's presets (`DISOpticalFlow::PRESET_*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DisPreset {
    UltraFast,
    Fast,
    Medium,
}

impl DisPreset {
    /// The parameter value naming it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::UltraFast => "ultrafast",
            Self::Fast => "fast",
            Self::Medium => "medium",
        }
    }
}

/// DIS parameters, named as OpenCV's setters (`setFinestScale`, ...).
#[derive(Clone, Debug, PartialEq)]
pub struct DisParams {
    pub preset: DisPreset,
    /// The finest scale processed (0 = full resolution).
    pub finest_scale: usize,
    pub patch_size: usize,
    pub patch_stride: usize,
    pub grad_descent_iterations: usize,
    pub variational_refinement_iterations: usize,
    /// Smoothness weight of the refinement (OpenCV default 20).
    pub alpha: f32,
    /// Colour-constancy weight (OpenCV default 5).
    pub delta: f32,
    /// Gradient-constancy weight (OpenCV default 10).
    pub gamma: f32,
    /// The refinement's robust-penalty epsilon, `Psi(s^2) = sqrt(s^2 + epsilon^2)` (OpenCV >= 4.10
    /// `DISOpticalFlow` default 0.01; a bare `VariationalRefinement` uses 0.001).
    pub epsilon: f32,
    /// Mean-normalised patch distance (OpenCV default true).
    pub use_mean_normalization: bool,
    /// Spatial propagation between neighbouring patches (OpenCV default true).
    pub use_spatial_propagation: bool,
}

impl DisParams {
    /// The values of OpenCV's `DISOpticalFlow::create(preset)`: patch size 8 always;
    /// ultrafast: finest scale 2, stride 4, 12 descent steps, no refinement; fast: 2, 4, 16, 5;
    /// medium: 1, 3, 25, 5. The refinement weights and flags are the constructor's defaults.
    #[must_use]
    pub fn preset(preset: DisPreset) -> Self {
        let (finest_scale, patch_stride, grad, var) = match preset {
            DisPreset::UltraFast => (2, 4, 12, 0),
            DisPreset::Fast => (2, 4, 16, 5),
            DisPreset::Medium => (1, 3, 25, 5),
        };
        Self {
            preset,
            finest_scale,
            patch_size: 8,
            patch_stride,
            grad_descent_iterations: grad,
            variational_refinement_iterations: var,
            alpha: 20.0,
            delta: 5.0,
            gamma: 10.0,
            epsilon: 0.01,
            use_mean_normalization: true,
            use_spatial_propagation: true,
        }
    }
}

impl Default for DisParams {
    /// OpenCV's `DISOpticalFlow::create()` default preset, `PRESET_FAST`.
    fn default() -> Self {
        Self::preset(DisPreset::Fast)
    }
}

/// The registry entry.
#[must_use]
pub fn spec() -> MethodSpec {
    let d = DisParams::default();
    MethodSpec {
        name: NAME,
        kind: MethodKind::Dense,
        summary: "DIS dense inverse search (Kroeger et al. 2016, as OpenCV DISOpticalFlow)",
        params: vec![
            ParamSpec::new(
                "preset",
                d.preset.name(),
                "ultrafast, fast or medium: sets the fields below",
            ),
            ParamSpec::new(
                "finest_scale",
                d.finest_scale,
                "finest pyramid scale processed (preset)",
            ),
            ParamSpec::new("patch_size", d.patch_size, "patch side, pixels (OpenCV 8)"),
            ParamSpec::new("patch_stride", d.patch_stride, "patch grid step, pixels (preset)"),
            ParamSpec::new(
                "grad_descent_iterations",
                d.grad_descent_iterations,
                "inverse-search steps (preset)",
            ),
            ParamSpec::new(
                "variational_refinement_iterations",
                d.variational_refinement_iterations,
                "refinement fixed-point iterations (preset)",
            ),
            ParamSpec::new("alpha", d.alpha, "refinement smoothness weight (OpenCV 20)"),
            ParamSpec::new("delta", d.delta, "refinement colour-constancy weight (OpenCV 5)"),
            ParamSpec::new(
                "gamma",
                d.gamma,
                "refinement gradient-constancy weight (OpenCV 10)",
            ),
            ParamSpec::new(
                "epsilon",
                d.epsilon,
                "refinement robust-penalty epsilon (OpenCV DIS 0.01)",
            ),
            ParamSpec::new(
                "use_mean_normalization",
                d.use_mean_normalization,
                "mean-normalised SSD (OpenCV true)",
            ),
            ParamSpec::new(
                "use_spatial_propagation",
                d.use_spatial_propagation,
                "spatial propagation (OpenCV true)",
            ),
        ],
        aliases: Vec::new(),
    }
}

/// Builds the method from named parameters.
pub fn build(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    Ok(FlowMethod::Dense(Box::new(Dis::from_params(params)?)))
}

/// DIS optical flow, a [`DenseFlow`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dis {
    pub params: DisParams,
}

impl Dis {
    /// With these parameters.
    #[must_use]
    pub fn new(params: DisParams) -> Self {
        Self { params }
    }

    /// Reads `preset` first, then each field with the preset's value as its default.
    pub fn from_params(map: &ParamMap) -> Result<Self, MethodError> {
        let mut r = ParamReader::new(NAME, map);
        let preset = match r.choice("preset", "fast", &["ultrafast", "fast", "medium"])? {
            "ultrafast" => DisPreset::UltraFast,
            "medium" => DisPreset::Medium,
            _ => DisPreset::Fast,
        };
        let d = DisParams::preset(preset);
        let patch_size = r.usize("patch_size", d.patch_size, 2..=BORDER)?;
        let p = DisParams {
            preset,
            finest_scale: r.usize("finest_scale", d.finest_scale, 0..=10)?,
            patch_size,
            patch_stride: r.usize("patch_stride", d.patch_stride.min(patch_size), 1..=patch_size)?,
            grad_descent_iterations: r.usize(
                "grad_descent_iterations",
                d.grad_descent_iterations,
                0..=10_000,
            )?,
            variational_refinement_iterations: r.usize(
                "variational_refinement_iterations",
                d.variational_refinement_iterations,
                0..=1000,
            )?,
            alpha: r.float("alpha", f64::from(d.alpha), 0.0..=1e6)? as f32,
            delta: r.float("delta", f64::from(d.delta), 0.0..=1e6)? as f32,
            gamma: r.float("gamma", f64::from(d.gamma), 0.0..=1e6)? as f32,
            epsilon: r.float("epsilon", f64::from(d.epsilon), 1e-6..=1e3)? as f32,
            use_mean_normalization: r.bool("use_mean_normalization", d.use_mean_normalization)?,
            use_spatial_propagation: r.bool("use_spatial_propagation", d.use_spatial_propagation)?,
        };
        r.finish()?;
        Ok(Self { params: p })
    }

    /// OpenCV's coarsest scale for a frame size.
    fn coarsest_scale(&self, w: usize, h: usize) -> i64 {
        let psz = self.params.patch_size;
        let a = ((w.max(h) as f64 / (4.0 * psz as f64)).ln() / 2f64.ln() + 0.5) as i64;
        let m = (w.min(h) / psz) as f64;
        let b = if m > 0.0 { (m.ln() / 2f64.ln()) as i64 } else { -1 };
        a.min(b)
    }

    /// Builds the per-frame data of `frame` (pyramid, gradients, patch Hessians).
    pub fn frame_data(&self, frame: &GrayImage) -> Result<DisFrame, MethodError> {
        let (w, h) = frame.dimensions();
        let levels = self.levels_of(&self.pyramid_images(frame)?);
        Ok(DisFrame {
            width: w,
            height: h,
            levels,
        })
    }

    /// The images of `frame`'s pyramid, finest first.
    fn pyramid_images(&self, frame: &GrayImage) -> Result<Vec<GrayImage>, MethodError> {
        let (w, h) = frame.dimensions();
        let p = &self.params;
        let coarsest = self.coarsest_scale(w, h);
        if w < p.patch_size || h < p.patch_size || coarsest < p.finest_scale as i64 {
            return Err(MethodError::ImageTooSmall {
                method: NAME.to_string(),
                width: w,
                height: h,
                reason: format!(
                    "patch_size = {} and finest_scale = {} need a coarsest scale >= finest_scale \
                     (here {coarsest})",
                    p.patch_size, p.finest_scale
                ),
            });
        }
        let coarsest = coarsest as usize;
        let mut images = Vec::with_capacity(coarsest - p.finest_scale + 1);
        images.push(area_reduce(frame, 1 << p.finest_scale));
        for _ in p.finest_scale..coarsest {
            let coarser = images.last().map(|finer| area_reduce(finer, 2));
            images.extend(coarser);
        }
        Ok(images)
    }

    /// The flow between two frames' data (same size).
    pub fn flow_between(&self, prev: &DisFrame, next: &DisFrame) -> Result<FlowField, MethodError> {
        if (prev.width, prev.height) != (next.width, next.height) {
            return Err(MethodError::SizeMismatch {
                method: NAME.to_string(),
                prev_width: prev.width,
                prev_height: prev.height,
                next_width: next.width,
                next_height: next.height,
            });
        }
        let (ux, uy) = self.flow_over_levels(&prev.levels, &next.levels, None, None);
        Ok(self.finest_to_field(
            &ux,
            &uy,
            (prev.levels[0].w, prev.levels[0].h),
            (prev.width, prev.height),
            FlowField::new(0, 0),
        ))
    }

    /// The flow from the coarsest of `prev`/`next`'s levels (the last) to the finest (the
    /// first), starting from `flow` (zero when `None`) at the coarsest, then resized to the
    /// next finer level's size `finer` if given (`flow` and `finer` let the coarse levels run
    /// apart from the finest, see [`DenseFlow::compute`]).
    fn flow_over_levels(
        &self,
        prev: &[DisLevel],
        next: &[DisLevel],
        flow: Option<(Scratch, Scratch)>,
        finer: Option<(usize, usize)>,
    ) -> (Scratch, Scratch) {
        let p = &self.params;
        let (mut ux, mut uy) = flow.unwrap_or_else(|| {
            let (w, h) = prev.last().map_or(finer.unwrap_or((0, 0)), |l| (l.w, l.h));
            (Scratch::zeros(w * h), Scratch::zeros(w * h))
        });
        for k in (0..prev.len()).rev() {
            let (l0, l1) = (&prev[k], &next[k]);
            (ux, uy) = search_and_densify(p, l0, l1, &ux, &uy);
            if p.variational_refinement_iterations > 0 {
                variational_refinement(p, l0, l1, &mut ux, &mut uy);
            }
            let to = if k > 0 {
                Some((prev[k - 1].w, prev[k - 1].h))
            } else {
                finer
            };
            if let Some((cw, ch)) = to {
                (ux, uy) = upscaled_level_flow(&ux, &uy, (l0.w, l0.h), (cw, ch));
            }
        }
        (ux, uy)
    }

    /// The per-level data of pyramid images.
    fn levels_of(&self, images: &[GrayImage]) -> Vec<DisLevel> {
        images.iter().map(|image| self.level_of(image)).collect()
    }

    fn level_of(&self, image: &GrayImage) -> DisLevel {
        DisLevel::new(image, self.params.patch_size, self.params.patch_stride)
    }

    /// The finest level's step from the coarse levels' `flow` (resized to it), as the field
    /// of a `frame`-sized frame pair, in `reused`'s buffers.
    fn finest_flow(
        &self,
        prev: &DisLevel,
        next: &DisLevel,
        flow: (Scratch, Scratch),
        frame: (usize, usize),
        reused: FlowField,
    ) -> FlowField {
        let (prev, next) = (std::slice::from_ref(prev), std::slice::from_ref(next));
        let (ux, uy) = self.flow_over_levels(prev, next, Some(flow), None);
        self.finest_to_field(&ux, &uy, (prev[0].w, prev[0].h), frame, reused)
    }

    /// The finest level's flow (`size`) as the frame's field, in `reused`'s buffers.
    fn finest_to_field(
        &self,
        ux: &[f32],
        uy: &[f32],
        size: (usize, usize),
        frame: (usize, usize),
        reused: FlowField,
    ) -> FlowField {
        let factor = (1u32 << self.params.finest_scale) as f32;
        upsample_to_field(ux, uy, size, factor, frame, reused)
    }

    /// A stream over consecutive frames reusing each frame's pyramid.
    #[must_use]
    pub fn dis_stream(&self) -> DisStream<'_> {
        DisStream {
            method: self,
            previous: None,
        }
    }
}

/// The finest level's flow `(u, v)` of size `src` resized to `dst` (OpenCV `INTER_LINEAR`, the
/// arithmetic of [`resize_linear`](crate::imgproc::resize::resize_linear)) and multiplied by
/// `factor`, written straight into a field with `FlowField::from_planes`'s validity rule (a
/// non-finite or `|c| >= 1e9` vector is invalid and zero), rows in parallel
/// ([`for_each_resized_row`]).
fn upsample_to_field(
    u: &[f32],
    v: &[f32],
    src: (usize, usize),
    factor: f32,
    dst: (usize, usize),
    reused: FlowField,
) -> FlowField {
    let ((sw, sh), (w, h)) = (src, dst);
    if w == 0 || h == 0 || sw == 0 || sh == 0 {
        return FlowField::new(w, h);
    }
    // Every vector and flag is written below, so the reused buffers' old values never show.
    let mut field = reused.reuse(w, h);
    let arch = pulp::Arch::new();
    let (fu, fv, valid) = field.planes_mut();
    let rows = fu
        .par_chunks_mut(w)
        .zip(fv.par_chunks_mut(w))
        .zip(valid.par_chunks_mut(w));
    for_each_resized_row(u, v, src, dst, rows, |((ru, rv), rk), rows, fy| {
        arch.dispatch(BlendRows {
            rows,
            fy,
            factor,
            ru,
            rv,
            rk,
        });
    });
    field
}

/// A coarser level's flow `(u, v)` of size `src` as the start of the next finer level's,
/// `dst`: resized as [`resize_linear`](crate::imgproc::resize::resize_linear) does, then
/// doubled (exact, so in one pass with it).
fn upscaled_level_flow(u: &[f32], v: &[f32], src: (usize, usize), dst: (usize, usize)) -> (Scratch, Scratch) {
    let (w, h) = dst;
    // Every value is written below; an empty source gives zeros, as `resize_linear` does.
    let (mut fu, mut fv) = (Scratch::overwritten(w * h), Scratch::overwritten(w * h));
    if w == 0 || h == 0 || src.0 == 0 || src.1 == 0 {
        fu.fill(0.0);
        fv.fill(0.0);
        return (fu, fv);
    }
    let rows = fu.par_chunks_mut(w).zip(fv.par_chunks_mut(w));
    for_each_resized_row(u, v, src, dst, rows, |(ru, rv), [u0, u1, v0, v1], fy| {
        let b0 = 1.0 - fy;
        let (u0, u1, v0, v1) = (&u0[..w], &u1[..w], &v0[..w], &v1[..w]);
        for x in 0..w {
            ru[x] = (b0 * u0[x] + fy * u1[x]) * 2.0;
            rv[x] = (b0 * v0[x] + fy * v1[x]) * 2.0;
        }
    });
    (fu, fv)
}

/// The bilinear resize of two planes `(u, v)` from `src` to `dst` (OpenCV `INTER_LINEAR`, the
/// arithmetic of [`resize_linear`](crate::imgproc::resize::resize_linear)), one destination
/// row at a time: `emit(row, [u0, u1, v0, v1], fy)` gets the `dst`-row item of `rows`, the
/// two horizontally interpolated source rows of each plane and the weight of the second (the
/// result is `(1 - fy) * u0 + fy * u1`). Rows run in parallel; each task keeps the two source
/// rows it blends and interpolates a source row only when it first needs it, so there are no
/// plane-sized temporaries (their page faults cost more than the arithmetic here). `src` and
/// `dst` are not empty.
fn for_each_resized_row<T: Send>(
    u: &[f32],
    v: &[f32],
    (sw, sh): (usize, usize),
    (w, h): (usize, usize),
    rows: impl IndexedParallelIterator<Item = T>,
    emit: impl Fn(T, [&[f32]; 4], f32) + Sync,
) {
    let (xt, yt) = (linear_taps(sw, w), linear_taps(sh, h));
    // One source row of both planes, interpolated horizontally as `resize_linear` does.
    let horizontal = |y: usize, out_u: &mut [f32], out_v: &mut [f32]| {
        let (ru, rv) = (&u[y * sw..(y + 1) * sw], &v[y * sw..(y + 1) * sw]);
        for ((ou, ov), &(s, f)) in out_u.iter_mut().zip(out_v.iter_mut()).zip(&xt) {
            let s1 = (s + 1).min(sw - 1);
            *ou = ru[s] * (1.0 - f) + ru[s1] * f;
            *ov = rv[s] * (1.0 - f) + rv[s1] * f;
        }
    };
    rows.enumerate().with_min_len(rows_per_task(w, h)).for_each_init(
        || {
            [
                (usize::MAX, vec![0f32; w], vec![0f32; w]),
                (usize::MAX, vec![0f32; w], vec![0f32; w]),
            ]
        },
        |slots, (dy, row)| {
            let (sy, fy) = yt[dy];
            let sy1 = (sy + 1).min(sh - 1);
            // Slot 0 holds row `sy`, slot 1 row `sy1` (a row moves from 1 to 0 as dy grows).
            if slots[0].0 != sy {
                if slots[1].0 == sy {
                    slots.swap(0, 1);
                } else {
                    let (_, a, b) = &mut slots[0];
                    horizontal(sy, a, b);
                    slots[0].0 = sy;
                }
            }
            if slots[1].0 != sy1 {
                let (_, a, b) = &mut slots[1];
                horizontal(sy1, a, b);
                slots[1].0 = sy1;
            }
            let [(_, u0, v0), (_, u1, v1)] = &*slots;
            emit(row, [u0, u1, v0, v1], fy);
        },
    );
}

/// One output row of [`upsample_to_field`]: rows `[u0, u1, v0, v1]` blended with weight `fy`
/// on the second, scaled, and invalid (zero) where a component is not finite or `>= 1e9`.
/// Branch-free (selects, not jumps) on equal-length slices, so that it vectorises.
#[inline(always)]
fn blend_rows(rows: [&[f32]; 4], fy: f32, factor: f32, ru: &mut [f32], rv: &mut [f32], rk: &mut [bool]) {
    let w = ru.len();
    let [u0, u1, v0, v1] = rows.map(|r| &r[..w]);
    let (rv, rk) = (&mut rv[..w], &mut rk[..w]);
    let b0 = 1.0 - fy;
    for x in 0..w {
        let a = (b0 * u0[x] + fy * u1[x]) * factor;
        let b = (b0 * v0[x] + fy * v1[x]) * factor;
        // `abs() < 1e9` is false for NaN and infinities too.
        let ok = (a.abs() < 1e9) & (b.abs() < 1e9);
        ru[x] = if ok { a } else { 0.0 };
        rv[x] = if ok { b } else { 0.0 };
        rk[x] = ok;
    }
}

/// The per-frame data DIS needs, reusable as either frame of a pair.
#[derive(Clone, Debug)]
pub struct DisFrame {
    width: usize,
    height: usize,
    /// From `finest_scale` (index 0) to the coarsest scale.
    levels: Vec<DisLevel>,
}

#[derive(Clone, Debug)]
struct DisLevel {
    w: usize,
    h: usize,
    /// Patch grid size and per-patch sums xx, yy, xy, x, y (OpenCV `precomputeStructureTensor`).
    ws: usize,
    hs: usize,
    tensor: Vec<[f32; 5]>,
    /// As f32 (exact conversions, for the inverse search's inner loop): the image, the image
    /// with a replicated border of `BORDER` pixels, and its 3x3 Sobel derivatives (OpenCV
    /// `spatialGradient`, reflect-101, `i16` there).
    image_f: Scratch,
    ext_f: Scratch,
    gx_f: Scratch,
    gy_f: Scratch,
}

impl DisLevel {
    fn new(img: &GrayImage, psz: usize, stride: usize) -> Self {
        let (w, h) = img.dimensions();
        let we = w + 2 * BORDER;
        let mut ext = vec![0u8; we * (h + 2 * BORDER)];
        ext.par_chunks_mut(we).enumerate().for_each(|(y, row)| {
            let src = img.row(y.saturating_sub(BORDER).min(h - 1));
            row[..BORDER].fill(src[0]);
            row[BORDER..BORDER + w].copy_from_slice(src);
            row[BORDER + w..].fill(src[w - 1]);
        });
        let mut gx = vec![0i16; w * h];
        let mut gy = vec![0i16; w * h];
        gx.par_chunks_mut(w)
            .zip(gy.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (rx, ry))| sobel_row_i16(img, y, rx, ry));
        let ws = 1 + (w - psz) / stride;
        let hs = 1 + (h - psz) / stride;
        let tensor = patch_tensor_sums(&gx, &gy, w, psz, stride, (ws, hs));
        let to_f32 = |v: &[u8]| {
            let mut out = Scratch::overwritten(v.len());
            out.iter_mut().zip(v).for_each(|(o, &x)| *o = f32::from(x));
            out
        };
        let i16_f32 = |v: &[i16]| {
            let mut out = Scratch::overwritten(v.len());
            out.iter_mut().zip(v).for_each(|(o, &x)| *o = f32::from(x));
            out
        };
        Self {
            w,
            h,
            image_f: to_f32(img.as_slice()),
            ext_f: to_f32(&ext),
            gx_f: i16_f32(&gx),
            gy_f: i16_f32(&gy),
            ws,
            hs,
            tensor,
        }
    }
}

/// Per patch of the `ws x hs` grid (side `psz`, step `stride`), the sums of gx^2, gy^2, gx gy,
/// gx, gy of the Sobel planes (OpenCV `precomputeStructureTensor`). Separable and exact: per
/// patch row, column sums over the patch's rows (contiguous, vectorised), then `psz` of them
/// per patch. Every sum is an integer below 2^31 (`|g| <= 1020`, at most 16^2 terms), so i32
/// holds it exactly and the order does not matter.
fn patch_tensor_sums(
    gx: &[i16],
    gy: &[i16],
    w: usize,
    psz: usize,
    stride: usize,
    (ws, hs): (usize, usize),
) -> Vec<[f32; 5]> {
    let mut tensor = vec![[0f32; 5]; ws * hs];
    tensor.par_chunks_mut(ws.max(1)).enumerate().for_each_init(
        || vec![[0i32; 5]; w],
        |cols, (is, out)| {
            cols.fill([0; 5]);
            for i in is * stride..is * stride + psz {
                let (rx, ry) = (&gx[i * w..(i + 1) * w], &gy[i * w..(i + 1) * w]);
                for ((c, &x), &y) in cols.iter_mut().zip(rx).zip(ry) {
                    let (x, y) = (i32::from(x), i32::from(y));
                    c[0] += x * x;
                    c[1] += y * y;
                    c[2] += x * y;
                    c[3] += x;
                    c[4] += y;
                }
            }
            for (js, t) in out.iter_mut().enumerate() {
                let mut s = [0i32; 5];
                for c in &cols[js * stride..js * stride + psz] {
                    for q in 0..5 {
                        s[q] += c[q];
                    }
                }
                *t = s.map(|v| v as f32);
            }
        },
    );
    tensor
}

/// 3x3 Sobel of one row, reflect-101 (OpenCV `spatialGradient`).
fn sobel_row_i16(img: &GrayImage, y: usize, dx: &mut [i16], dy: &mut [i16]) {
    let (w, h) = img.dimensions();
    let r0 = img.row(reflect101(y as isize - 1, h));
    let r1 = img.row(y);
    let r2 = img.row(reflect101(y as isize + 1, h));
    let p = |r: &[u8], x: usize| i32::from(r[x]);
    let mut at = |x: usize| {
        let (l, r) = (reflect101(x as isize - 1, w), reflect101(x as isize + 1, w));
        dx[x] = ((p(r0, r) - p(r0, l)) + 2 * (p(r1, r) - p(r1, l)) + (p(r2, r) - p(r2, l))) as i16;
        dy[x] = ((p(r2, l) + 2 * p(r2, x) + p(r2, r)) - (p(r0, l) + 2 * p(r0, x) + p(r0, r))) as i16;
    };
    at(0);
    at(w - 1);
    if w < 3 {
        return;
    }
    // The interior without reflections, on equal-length slices (vectorises); integer
    // arithmetic, so the same values as the edge formula.
    let n = w - 2;
    let [(l0, c0, q0), (l1, _, q1), (l2, c2, q2)] =
        [r0, r1, r2].map(|r| (&r[..n], &r[1..n + 1], &r[2..n + 2]));
    let (dx, dy) = (&mut dx[1..n + 1], &mut dy[1..n + 1]);
    let v = |r: &[u8], k: usize| i32::from(r[k]);
    for k in 0..n {
        dx[k] = ((v(q0, k) - v(l0, k)) + 2 * (v(q1, k) - v(l1, k)) + (v(q2, k) - v(l2, k))) as i16;
        dy[k] = ((v(l2, k) + 2 * v(c2, k) + v(q2, k)) - (v(l0, k) + 2 * v(c0, k) + v(q0, k))) as i16;
    }
}

/// Area mean over `f x f` blocks with OpenCV's rounding: its SIMD path for `f = 2` rounds half up
/// (`(sum + 2) >> 2`), its scalar path for other factors multiplies by `1 / n` in float and rounds
/// half to even (`saturate_cast`, checked against cv2 5.1 on the wall fixture); trailing rows and
/// columns that do not fill a block are dropped.
#[must_use]
fn area_reduce(src: &GrayImage, f: usize) -> GrayImage {
    if f == 1 {
        return src.clone();
    }
    let (w, h) = src.dimensions();
    let (dw, dh) = (w / f, h / f);
    let n = (f * f) as u32;
    let mut out = GrayImage::new(dw, dh);
    let scale = 1.0 / n as f32;
    // Per output row: the f source rows summed column-wise (contiguous, vectorisable), then
    // each block's f columns; the integer sums are exact, so the order does not matter.
    out.as_mut_slice()
        .par_chunks_mut(dw.max(1))
        .enumerate()
        .for_each_init(
            || vec![0u32; dw * f],
            |cols, (y, row)| {
                cols.fill(0);
                for yy in y * f..y * f + f {
                    for (c, &p) in cols.iter_mut().zip(&src.row(yy)[..dw * f]) {
                        *c += u32::from(p);
                    }
                }
                for (v, block) in row.iter_mut().zip(cols.chunks_exact(f)) {
                    let s: u32 = block.iter().sum();
                    *v = if f == 2 {
                        ((s + n / 2) / n) as u8
                    } else {
                        // Half to even by the 2^23 trick (exact for 0 <= x <= 255, the
                        // same as `round_ties_even`, which is a libm call without SSE4.1).
                        let x = s as f32 * scale;
                        ((x + 8_388_608.0) - 8_388_608.0) as u8
                    };
                }
            },
        );
    out
}

/// Bilinear weights at (row, col) in the extended second frame, OpenCV's clamping.
struct Sample {
    base: usize,
    w: [f32; 4],
}

#[inline(always)]
fn sample_at(l: &DisLevel, psz: usize, i: usize, j: usize, ux: f32, uy: f32) -> Sample {
    let b = BORDER as f32;
    let ii = (i as f32 + uy + b).clamp(b - psz as f32 + 1.0, b + l.h as f32 - 1.0);
    let jj = (j as f32 + ux + b).clamp(b - psz as f32 + 1.0, b + l.w as f32 - 1.0);
    // Both are positive (clamped above), so truncation is the floor (and no libm call).
    // Through i32: one instruction each way (usize conversions need range fix-ups).
    let (iu, ju) = (ii as i32, jj as i32);
    let (fi, fj) = (ii - iu as f32, jj - ju as f32);
    let (iu, ju) = (iu as usize, ju as usize);
    Sample {
        base: iu * (l.w + 2 * BORDER) + ju,
        w: [(1.0 - fi) * (1.0 - fj), (1.0 - fi) * fj, fi * (1.0 - fj), fi * fj],
    }
}

/// SSD (or mean-normalised SSD) of a patch from its `sums` ([`patch_sums_8`] or
/// [`patch_sums_any`]: sum diff, sum diff^2, sum diff gx, sum diff gy); with `grad` (the
/// patch's gradient sums), also the steepest-descent vector. Returns (ssd, dux, duy).
///
/// The sums run in OpenCV's SIMD order for 8x8 patches (four lanes, lane `l` taking columns
/// `l` and `l + 4` of every row, then `(l0 + l2) + (l1 + l3)`), which also lets them vectorise;
/// other patch sizes sum per column the same way, with `psz` lanes.
#[inline(always)]
fn patch_distance(sums: [f32; 4], psz: usize, mean_norm: bool, grad: Option<(f32, f32)>) -> (f32, f32, f32) {
    let [sum_diff, sum_sq, sx, sy] = sums;
    let n = (psz * psz) as f32;
    if mean_norm {
        let (gxs, gys) = grad.unwrap_or((0.0, 0.0));
        (
            sum_sq - sum_diff * sum_diff / n,
            sx - sum_diff * gxs / n,
            sy - sum_diff * gys / n,
        )
    } else {
        (sum_sq, sx, sy)
    }
}

/// [sum diff, sum diff^2, sum diff gx, sum diff gy] of an 8x8 patch, OpenCV's lane order.
#[inline]
fn patch_sums_8(l0: &DisLevel, l1: &DisLevel, i: usize, j: usize, s: &Sample, with_grad: bool) -> [f32; 4] {
    let we = l1.w + 2 * BORDER;
    // The planes once (each deref of a pooled plane is a bounds check).
    let (ext, img, gxs, gys) = (&l1.ext_f[..], &l0.image_f[..], &l0.gx_f[..], &l0.gy_f[..]);
    let (mut d4, mut q4, mut x4, mut y4) = ([0f32; 4], [0f32; 4], [0f32; 4], [0f32; 4]);
    for r in 0..8 {
        let a: &[f32; 9] = ext[s.base + r * we..][..9].try_into().expect("9 taps");
        let b: &[f32; 9] = ext[s.base + (r + 1) * we..][..9].try_into().expect("9 taps");
        let o = (i + r) * l0.w + j;
        let i0: &[f32; 8] = img[o..o + 8].try_into().expect("8 pixels");
        let mut diff = [0f32; 8];
        for c in 0..8 {
            diff[c] = s.w[0] * a[c] + s.w[1] * a[c + 1] + s.w[2] * b[c] + s.w[3] * b[c + 1] - i0[c];
        }
        for l in 0..4 {
            let (dl, dr) = (diff[l], diff[l + 4]);
            q4[l] += dl * dl + dr * dr;
            d4[l] += dl + dr;
        }
        if with_grad {
            let gx: &[f32; 8] = gxs[o..o + 8].try_into().expect("8 pixels");
            let gy: &[f32; 8] = gys[o..o + 8].try_into().expect("8 pixels");
            for l in 0..4 {
                x4[l] += diff[l] * gx[l] + diff[l + 4] * gx[l + 4];
                y4[l] += diff[l] * gy[l] + diff[l + 4] * gy[l + 4];
            }
        }
    }
    let reduce = |v: [f32; 4]| (v[0] + v[2]) + (v[1] + v[3]);
    [reduce(d4), reduce(q4), reduce(x4), reduce(y4)]
}

/// [`patch_sums_8`] in AVX2 registers: a row's eight differences as one 8-lane vector, whose
/// halves (columns `l` and `l + 4`) are then summed into OpenCV's four lanes, so every value
/// and every sum is the plain version's. (Compiled from the plain loops, the differences took
/// two 4-lane vectors at baseline SSE2, or were scalarised under AVX2.)
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn patch_sums_8_v3(
    simd: pulp::x86::V3,
    l0: &DisLevel,
    l1: &DisLevel,
    i: usize,
    j: usize,
    s: &Sample,
    with_grad: bool,
) -> [f32; 4] {
    use pulp::Simd;
    // Plain calls, no closures: a closure is compiled apart from the `#[target_feature]`
    // body, and each vector operation in it became a call.
    let quad = pulp::x86::V3_128b(simd);
    let we = l1.w + 2 * BORDER;
    let (ext, img, gxs, gys) = (&l1.ext_f[..], &l0.image_f[..], &l0.gx_f[..], &l0.gy_f[..]);
    let [w0, w1, w2, w3] = [
        simd.splat_f32s(s.w[0]),
        simd.splat_f32s(s.w[1]),
        simd.splat_f32s(s.w[2]),
        simd.splat_f32s(s.w[3]),
    ];
    let zero = quad.splat_f32s(0.0);
    let (mut d4, mut q4, mut x4, mut y4) = (zero, zero, zero, zero);
    for r in 0..8 {
        let a = &ext[s.base + r * we..][..9];
        let b = &ext[s.base + (r + 1) * we..][..9];
        let o = (i + r) * l0.w + j;
        let (a0, a1, b0, b1) = (lanes8(a), lanes8(&a[1..]), lanes8(b), lanes8(&b[1..]));
        let sampled = simd.add_f32s(
            simd.add_f32s(
                simd.add_f32s(simd.mul_f32s(w0, a0), simd.mul_f32s(w1, a1)),
                simd.mul_f32s(w2, b0),
            ),
            simd.mul_f32s(w3, b1),
        );
        let diff = simd.sub_f32s(sampled, lanes8(&img[o..]));
        let [dl, dr] = halves(diff);
        let [sl, sr] = halves(simd.mul_f32s(diff, diff));
        q4 = quad.add_f32s(q4, quad.add_f32s(sl, sr));
        d4 = quad.add_f32s(d4, quad.add_f32s(dl, dr));
        if with_grad {
            let [xl, xr] = halves(simd.mul_f32s(diff, lanes8(&gxs[o..])));
            let [yl, yr] = halves(simd.mul_f32s(diff, lanes8(&gys[o..])));
            x4 = quad.add_f32s(x4, quad.add_f32s(xl, xr));
            y4 = quad.add_f32s(y4, quad.add_f32s(yl, yr));
        }
    }
    let (d4, q4, x4, y4): ([f32; 4], [f32; 4], [f32; 4], [f32; 4]) =
        (pulp::cast(d4), pulp::cast(q4), pulp::cast(x4), pulp::cast(y4));
    [
        (d4[0] + d4[2]) + (d4[1] + d4[3]),
        (q4[0] + q4[2]) + (q4[1] + q4[3]),
        (x4[0] + x4[2]) + (x4[1] + x4[3]),
        (y4[0] + y4[2]) + (y4[1] + y4[3]),
    ]
}

/// The first eight values of `v` as a vector.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn lanes8(v: &[f32]) -> pulp::f32x8 {
    pulp::cast(*<&[f32; 8]>::try_from(&v[..8]).expect("8 lanes"))
}

/// Lanes 0-3 and 4-7 of `v`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn halves(v: pulp::f32x8) -> [pulp::f32x4; 2] {
    pulp::cast(v)
}

/// As [`patch_sums_8`] for any patch size: one accumulator per column, summed left to right.
fn patch_sums_any(
    l0: &DisLevel,
    l1: &DisLevel,
    psz: usize,
    i: usize,
    j: usize,
    s: &Sample,
    with_grad: bool,
) -> [f32; 4] {
    let we = l1.w + 2 * BORDER;
    let mut acc = [0f32; 4];
    for r in 0..psz {
        let a = &l1.ext_f[s.base + r * we..][..psz + 1];
        let b = &l1.ext_f[s.base + (r + 1) * we..][..psz + 1];
        let o = (i + r) * l0.w + j;
        let (i0, gx, gy) = (
            &l0.image_f[o..o + psz],
            &l0.gx_f[o..o + psz],
            &l0.gy_f[o..o + psz],
        );
        for c in 0..psz {
            let diff = s.w[0] * a[c] + s.w[1] * a[c + 1] + s.w[2] * b[c] + s.w[3] * b[c + 1] - i0[c];
            acc[0] += diff;
            acc[1] += diff * diff;
            if with_grad {
                acc[2] += diff * gx[c];
                acc[3] += diff * gy[c];
            }
        }
    }
    acc
}

/// Patch rows per stripe of the inverse search on a grid of `hs` patch rows: OpenCV's 8
/// stripes with spatial propagation, else one per patch row (the patches are then independent).
fn search_stripe_rows(p: &DisParams, hs: usize) -> usize {
    let stripes = if p.use_spatial_propagation { STRIPES } else { hs };
    hs.div_ceil(stripes).max(1)
}

/// The code a stripe of the inverse search runs: the plain patch sums, or on AVX2 CPUs and
/// 8x8 patches [`patch_sums_8_v3`] (`explicit_simd`; the tests compare both).
#[derive(Clone, Copy)]
struct SearchKernel {
    #[cfg(target_arch = "x86_64")]
    v3: Option<pulp::x86::V3>,
}

impl SearchKernel {
    fn new(p: &DisParams, explicit_simd: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        return Self {
            v3: pulp::x86::V3::try_new().filter(|_| explicit_simd && p.patch_size == 8),
        };
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (p, explicit_simd);
            Self {}
        }
    }

    fn run(self, stripe: SearchStripe<'_>) {
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = self.v3 {
            simd.vectorize(SearchStripeV3 { simd, stripe });
            return;
        }
        let (l0, l1, psz) = (stripe.l0, stripe.l1, stripe.p.patch_size);
        stripe.run(&PlainSums { l0, l1, psz });
    }
}

/// OpenCV's `PatchInverseSearch_ParBody` (sparse flow per patch, stripes in parallel) followed
/// by its `Densification_ParBody`, as one task graph: a block of output rows can be densified
/// as soon as the stripes holding its covering patches are done, not after the last stripe.
/// The stripes' costs differ (a patch's descent stops when its SSD stops falling), so with a
/// barrier between the two steps one thread waited for the other's last stripe; now it
/// densifies meanwhile. One worker per pool thread claims the stripes in order, then the
/// ready blocks. Each row reads only finished stripes, so the values are those of the two
/// steps one after the other (a test checks it, on 1 to 3 threads).
#[inline(never)] // a phase of its own in profiles
fn search_and_densify(
    p: &DisParams,
    l0: &DisLevel,
    l1: &DisLevel,
    ux: &[f32],
    uy: &[f32],
) -> (Scratch, Scratch) {
    let (w, h, ws, hs) = (l0.w, l0.h, l0.ws, l0.hs);
    let kernel = SearchKernel::new(p, true);
    let stripe_rows = search_stripe_rows(p, hs);
    let mut patches = vec![[0f32; 2]; ws * hs];
    let densify = Densify::new(p, l0, l1);
    let (mut u, mut v) = (Scratch::overwritten(w * h), Scratch::overwritten(w * h));
    let rows = rows_per_task(w, h);
    // Per block of `rows` output rows: the first and last stripe its patches lie in, how many
    // of those are still running, and its rows of u and v (taken by its task).
    let needs: Vec<(usize, usize)> = (0..h.div_ceil(rows))
        .map(|b| {
            let (first, _) = densify.patch_range(b * rows, hs);
            let (_, last) = densify.patch_range(((b + 1) * rows).min(h) - 1, hs);
            (first / stripe_rows, last / stripe_rows)
        })
        .collect();
    let pending: Vec<AtomicUsize> = needs.iter().map(|&(a, b)| AtomicUsize::new(b - a + 1)).collect();
    let outputs: Vec<OutputRows<'_>> = u
        .chunks_mut(rows * w)
        .zip(v.chunks_mut(rows * w))
        .map(|block| Mutex::new(Some(block)))
        .collect();
    let finished: Vec<OnceLock<&[[f32; 2]]>> =
        (0..hs.div_ceil(stripe_rows)).map(|_| OnceLock::new()).collect();
    let (needs, pending, outputs, finished, densify) = (&needs, &pending, &outputs, &finished, &densify);
    let densify_block = move |b: usize| {
        let taken = outputs[b].lock().unwrap_or_else(PoisonError::into_inner).take();
        let Some((ru, rv)) = taken else { return };
        let patch_row = |is: usize| {
            let stripe = finished[is / stripe_rows]
                .get()
                .expect("a block runs after its stripes");
            &stripe[(is % stripe_rows) * ws..][..ws]
        };
        let mut buffers = DensifyBuffers::default();
        for (r, (ru, rv)) in ru.chunks_mut(w).zip(rv.chunks_mut(w)).enumerate() {
            densify.row(b * rows + r, &patch_row, ru, rv, &mut buffers);
        }
    };
    // Each worker claims stripes in order while any is left, then densifies the blocks they
    // made ready: the stripes (long, of uneven cost) start as early as possible and the
    // blocks (short) fill the end, so the workers finish within about a block of each other.
    let stripes: Vec<Mutex<Option<&mut [[f32; 2]]>>> = patches
        .chunks_mut(stripe_rows * ws)
        .map(|stripe| Mutex::new(Some(stripe)))
        .collect();
    let (next_stripe, densified) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let ready = Mutex::new(Vec::with_capacity(needs.len()));
    // Set if a worker panics, so that the others stop waiting for what it held (the scope
    // then passes the panic on).
    let failed = AtomicBool::new(false);
    let work = || {
        let _flag = FlagOnPanic(&failed);
        loop {
            let k = next_stripe.fetch_add(1, Ordering::Relaxed);
            let claimed = stripes
                .get(k)
                .and_then(|stripe| stripe.lock().unwrap_or_else(PoisonError::into_inner).take());
            if let Some(sv) = claimed {
                kernel.run(SearchStripe {
                    p,
                    l0,
                    l1,
                    ux,
                    uy,
                    first_row: k * stripe_rows,
                    sv: &mut *sv,
                });
                let _ = finished[k].set(sv);
                for (b, _) in needs
                    .iter()
                    .enumerate()
                    .filter(|(_, (a, z))| (*a..=*z).contains(&k))
                {
                    // The block's last stripe to finish makes it ready.
                    if pending[b].fetch_sub(1, Ordering::AcqRel) == 1 {
                        ready.lock().unwrap_or_else(PoisonError::into_inner).push(b);
                    }
                }
                continue;
            }
            let block = ready.lock().unwrap_or_else(PoisonError::into_inner).pop();
            match block {
                Some(b) => {
                    densify_block(b);
                    densified.fetch_add(1, Ordering::AcqRel);
                }
                None if densified.load(Ordering::Acquire) == needs.len()
                    || failed.load(Ordering::Acquire) =>
                {
                    return;
                }
                // All that is left is a stripe another worker is running, or the blocks it
                // will make ready (a pause between polls leaves it the lock's cache line).
                None => {
                    for _ in 0..16 {
                        std::hint::spin_loop();
                    }
                }
            }
        }
    };
    let work = &work;
    rayon::scope(|scope| {
        for _ in 1..rayon::current_num_threads().min(stripes.len()) {
            scope.spawn(move |_| work());
        }
        work();
    });
    (u, v)
}

/// Sets its flag when dropped during a panic.
struct FlagOnPanic<'a>(&'a AtomicBool);

impl Drop for FlagOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Release);
        }
    }
}

/// A block of output rows of u and v in [`search_and_densify`], taken once by the task that
/// densifies it.
type OutputRows<'a> = Mutex<Option<(&'a mut [f32], &'a mut [f32])>>;

/// OpenCV's `PatchInverseSearch_ParBody` alone: the sparse flow per patch (the test path of
/// [`search_and_densify`]'s first step).
#[cfg(test)]
fn inverse_search_with(
    p: &DisParams,
    l0: &DisLevel,
    l1: &DisLevel,
    ux: &[f32],
    uy: &[f32],
    explicit_simd: bool,
) -> (Scratch, Scratch) {
    let (ws, hs) = (l0.ws, l0.hs);
    let mut s = vec![[0f32; 2]; ws * hs];
    let stripe_rows = search_stripe_rows(p, hs);
    let kernel = SearchKernel::new(p, explicit_simd);
    s.par_chunks_mut(stripe_rows * ws)
        .enumerate()
        .for_each(|(stripe, sv)| {
            kernel.run(SearchStripe {
                p,
                l0,
                l1,
                ux,
                uy,
                first_row: stripe * stripe_rows,
                sv,
            });
        });
    let (mut sx, mut sy) = (Scratch::overwritten(s.len()), Scratch::overwritten(s.len()));
    for ((x, y), v) in sx.iter_mut().zip(sy.iter_mut()).zip(&s) {
        (*x, *y) = (v[0], v[1]);
    }
    (sx, sy)
}

/// One stripe of patch rows of [`search_and_densify`]: its flow vectors `sv`, from patch row
/// `first_row`.
struct SearchStripe<'a> {
    p: &'a DisParams,
    l0: &'a DisLevel,
    l1: &'a DisLevel,
    ux: &'a [f32],
    uy: &'a [f32],
    first_row: usize,
    sv: &'a mut [[f32; 2]],
}

impl SearchStripe<'_> {
    /// The forward and backward passes over the stripe, with `sums` the patch sums. (No
    /// closures in here: one is compiled apart from a `#[target_feature]` caller, and in the
    /// AVX2 path each vector operation in it became a call.)
    #[inline(always)]
    fn run(self, sums: &impl PatchSums) {
        let Self {
            p,
            l0,
            l1,
            ux,
            uy,
            first_row: is0,
            sv,
        } = self;
        let (ws, psz, pstr) = (l0.ws, p.patch_size, p.patch_stride);
        let psz2 = psz / 2;
        let passes = if p.use_spatial_propagation { 2 } else { 1 };
        let inner = p.grad_descent_iterations / passes;
        let mn = p.use_mean_normalization;
        let rows = sv.len() / ws;
        for pass in 0..passes {
            let forward = pass % 2 == 0;
            for r in 0..rows {
                let lr = if forward { r } else { rows - 1 - r };
                let is = is0 + lr;
                let i = is * pstr;
                for c in 0..ws {
                    let js = if forward { c } else { ws - 1 - c };
                    let j = js * pstr;
                    let k = lr * ws + js;
                    if pass == 0 {
                        let o = (i + psz2) * l0.w + j + psz2;
                        sv[k] = [ux[o], uy[o]];
                    }
                    if p.use_spatial_propagation {
                        let mut min_ssd = candidate_ssd(sums, l1, psz, mn, (i, j), sv[k]);
                        if c > 0 {
                            let n = if forward { k - 1 } else { k + 1 };
                            let d = candidate_ssd(sums, l1, psz, mn, (i, j), sv[n]);
                            if d < min_ssd {
                                min_ssd = d;
                                sv[k] = sv[n];
                            }
                        }
                        if r > 0 {
                            let n = if forward { k - ws } else { k + ws };
                            let d = candidate_ssd(sums, l1, psz, mn, (i, j), sv[n]);
                            if d < min_ssd {
                                sv[k] = sv[n];
                            }
                        }
                    }
                    let t = &l0.tensor[is * ws + js];
                    let mut det = t[0] * t[1] - t[2] * t[2];
                    if det.abs() < EPS {
                        det = EPS;
                    }
                    let (h11, h12, h22) = (t[1] / det, -t[2] / det, t[0] / det);
                    let start = sv[k];
                    let mut cur = start;
                    let mut prev_ssd = INF;
                    for _ in 0..inner {
                        let smp = sample_at(l1, psz, i, j, cur[0], cur[1]);
                        let (ssd, du, dv) =
                            patch_distance(sums.sums(&smp, i, j, true), psz, mn, Some((t[3], t[4])));
                        cur[0] -= h11 * du + h12 * dv;
                        cur[1] -= h12 * du + h22 * dv;
                        if ssd >= prev_ssd {
                            break;
                        }
                        prev_ssd = ssd;
                    }
                    if (cur[0] - start[0]).hypot(cur[1] - start[1]) <= psz as f32 {
                        sv[k] = cur;
                    }
                }
            }
        }
    }
}

/// [`SearchStripe::run`] with [`patch_sums_8_v3`], as the body of an AVX2 function (a struct:
/// closures are not reliably inlined into pulp's `#[target_feature]` function).
#[cfg(target_arch = "x86_64")]
struct SearchStripeV3<'a> {
    simd: pulp::x86::V3,
    stripe: SearchStripe<'a>,
}

#[cfg(target_arch = "x86_64")]
impl pulp::NullaryFnOnce for SearchStripeV3<'_> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        let Self { simd, stripe } = self;
        let (l0, l1) = (stripe.l0, stripe.l1);
        stripe.run(&V3Sums { simd, l0, l1 });
    }
}

/// The (mean-normalised) SSD of the patch at pixel `(i, j)` displaced by `flow`: a
/// spatial-propagation candidate's cost.
#[inline(always)]
fn candidate_ssd(
    sums: &impl PatchSums,
    l1: &DisLevel,
    psz: usize,
    mean_norm: bool,
    (i, j): (usize, usize),
    flow: [f32; 2],
) -> f32 {
    let smp = sample_at(l1, psz, i, j, flow[0], flow[1]);
    patch_distance(sums.sums(&smp, i, j, false), psz, mean_norm, None).0
}

/// The patch sums of the inverse search: sum diff, sum diff^2, sum diff gx, sum diff gy of the
/// patch at pixel `(i, j)` against `sample`.
trait PatchSums {
    fn sums(&self, sample: &Sample, i: usize, j: usize, with_grad: bool) -> [f32; 4];
}

/// [`patch_sums_8`] or [`patch_sums_any`], compiled for the baseline CPU.
struct PlainSums<'a> {
    l0: &'a DisLevel,
    l1: &'a DisLevel,
    psz: usize,
}

impl PatchSums for PlainSums<'_> {
    #[inline(always)]
    fn sums(&self, sample: &Sample, i: usize, j: usize, with_grad: bool) -> [f32; 4] {
        if self.psz == 8 {
            patch_sums_8(self.l0, self.l1, i, j, sample, with_grad)
        } else {
            patch_sums_any(self.l0, self.l1, self.psz, i, j, sample, with_grad)
        }
    }
}

/// [`patch_sums_8_v3`] (8x8 patches on AVX2).
#[cfg(target_arch = "x86_64")]
struct V3Sums<'a> {
    simd: pulp::x86::V3,
    l0: &'a DisLevel,
    l1: &'a DisLevel,
}

#[cfg(target_arch = "x86_64")]
impl PatchSums for V3Sums<'_> {
    #[inline(always)]
    fn sums(&self, sample: &Sample, i: usize, j: usize, with_grad: bool) -> [f32; 4] {
        patch_sums_8_v3(self.simd, self.l0, self.l1, i, j, sample, with_grad)
    }
}

/// OpenCV's `Densification_ParBody` for one level: each pixel's flow is the weighted average
/// of the vectors of the patches covering it.
struct Densify<'a> {
    l0: &'a DisLevel,
    l1: &'a DisLevel,
    patch_size: usize,
    patch_stride: usize,
    /// The covering patch columns of each pixel column, once, not per pixel (two integer
    /// divisions each).
    columns: Vec<(usize, usize)>,
}

/// A task's buffers for [`Densify::row`].
#[derive(Default)]
struct DensifyBuffers {
    /// The covering patch rows' vectors, as two planes.
    sx: Vec<f32>,
    sy: Vec<f32>,
    /// Per covering patch: the offset of its sample's upper row, and the weights of its
    /// lower and upper rows.
    vertical: Vec<(usize, f32, f32)>,
}

impl<'a> Densify<'a> {
    fn new(p: &DisParams, l0: &'a DisLevel, l1: &'a DisLevel) -> Self {
        let mut densify = Self {
            l0,
            l1,
            patch_size: p.patch_size,
            patch_stride: p.patch_stride,
            columns: Vec::new(),
        };
        densify.columns = (0..l0.w).map(|j| densify.patch_range(j, l0.ws)).collect();
        densify
    }

    /// The first and last of the `n` patches (along one axis) covering pixel index `i`: those
    /// starting in `(i - patch_size, i]`; at the far edge OpenCV keeps the last.
    fn patch_range(&self, i: usize, n: usize) -> (usize, usize) {
        let (psz, pstr) = (self.patch_size, self.patch_stride);
        let end = (i / pstr).min(n - 1);
        let start = if i >= psz { (i - psz) / pstr + 1 } else { 0 };
        (start.min(end), end)
    }

    /// Row `i` of the dense flow into `ru`, `rv`; `patch_row(is)` is row `is` of the patch
    /// grid's vectors.
    fn row<'s>(
        &self,
        i: usize,
        patch_row: &impl Fn(usize) -> &'s [[f32; 2]],
        ru: &mut [f32],
        rv: &mut [f32],
        buffers: &mut DensifyBuffers,
    ) {
        let (l0, w, h, ws) = (self.l0, self.l0.w, self.l0.h, self.l0.ws);
        let (is0, is1) = self.patch_range(i, l0.hs);
        let i0_row = &l0.image_f[i * w..(i + 1) * w];
        let img1 = &self.l1.image_f[..];
        let DensifyBuffers { sx, sy, vertical } = buffers;
        sx.clear();
        sy.clear();
        for is in is0..=is1 {
            for s in patch_row(is) {
                sx.push(s[0]);
                sy.push(s[1]);
            }
        }
        // The vertical half of each covering patch's bilinear sample depends on the row and
        // the patch only: once per row, not once per pixel.
        vertical.clear();
        vertical.extend(sy.iter().map(|&dy| {
            let im = (i as f32 + dy).clamp(0.0, h as f32 - 1.0 - EPS);
            // Clamped non-negative (a NaN gives 0 either way), so the truncation is the
            // floor; through i32 it is one instruction.
            let il = im as i32;
            let (ilf, iuf) = (il as f32, il as f32 + 1.0);
            (il as usize * w, im - ilf, iuf - im)
        }));
        let (vertical, planes, rows) = (&vertical[..], (&sx[..], &sy[..]), (0, is1 - is0));
        let mut j = 0;
        while j < w {
            // Four pixels whose covering patches are the same (the ranges only grow with j,
            // so the first and last agreeing suffices) go together, lane by lane with the
            // per-pixel arithmetic; the rest one by one.
            let columns = self.columns[j];
            if j + DENSIFY_LANES <= w && columns == self.columns[j + DENSIFY_LANES - 1] {
                let (u4, v4) = densify_pixels::<DENSIFY_LANES>(
                    j,
                    rows,
                    columns,
                    ws,
                    vertical,
                    planes,
                    img1,
                    &i0_row[j..j + DENSIFY_LANES],
                    w,
                );
                ru[j..j + DENSIFY_LANES].copy_from_slice(&u4);
                rv[j..j + DENSIFY_LANES].copy_from_slice(&v4);
                j += DENSIFY_LANES;
            } else {
                let ([u1], [v1]) =
                    densify_pixels::<1>(j, rows, columns, ws, vertical, planes, img1, &i0_row[j..=j], w);
                (ru[j], rv[j]) = (u1, v1);
                j += 1;
            }
        }
    }
}

/// The densification alone, from the patch vectors `(sx, sy)` (the test path of
/// [`search_and_densify`]'s second step).
#[cfg(test)]
fn densify(p: &DisParams, l0: &DisLevel, l1: &DisLevel, sx: &[f32], sy: &[f32]) -> (Scratch, Scratch) {
    let (w, h) = (l0.w, l0.h);
    let patches: Vec<[f32; 2]> = sx.iter().zip(sy).map(|(&x, &y)| [x, y]).collect();
    let patch_row = |is: usize| &patches[is * l0.ws..][..l0.ws];
    let densify = Densify::new(p, l0, l1);
    let mut u = Scratch::overwritten(w * h);
    let mut v = Scratch::overwritten(w * h);
    u.par_chunks_mut(w)
        .zip(v.par_chunks_mut(w))
        .enumerate()
        .for_each_init(DensifyBuffers::default, |buffers, (i, (ru, rv))| {
            densify.row(i, &patch_row, ru, rv, buffers);
        });
    (u, v)
}

/// Pixels densified together by [`Densify::row`] where their covering patches agree.
const DENSIFY_LANES: usize = 4;

/// The densified flow of the `N` pixels `j..j + N` of one row: per covering patch `k` (rows
/// `is0..=is1`, columns `js0..=js1` of the patch grid), the bilinear sample of the second
/// image at the pixel moved by the patch's vector, and the patch's vector weighted by
/// `1 / max(|I1 - I0|, 1)`. `vertical[k - is0 * ws]` holds the sample's vertical part (row
/// offset and weights). The lanes are independent and each runs OpenCV's per-pixel
/// arithmetic, so any `N` gives the same values.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the hot loop's inputs, kept flat for speed
fn densify_pixels<const N: usize>(
    j: usize,
    (is0, is1): (usize, usize),
    (js0, js1): (usize, usize),
    ws: usize,
    vertical: &[(usize, f32, f32)],
    (sx, sy): (&[f32], &[f32]),
    img1: &[f32],
    i0: &[f32],
    w: usize,
) -> ([f32; N], [f32; N]) {
    let i0 = &i0[..N];
    let (mut su, mut sv, mut sc) = ([0f32; N], [0f32; N], [0f32; N]);
    for is in is0..=is1 {
        for js in js0..=js1 {
            let k = is * ws + js;
            let (row, fi, gi) = vertical[k - is0 * ws];
            let (kx, ky) = (sx[k], sy[k]);
            // Positions, then the four taps (gathered), then the arithmetic: the first and
            // last loops vectorise.
            let jm: [f32; N] =
                std::array::from_fn(|l| ((j + l) as f32 + kx).clamp(0.0, w as f32 - 1.0 - EPS));
            let jn: [i32; N] = std::array::from_fn(|l| jm[l] as i32);
            let (mut t0, mut t1, mut b0, mut b1) = ([0f32; N], [0f32; N], [0f32; N], [0f32; N]);
            for l in 0..N {
                let base = row + jn[l] as usize;
                let (top, bottom) = (&img1[base..base + 2], &img1[base + w..base + w + 2]);
                (t0[l], t1[l], b0[l], b1[l]) = (top[0], top[1], bottom[0], bottom[1]);
            }
            let mut diff = [0f32; N];
            for l in 0..N {
                let jl = jn[l] as f32;
                let ju = jl + 1.0;
                let jm = jm[l];
                diff[l] = (jm - jl) * fi * b1[l]
                    + (ju - jm) * fi * b0[l]
                    + (jm - jl) * gi * t1[l]
                    + (ju - jm) * gi * t0[l]
                    - i0[l];
            }
            for l in 0..N {
                let coef = 1.0 / diff[l].abs().max(1.0);
                su[l] += coef * kx;
                sv[l] += coef * ky;
                sc[l] += coef;
            }
        }
    }
    (
        std::array::from_fn(|l| su[l] / sc[l]),
        std::array::from_fn(|l| sv[l] / sc[l]),
    )
}

/// The difference `f(x + 1) - f(x - 1)` along x or y with a replicated border: OpenCV's
/// `Sobel(ksize = 1)`, kernel `[-1, 0, 1]` without the 1/2 of a central difference. The
/// refinement's linearisation `Iz + Ix du` therefore sees twice the true gradient and takes
/// half a Gauss-Newton step per fixed-point iteration, as OpenCV does.
#[cfg(test)]
fn central_diff(f: &[f32], w: usize, h: usize, along_x: bool) -> Scratch {
    let mut out = Scratch::overwritten(w * h);
    out.par_chunks_mut(w)
        .enumerate()
        .with_min_len(rows_per_task(w, h))
        .for_each(|(y, row)| {
            if along_x {
                // Interior by slices (vectorises), then the two replicated edges.
                let src = &f[y * w..(y + 1) * w];
                if w > 2 {
                    for ((o, a), b) in row[1..w - 1].iter_mut().zip(&src[2..]).zip(&src[..w - 2]) {
                        *o = a - b;
                    }
                }
                row[0] = src[1.min(w - 1)] - src[0];
                row[w - 1] = src[w - 1] - src[(w - 1).saturating_sub(1)];
            } else {
                let (down, up) = ((y + 1).min(h - 1), y.saturating_sub(1));
                let (d, u) = (&f[down * w..(down + 1) * w], &f[up * w..(up + 1) * w]);
                for ((o, a), b) in row.iter_mut().zip(d).zip(u) {
                    *o = a - b;
                }
            }
        });
    out
}

/// OpenCV's `zeta^2` regulariser of the refinement's diagonal (zeta = 0.1).
const ZETA_SQ: f32 = 0.1 * 0.1;

/// The gradient-constancy products that do not depend on the increment, per pixel:
/// `[xx xx / n1 + xy xy / n2, xx xy / n1 + xy yy / n2, xy xy / n1 + yy yy / n2,
/// xx xz / n1 + xy yz / n2, xy xz / n1 + yy yz / n2]` with `h = [Ixx, Ixy, Iyy, Ixz, Iyz]` and
/// `n1`, `n2` their normalisers. [`data_terms`] scales them by the robust weight; computing them
/// once per scale instead of once per fixed-point iteration saves ten of its eighteen divisions
/// and gives the same bits (the same operations on the same values).
#[inline(always)]
fn gradient_constancy_products(h: [f32; 5]) -> [f32; 5] {
    let [xx, xy, yy, xz, yz] = h;
    let n1 = xx * xx + xy * xy + ZETA_SQ;
    let n2 = yy * yy + xy * xy + ZETA_SQ;
    [
        xx * xx / n1 + xy * xy / n2,
        xx * xy / n1 + xy * yy / n2,
        xy * xy / n1 + yy * yy / n2,
        xx * xz / n1 + xy * yz / n2,
        xy * xz / n1 + yy * yz / n2,
    ]
}

/// One pixel's linearised data terms at the current increment (du, dv), before the
/// smoothness: [a11, a12, a22, b1, b2] of the brightness-constancy term (image gradients
/// g = [Ix, Iy, Iz]) plus the gradient-constancy term (second derivatives
/// h = [Ixx, Ixy, Iyy, Ixz, Iyz], `products` = [`gradient_constancy_products`] of them), each
/// robustly weighted as OpenCV's `VariationalRefinement` does; `weights` = [delta / 2,
/// gamma / 2, epsilon^2]. Shared by the fast path and its reference, which differ in memory
/// layout only.
#[inline(always)]
fn data_terms(
    g: [f32; 3],
    h: [f32; 5],
    products: [f32; 5],
    duk: f32,
    dvk: f32,
    weights: [f32; 3],
) -> [f32; 5] {
    let [delta2, gamma2, eps_sq] = weights;
    let [gx, gy, gz] = g;
    let norm = gx * gx + gy * gy + ZETA_SQ;
    let r = gz + gx * duk + gy * dvk;
    let wc = (delta2 / (r * r / norm + eps_sq).sqrt()) / norm;
    let mut m = [
        wc * gx * gx + ZETA_SQ,
        wc * gx * gy,
        wc * gy * gy + ZETA_SQ,
        -wc * gz * gx,
        -wc * gz * gy,
    ];
    let [xx, xy, yy, xz, yz] = h;
    let n1 = xx * xx + xy * xy + ZETA_SQ;
    let n2 = yy * yy + xy * xy + ZETA_SQ;
    let rx = xz + xx * duk + xy * dvk;
    let ry = yz + xy * duk + yy * dvk;
    let wg = gamma2 / (rx * rx / n1 + ry * ry / n2 + eps_sq).sqrt();
    let [p0, p1, p2, p3, p4] = products;
    m[0] += wg * p0;
    m[1] += wg * p1;
    m[2] += wg * p2;
    m[3] -= wg * p3;
    m[4] -= wg * p4;
    m
}

/// `l1`'s image warped by the flow (u, v): bilinear, with a replicated border. The data term
/// of the variational refinement and of its plain reference both linearise around it.
fn warped_by_flow(l1: &DisLevel, u: &[f32], v: &[f32]) -> Scratch {
    let (w, h) = (l1.w, l1.h);
    let mut warped = Scratch::overwritten(w * h);
    let arch = pulp::Arch::new();
    warped
        .par_chunks_mut(w * rows_per_task(w, h))
        .enumerate()
        .for_each(|(t, rows)| {
            arch.dispatch(WarpRows {
                img: &l1.image_f[..w * h],
                flow: [u, v],
                size: (w, h),
                first_row: t * rows_per_task(w, h),
                rows,
            });
        });
    warped
}

/// Rows `first_row..` of [`warped_by_flow`], dispatched through `pulp` (the bilinear reads
/// are gathers, which AVX2 has).
struct WarpRows<'a> {
    img: &'a [f32],
    flow: [&'a [f32]; 2],
    size: (usize, usize),
    first_row: usize,
    rows: &'a mut [f32],
}

impl pulp::WithSimd for WarpRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            img,
            flow: [u, v],
            size: (w, h),
            first_row,
            rows,
        } = self;
        for (r, row) in rows.chunks_exact_mut(w).enumerate() {
            let y = first_row + r;
            let (ur, vr) = (&u[y * w..][..w], &v[y * w..][..w]);
            for (x, ((o, &du), &dv)) in row.iter_mut().zip(ur).zip(vr).enumerate() {
                let sx = (x as f32 + du).clamp(0.0, (w - 1) as f32);
                let sy = (y as f32 + dv).clamp(0.0, (h - 1) as f32);
                // Through i32: one instruction each way (usize conversions need range fix-ups).
                let (x0, y0) = (sx as i32, sy as i32);
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                // The clamps above keep x0 < w and y0 < h; the `min`s say so to the compiler,
                // which then drops the bounds checks of the four reads.
                let (x0, y0) = ((x0 as usize).min(w - 1), (y0 as usize).min(h - 1));
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (r0, r1) = (&img[y0 * w..][..w], &img[y1 * w..][..w]);
                *o = (1.0 - fy) * ((1.0 - fx) * r0[x0] + fx * r0[x1])
                    + fy * ((1.0 - fx) * r1[x0] + fx * r1[x1]);
            }
        }
    }
}

/// OpenCV's `VariationalRefinement::calcUV` on one scale (see the module docs).
///
/// After the derivatives everything runs on the red-black split ([`RedBlack`], as OpenCV's
/// `RedBlackBuffer`): the derivatives and the base flow are split once per call, each
/// fixed-point iteration then computes its smoothness weights, its linear system and its SOR
/// sweeps colour by colour on contiguous rows (vectorised, dispatched through `pulp`), and the
/// increments are merged back once at the end. The per-pixel arithmetic is that of
/// `variational_refinement_reference`, so the two agree bit for bit.
#[inline(never)] // a phase of its own in profiles
fn variational_refinement(p: &DisParams, l0: &DisLevel, l1: &DisLevel, u: &mut [f32], v: &mut [f32]) {
    const OMEGA: f32 = 1.6;
    const SOR_ITERATIONS: usize = 5;
    let eps_sq = p.epsilon * p.epsilon;
    // OpenCV's energy carries a factor 1/2 on every term (`alpha / 2`, `delta / 2`, `gamma / 2`)
    // but not on the `zeta^2` regulariser of the diagonal.
    let (alpha2, delta2, gamma2) = (p.alpha / 2.0, p.delta / 2.0, p.gamma / 2.0);
    let (w, h) = (l0.w, l0.h);
    let i1w = warped_by_flow(l1, u, v);
    let rb = RedBlack::new(w, h);
    let arch = pulp::Arch::new();
    // Per colour, zero in the padding (every weight that reads the padding is zero too): the
    // derivatives [Ix, Iy, Iz, Ixx, Ixy, Iyy, Ixz, Iyz] and their gradient-constancy products
    // in rows of planes, and the base flow.
    let RefinementInputs {
        derivs,
        base_u,
        base_v,
    } = refinement_inputs(&arch, &rb, &l0.image_f, &i1w, u, v);
    let len = rb.len();
    let zeros = || [Scratch::zeros(len), Scratch::zeros(len)];
    let (mut du, mut dv) = (zeros(), zeros());
    let (mut wr, mut wd) = (zeros(), zeros());
    // Every cell the sweeps read (cells 1..=n of rows 1..=h) is written by the system pass
    // before it is read, and nothing reads the padding, so no zeroing.
    let mut consts = [Scratch::overwritten(5 * len), Scratch::overwritten(5 * len)];
    let l = rb.stride;
    let task = rows_per_task(w, h);
    for _ in 0..p.variational_refinement_iterations {
        // Robust smoothness weights from forward differences of the full flow u + du, as the
        // right and down edge weights of each pixel.
        // One task and one `pulp` dispatch per `task` rows (per row, they cost about as much
        // as a short row's work), both colours of those rows in the same task: one fork-join,
        // and rayon's splitting then tends to hand each thread the same rows in every pass of the
        // iteration (the sweeps split rows alike), which it finds in its own cache. Chaining
        // the colours instead gave one colour to each thread here and the other to the
        // sweeps: 2 threads at 1280x720 took 8-9% longer.
        let [wr0, wr1] = &mut wr;
        let [wd0, wd1] = &mut wd;
        let rows = l..l * (h + 1);
        colour_chunks(0, &mut wr0[rows.clone()], l * task)
            .zip(colour_chunks(0, &mut wd0[rows.clone()], l * task))
            .zip(
                colour_chunks(1, &mut wr1[rows.clone()], l * task).zip(colour_chunks(
                    1,
                    &mut wd1[rows],
                    l * task,
                )),
            )
            .for_each(|(first, second)| {
                for ((c, t, rrs), (_, _, rds)) in [first, second] {
                    arch.dispatch(SmoothnessTask {
                        rb: &rb,
                        base: [&base_u, &base_v],
                        inc: [&du, &dv],
                        c,
                        first_row: 1 + t * task,
                        alpha2,
                        eps_sq,
                        wr: rrs,
                        wd: rds,
                    });
                }
            });
        // Data term linearised about the current increment, plus the smoothness of the base
        // flow, folded into constants: [b1, b2, a12, 1 / (a11 + sum w), 1 / (a22 + sum w)];
        // both colours of the same rows in one task, as above.
        let [k0, k1] = &mut consts;
        let rows = 5 * l..5 * l * (h + 1);
        colour_chunks(0, &mut k0[rows.clone()], 5 * l * task)
            .zip(colour_chunks(1, &mut k1[rows], 5 * l * task))
            .for_each(|(first, second)| {
                for (c, t, blocks) in [first, second] {
                    arch.dispatch(SystemTask {
                        rb: &rb,
                        derivs: &derivs[c],
                        inc: [&du, &dv],
                        edges: [&wr, &wd],
                        base: [&base_u, &base_v],
                        c,
                        first_row: 1 + t * task,
                        weights: [delta2, gamma2, eps_sq],
                        blocks,
                    });
                }
            });
        red_black_sor(
            &arch,
            &rb,
            &SorPlanes {
                wr: &wr,
                wd: &wd,
                consts: &consts,
            },
            [&mut du, &mut dv],
            SOR_ITERATIONS,
            OMEGA,
        );
    }
    rayon::join(|| rb.add_merged(&du, u), || rb.add_merged(&dv, v));
}

/// `plane` in chunks of `chunk` values, each with colour `c` and its index: the tasks of one
/// colour, to zip with the other colour's into one parallel pass.
fn colour_chunks(
    c: usize,
    plane: &mut [f32],
    chunk: usize,
) -> impl IndexedParallelIterator<Item = (usize, usize, &mut [f32])> {
    plane
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .map(move |(t, x)| (c, t, x))
}

/// The refinement's per-scale inputs on the red-black split (see [`refinement_inputs`]).
struct RefinementInputs {
    /// Per colour, rows of [`DERIV_PLANES`] planes (plane `k` of padded row `r` at
    /// `(DERIV_PLANES r + k) * stride`): the derivatives `[Ix, Iy, Iz, Ixx, Ixy, Iyy, Ixz, Iyz]`
    /// and the five [`gradient_constancy_products`]. One stream per colour instead of thirteen:
    /// the system's row kernel reads some thirty rows at once, more than the hardware
    /// prefetchers follow.
    derivs: [Scratch; 2],
    /// The base flow, per colour.
    base_u: [Scratch; 2],
    base_v: [Scratch; 2],
}

/// The derivatives of the first frame `i0` and the warped second frame `i1w`, their
/// gradient-constancy products and the base flow (u, v), split into colours, in one row-local
/// pass: each row's derivatives are computed from the (at most five) image rows around it into
/// row buffers and written straight into the split planes, instead of a dozen full-plane
/// passes and their split passes. The operations are those of `central_diff`, the
/// element-wise means and differences, [`products_of`] and `RedBlack::split_from`, so the
/// values are the same bits (a test checks that).
#[inline(never)] // a phase of its own in profiles
fn refinement_inputs(
    arch: &pulp::Arch,
    rb: &RedBlack,
    i0: &[f32],
    i1w: &[f32],
    u: &[f32],
    v: &[f32],
) -> RefinementInputs {
    let (h, l, len) = (rb.h, rb.stride, rb.len());
    let task = rows_per_task(rb.w, rb.h);
    // The two colours' derivative rows, then the base u and v per colour.
    let mut planes: Vec<Scratch> = [DERIV_PLANES, DERIV_PLANES, 1, 1, 1, 1]
        .map(|k| Scratch::overwritten(k * len))
        .into();
    let mut per_task: Vec<Vec<&mut [f32]>> = (0..h.div_ceil(task))
        .map(|_| Vec::with_capacity(planes.len()))
        .collect();
    for plane in &mut planes {
        // Padded rows of `k` planes.
        let row = l * (plane.len() / len);
        let (top, rest) = plane.split_at_mut(row);
        let (rows, bottom) = rest.split_at_mut(row * h);
        top.fill(0.0);
        bottom.fill(0.0);
        for (outs, chunk) in per_task.iter_mut().zip(rows.chunks_mut(row * task)) {
            outs.push(chunk);
        }
    }
    per_task.into_par_iter().enumerate().for_each(|(t, mut outs)| {
        arch.dispatch(InputsTask {
            rb,
            images: [i0, i1w],
            flow: [u, v],
            first_row: t * task,
            outs: &mut outs,
        });
    });
    let mut planes = planes.into_iter();
    let mut next = || planes.next().unwrap_or_default();
    let derivs = [next(), next()];
    let (base_u, base_v) = ([next(), next()], [next(), next()]);
    RefinementInputs {
        derivs,
        base_u,
        base_v,
    }
}

/// The planes of a row of [`RefinementInputs::derivs`]: 8 derivatives and 5 products.
const DERIV_PLANES: usize = 13;

/// Image rows `first_row..` of [`refinement_inputs`]; `outs` holds the padded rows
/// `first_row + 1..` of this task: per colour its derivative rows, then the base u and v per
/// colour.
struct InputsTask<'a, 'b> {
    rb: &'a RedBlack,
    images: [&'a [f32]; 2],
    flow: [&'a [f32]; 2],
    first_row: usize,
    outs: &'a mut [&'b mut [f32]],
}

impl pulp::WithSimd for InputsTask<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            rb,
            images: [i0, i1w],
            flow: [u, v],
            first_row,
            outs,
        } = self;
        let (w, h, l) = (rb.w, rb.h, rb.stride);
        let rows = outs.get(2).map_or(0, |o| o.len() / l);
        // Row buffers: the gradients of the row and of its two neighbours, the temporaries of
        // the neighbours' gradients, then the eight derivatives and the five products.
        let mut buf = Scratch::overwritten(27 * w);
        let mut bufs = buf.chunks_exact_mut(w.max(1));
        let mut next = || bufs.next().unwrap_or_default();
        let (i0x, i1x, i0y, i1y) = (next(), next(), next(), next());
        let (t0x, t1x, t0y, t1y) = (next(), next(), next(), next());
        let (ix_up, iy_up, ix_down, iy_down) = (next(), next(), next(), next());
        let derivs: [&mut [f32]; 8] = [(); 8].map(|()| next());
        let [ix, iy, iz, ixx, ixy, iyy, ixz, iyz] = derivs;
        let [p0, p1, p2, p3, p4]: [&mut [f32]; 5] = [(); 5].map(|()| next());
        fn row_of(plane: &[f32], w: usize, y: usize) -> &[f32] {
            &plane[y * w..(y + 1) * w]
        }
        for r in 0..rows {
            let y = first_row + r;
            let (down, up) = ((y + 1).min(h - 1), y.saturating_sub(1));
            let gradients = |y: usize, gx0: &mut [f32], gx1: &mut [f32], gy0: &mut [f32], gy1: &mut [f32]| {
                let (down, up) = ((y + 1).min(h - 1), y.saturating_sub(1));
                diff_x_row(row_of(i0, w, y), gx0);
                diff_x_row(row_of(i1w, w, y), gx1);
                diff_rows(row_of(i0, w, down), row_of(i0, w, up), gy0);
                diff_rows(row_of(i1w, w, down), row_of(i1w, w, up), gy1);
            };
            gradients(y, i0x, i1x, i0y, i1y);
            mean_rows(i0x, i1x, ix);
            mean_rows(i0y, i1y, iy);
            gradients(up, t0x, t1x, t0y, t1y);
            mean_rows(t0x, t1x, ix_up);
            mean_rows(t0y, t1y, iy_up);
            gradients(down, t0x, t1x, t0y, t1y);
            mean_rows(t0x, t1x, ix_down);
            mean_rows(t0y, t1y, iy_down);
            diff_rows(row_of(i1w, w, y), row_of(i0, w, y), iz);
            diff_x_row(ix, ixx);
            diff_rows(ix_down, ix_up, ixy);
            diff_rows(iy_down, iy_up, iyy);
            diff_rows(i1x, i0x, ixz);
            diff_rows(i1y, i0y, iyz);
            products_of([&*ixx, &*ixy, &*iyy, &*ixz, &*iyz], p0, p1, p2, p3, p4);
            let full: [&[f32]; 15] = [
                &*ix,
                &*iy,
                &*iz,
                &*ixx,
                &*ixy,
                &*iyy,
                &*ixz,
                &*iyz,
                &*p0,
                &*p1,
                &*p2,
                &*p3,
                &*p4,
                row_of(u, w, y),
                row_of(v, w, y),
            ];
            for c in 0..2 {
                let (p, n) = rb.row_span(y, c);
                let block = &mut outs[c][DERIV_PLANES * l * r..DERIV_PLANES * l * (r + 1)];
                for (src, dst) in full.iter().zip(block.chunks_exact_mut(l)) {
                    split_row(src, p, n, dst);
                }
                for (k, src) in full[DERIV_PLANES..].iter().enumerate() {
                    split_row(src, p, n, &mut outs[2 + 2 * k + c][r * l..(r + 1) * l]);
                }
            }
        }
    }
}

/// One row of `central_diff` along x (`out` as long as `src`).
#[inline(always)]
fn diff_x_row(src: &[f32], out: &mut [f32]) {
    let w = src.len();
    let out = &mut out[..w];
    // Interior by slices (vectorises), then the two replicated edges.
    if w > 2 {
        for ((o, a), b) in out[1..w - 1].iter_mut().zip(&src[2..]).zip(&src[..w - 2]) {
            *o = a - b;
        }
    }
    out[0] = src[1.min(w - 1)] - src[0];
    out[w - 1] = src[w - 1] - src[(w - 1).saturating_sub(1)];
}

/// `a - b` element by element.
#[inline(always)]
fn diff_rows(a: &[f32], b: &[f32], out: &mut [f32]) {
    for ((o, a), b) in out.iter_mut().zip(a).zip(b) {
        *o = a - b;
    }
}

/// `0.5 * (a + b)` element by element.
#[inline(always)]
fn mean_rows(a: &[f32], b: &[f32], out: &mut [f32]) {
    for ((o, a), b) in out.iter_mut().zip(a).zip(b) {
        *o = 0.5 * (a + b);
    }
}

/// Colour cells `1..=n` of a padded split row `dst` from an image row whose colour starts at
/// column `p`, zeros in the row's padding (`RedBlack::split_from`'s row).
#[inline(always)]
fn split_row(src: &[f32], p: usize, n: usize, dst: &mut [f32]) {
    dst[0] = 0.0;
    if n > 0 {
        let src = &src[p..][..2 * n - 1];
        // Every other value: pairs (the first of each) and the last one alone, so the loop is
        // a vectorisable de-interleave.
        for (o, pair) in dst[1..n].iter_mut().zip(src.chunks_exact(2)) {
            *o = pair[0];
        }
        dst[n] = src[2 * n - 2];
    }
    dst[n + 1..].fill(0.0);
}

// The refinement's row kernels as [`pulp::WithSimd`] operations. Structs with
// `#[inline(always)]` methods, not closures: a closure's body is not reliably inlined into
// pulp's `#[target_feature]` function, and then runs as baseline SSE2 code.

/// The smoothness weights (right and down edges) of one task's rows of colour `c`, padded rows
/// `first_row..`, from the base flow and its increment ([`SmoothnessRow`]).
struct SmoothnessTask<'a> {
    rb: &'a RedBlack,
    /// `[u, v]`, each per colour.
    base: [&'a [Scratch; 2]; 2],
    inc: [&'a [Scratch; 2]; 2],
    c: usize,
    first_row: usize,
    alpha2: f32,
    eps_sq: f32,
    wr: &'a mut [f32],
    wd: &'a mut [f32],
}

impl pulp::WithSimd for SmoothnessTask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let Self {
            rb,
            base: [base_u, base_v],
            inc: [du, dv],
            c,
            first_row,
            alpha2,
            eps_sq,
            wr,
            wd,
        } = self;
        let l = rb.stride;
        for (r, (rr, rd)) in wr.chunks_exact_mut(l).zip(wd.chunks_exact_mut(l)).enumerate() {
            let py = first_row + r;
            let y = py - 1;
            let (pp, n) = rb.row_span(y, c);
            let cells = Cells { stride: l, n };
            // Centre, right and down neighbours: base and increment.
            let row = SmoothnessRow {
                u: cells.centre_right_down(base_u, du, c, pp, py),
                v: cells.centre_right_down(base_v, dv, c, pp, py),
                alpha2,
                eps_sq,
            };
            let (rr, rd) = (&mut rr[1..=n], &mut rd[1..=n]);
            if n < S::F32_LANES {
                row.weights(rr, rd);
            } else {
                row.weights_simd(simd, rr, rd);
            }
            row.edges(y + 1 == rb.h, n > 0 && 2 * (n - 1) + pp == rb.w - 1, rr, rd);
        }
    }
}

/// The system constants ([`SystemRow::constants`]) of one task's rows of colour `c`, padded
/// rows `first_row..`, into `blocks` (rows of five planes).
struct SystemTask<'a> {
    rb: &'a RedBlack,
    /// Colour `c`'s derivatives and products ([`RefinementInputs::derivs`]).
    derivs: &'a [f32],
    /// `[du, dv]`, `[wr, wd]` and `[u, v]` (the base flow), each per colour.
    inc: [&'a [Scratch; 2]; 2],
    edges: [&'a [Scratch; 2]; 2],
    base: [&'a [Scratch; 2]; 2],
    c: usize,
    first_row: usize,
    weights: [f32; 3],
    blocks: &'a mut [f32],
}

impl pulp::WithSimd for SystemTask<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let Self {
            rb,
            derivs,
            inc: [du, dv],
            edges: [wr, wd],
            base: [base_u, base_v],
            c,
            first_row,
            weights,
            blocks,
        } = self;
        let (l, o) = (rb.stride, 1 - c);
        for (r, block) in blocks.chunks_exact_mut(5 * l).enumerate() {
            let py = first_row + r;
            let (pp, n) = rb.row_span(py - 1, c);
            let cells = Cells { stride: l, n };
            let d = |k: usize| &derivs[(DERIV_PLANES * py + k) * l + 1..][..n];
            let row = SystemRow {
                g: [d(0), d(1), d(2)],
                hh: [d(3), d(4), d(5), d(6), d(7)],
                products: [d(8), d(9), d(10), d(11), d(12)],
                du: cells.of(&du[c], py, 1),
                dv: cells.of(&dv[c], py, 1),
                edges: [
                    cells.of(&wr[c], py, 1),
                    cells.of(&wr[o], py, pp),
                    cells.of(&wd[c], py, 1),
                    cells.of(&wd[o], py - 1, 1),
                ],
                u: cells.neighbours(base_u, c, pp, py),
                v: cells.neighbours(base_v, c, pp, py),
                weights,
            };
            let [b1, b2, a12, i11, i22] = five_planes(block, l, n);
            if n < S::F32_LANES {
                row.constants(b1, b2, a12, i11, i22);
            } else {
                row.constants_simd(simd, [b1, b2, a12, i11, i22]);
            }
        }
    }
}

/// [`blend_rows`] of one output row of [`upsample_to_field`].
struct BlendRows<'a> {
    rows: [&'a [f32]; 4],
    fy: f32,
    factor: f32,
    ru: &'a mut [f32],
    rv: &'a mut [f32],
    rk: &'a mut [bool],
}

impl pulp::WithSimd for BlendRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        blend_rows(self.rows, self.fy, self.factor, self.ru, self.rv, self.rk);
    }
}

/// The smoothness weight `alpha / 2 / Psi'` of one pixel from its flow's forward differences.
#[inline(always)]
fn smoothness_weight(alpha2: f32, eps_sq: f32, ux: f32, uy: f32, vx: f32, vy: f32) -> f32 {
    alpha2 / (ux * ux + uy * uy + vx * vx + vy * vy + eps_sq).sqrt()
}

/// One colour row's inputs for the smoothness weights: per flow component, (base, increment)
/// at the pixel, its right neighbour and its lower neighbour (other colour, same length).
struct SmoothnessRow<'a> {
    u: [(&'a [f32], &'a [f32]); 3],
    v: [(&'a [f32], &'a [f32]); 3],
    alpha2: f32,
    eps_sq: f32,
}

impl SmoothnessRow<'_> {
    /// Every cell as an interior pixel (the edges are fixed by [`Self::edges`]).
    #[inline(always)]
    fn weights(&self, wr: &mut [f32], wd: &mut [f32]) {
        let n = wr.len();
        let [(uc, duc), (ur, dur), (ud, dud)] = self.u.map(|(b, d)| (&b[..n], &d[..n]));
        let [(vc, dvc), (vr, dvr), (vd, dvd)] = self.v.map(|(b, d)| (&b[..n], &d[..n]));
        let wd = &mut wd[..n];
        for j in 0..n {
            let (fu, fv) = (uc[j] + duc[j], vc[j] + dvc[j]);
            let (ux, vx) = ((ur[j] + dur[j]) - fu, (vr[j] + dvr[j]) - fv);
            let (uy, vy) = ((ud[j] + dud[j]) - fu, (vd[j] + dvd[j]) - fv);
            let weight = smoothness_weight(self.alpha2, self.eps_sq, ux, uy, vx, vy);
            wr[j] = weight;
            wd[j] = weight;
        }
    }

    /// [`Self::weights`] in explicit SIMD vectors, for rows of at least one vector: whole
    /// vectors, then one vector ending at the last cell, overlapping (the outputs are not
    /// inputs, so the shared cells get the same values again). Same operations in the same
    /// order, so the same bits.
    #[inline(always)]
    fn weights_simd<S: pulp::Simd>(&self, simd: S, wr: &mut [f32], wd: &mut [f32]) {
        let (n, lanes) = (wr.len(), S::F32_LANES);
        debug_assert!(n >= lanes);
        let whole = n / lanes;
        self.weight_vectors(simd, 0, whole, wr, wd);
        if whole * lanes < n {
            self.weight_vectors(simd, n - lanes, 1, wr, wd);
        }
    }

    /// [`Self::weights_simd`] on `count` vectors from cell `from`.
    #[inline(always)]
    fn weight_vectors<S: pulp::Simd>(
        &self,
        simd: S,
        from: usize,
        count: usize,
        wr: &mut [f32],
        wd: &mut [f32],
    ) {
        let end = from + count * S::F32_LANES;
        let v = |s| simd_cells::<S>(s, from, end, count);
        // Element by element, not `array::map`: its closure is not inlined here.
        let [(uc, duc), (ur, dur), (ud, dud)] = self.u;
        let (uc, duc, ur, dur, ud, dud) = (v(uc), v(duc), v(ur), v(dur), v(ud), v(dud));
        let [(vc, dvc), (vr, dvr), (vd, dvd)] = self.v;
        let (vc, dvc, vr, dvr, vd, dvd) = (v(vc), v(dvc), v(vr), v(dvr), v(vd), v(dvd));
        let wr = simd_cells_mut::<S>(wr, from, end, count);
        let wd = simd_cells_mut::<S>(wd, from, end, count);
        let (add, sub, mul) = (
            |a, b| simd.add_f32s(a, b),
            |a, b| simd.sub_f32s(a, b),
            |a, b| simd.mul_f32s(a, b),
        );
        let (alpha2, eps_sq) = (simd.splat_f32s(self.alpha2), simd.splat_f32s(self.eps_sq));
        for j in 0..count {
            let (fu, fv) = (add(uc[j], duc[j]), add(vc[j], dvc[j]));
            let (ux, vx) = (sub(add(ur[j], dur[j]), fu), sub(add(vr[j], dvr[j]), fv));
            let (uy, vy) = (sub(add(ud[j], dud[j]), fu), sub(add(vd[j], dvd[j]), fv));
            // smoothness_weight
            let sq = add(
                add(add(add(mul(ux, ux), mul(uy, uy)), mul(vx, vx)), mul(vy, vy)),
                eps_sq,
            );
            let weight = simd.div_f32s(alpha2, simd.sqrt_f32s(sq));
            wr[j] = weight;
            wd[j] = weight;
        }
    }

    /// The image's last row and column: the differences that leave the image are zero
    /// (OpenCV's replicated border), and so are the weights of the edges that leave it.
    fn edges(&self, last_row: bool, last_col: bool, wr: &mut [f32], wd: &mut [f32]) {
        let n = wr.len();
        let diffs = |j: usize| {
            let [(uc, duc), (ur, dur), (ud, dud)] = self.u;
            let [(vc, dvc), (vr, dvr), (vd, dvd)] = self.v;
            let (fu, fv) = (uc[j] + duc[j], vc[j] + dvc[j]);
            let x_out = last_col && j + 1 == n;
            let (ux, vx) = if x_out {
                (0.0, 0.0)
            } else {
                ((ur[j] + dur[j]) - fu, (vr[j] + dvr[j]) - fv)
            };
            let (uy, vy) = if last_row {
                (0.0, 0.0)
            } else {
                ((ud[j] + dud[j]) - fu, (vd[j] + dvd[j]) - fv)
            };
            smoothness_weight(self.alpha2, self.eps_sq, ux, uy, vx, vy)
        };
        if last_row {
            for j in 0..n {
                wr[j] = diffs(j);
                wd[j] = 0.0;
            }
        }
        if last_col {
            let j = n - 1;
            if !last_row {
                wd[j] = diffs(j);
            }
            wr[j] = 0.0;
        }
    }
}

/// The five constant planes of one colour row in a block of `5 * stride` (plane `k` at
/// `k * stride`), cells `1..=n`.
#[inline(always)]
fn five_planes(block: &mut [f32], stride: usize, n: usize) -> [&mut [f32]; 5] {
    let (p0, rest) = block.split_at_mut(stride);
    let (p1, rest) = rest.split_at_mut(stride);
    let (p2, rest) = rest.split_at_mut(stride);
    let (p3, p4) = rest.split_at_mut(stride);
    [
        &mut p0[1..=n],
        &mut p1[1..=n],
        &mut p2[1..=n],
        &mut p3[1..=n],
        &mut p4[1..=n],
    ]
}

/// One colour row's inputs for the linear system: the derivatives and their
/// [`gradient_constancy_products`], the increments, the edge
/// weights (right, left, down, up) and the base flow (centre, right, left, down, up).
struct SystemRow<'a> {
    g: [&'a [f32]; 3],
    hh: [&'a [f32]; 5],
    products: [&'a [f32]; 5],
    du: &'a [f32],
    dv: &'a [f32],
    edges: [&'a [f32]; 4],
    u: [&'a [f32]; 5],
    v: [&'a [f32]; 5],
    weights: [f32; 3],
}

impl SystemRow<'_> {
    /// The outputs are separate arguments (not an array) so that the compiler knows they do
    /// not alias the inputs, which lets the loop vectorise.
    #[inline(always)]
    fn constants(&self, b1: &mut [f32], b2: &mut [f32], a12: &mut [f32], i11: &mut [f32], i22: &mut [f32]) {
        let n = b1.len();
        let (b2, a12, i11, i22) = (&mut b2[..n], &mut a12[..n], &mut i11[..n], &mut i22[..n]);
        let [gx, gy, gz] = self.g.map(|s| &s[..n]);
        let [xx, xy, yy, xz, yz] = self.hh.map(|s| &s[..n]);
        let [p0, p1, p2, p3, p4] = self.products.map(|s| &s[..n]);
        let [er, el, ed, eu] = self.edges.map(|s| &s[..n]);
        let [uc, ur, ul, ud, uu] = self.u.map(|s| &s[..n]);
        let [vc, vr, vl, vd, vu] = self.v.map(|s| &s[..n]);
        let (dus, dvs) = (&self.du[..n], &self.dv[..n]);
        for x in 0..n {
            let m = data_terms(
                [gx[x], gy[x], gz[x]],
                [xx[x], xy[x], yy[x], xz[x], yz[x]],
                [p0[x], p1[x], p2[x], p3[x], p4[x]],
                dus[x],
                dvs[x],
                self.weights,
            );
            // Right, left, down, up; an edge that leaves the image has weight zero.
            let sw = ((er[x] + el[x]) + ed[x]) + eu[x];
            let bu = m[3]
                + er[x] * (ur[x] - uc[x])
                + el[x] * (ul[x] - uc[x])
                + ed[x] * (ud[x] - uc[x])
                + eu[x] * (uu[x] - uc[x]);
            let bv = m[4]
                + er[x] * (vr[x] - vc[x])
                + el[x] * (vl[x] - vc[x])
                + ed[x] * (vd[x] - vc[x])
                + eu[x] * (vu[x] - vc[x]);
            b1[x] = bu;
            b2[x] = bv;
            a12[x] = m[1];
            i11[x] = 1.0 / (m[0] + sw);
            i22[x] = 1.0 / (m[2] + sw);
        }
    }

    /// [`Self::constants`] in explicit SIMD vectors, for rows of at least one vector: whole
    /// vectors from the start, then one vector ending at the last cell, which overlaps the
    /// previous one and rewrites its cells with the same values (the outputs are not inputs).
    /// The compiler's own vectorised loop has a scalar tail of up to a vector and a half, with
    /// eight divisions and two square roots a cell, and runtime alias checks of its 35 slices
    /// on every row; rows here are 20 to 160 cells. The operations are those of
    /// [`data_terms`] and [`Self::constants`] in the same order, without fused multiply-adds
    /// (negation by the sign bit), so the result is the same bit for bit.
    #[inline(always)]
    fn constants_simd<S: pulp::Simd>(&self, simd: S, out: [&mut [f32]; 5]) {
        let lanes = S::F32_LANES;
        let n = out[0].len();
        debug_assert!(n >= lanes);
        let [b1, b2, a12, i11, i22] = out;
        let whole = n / lanes;
        self.constants_vectors(simd, 0, whole, [b1, b2, a12, i11, i22]);
        if whole * lanes < n {
            self.constants_vectors(simd, n - lanes, 1, [b1, b2, a12, i11, i22]);
        }
    }

    /// [`Self::constants_simd`] on `count` vectors from cell `from`.
    #[inline(always)]
    fn constants_vectors<S: pulp::Simd>(&self, simd: S, from: usize, count: usize, out: [&mut [f32]; 5]) {
        let end = from + count * S::F32_LANES;
        let v = |s| simd_cells::<S>(s, from, end, count);
        // Element by element, not `array::map`: its closure is not inlined here.
        let [gx, gy, gz] = self.g;
        let (gx, gy, gz) = (v(gx), v(gy), v(gz));
        let [xx, xy, yy, xz, yz] = self.hh;
        let (xx, xy, yy, xz, yz) = (v(xx), v(xy), v(yy), v(xz), v(yz));
        let [p0, p1, p2, p3, p4] = self.products;
        let (p0, p1, p2, p3, p4) = (v(p0), v(p1), v(p2), v(p3), v(p4));
        let [er, el, ed, eu] = self.edges;
        let (er, el, ed, eu) = (v(er), v(el), v(ed), v(eu));
        let [uc, ur, ul, ud, uu] = self.u;
        let (uc, ur, ul, ud, uu) = (v(uc), v(ur), v(ul), v(ud), v(uu));
        let [vc, vr, vl, vd, vu] = self.v;
        let (vc, vr, vl, vd, vu) = (v(vc), v(vr), v(vl), v(vd), v(vu));
        let (dus, dvs) = (v(self.du), v(self.dv));
        let [b1, b2, a12, i11, i22] = out;
        let o = |o| simd_cells_mut::<S>(o, from, end, count);
        let (b1, b2, a12, i11, i22) = (o(b1), o(b2), o(a12), o(i11), o(i22));
        let (add, sub, mul, div) = (
            |a, b| simd.add_f32s(a, b),
            |a, b| simd.sub_f32s(a, b),
            |a, b| simd.mul_f32s(a, b),
            |a, b| simd.div_f32s(a, b),
        );
        let [delta2, gamma2, eps_sq] = self.weights;
        let (delta2, gamma2, eps_sq) = (
            simd.splat_f32s(delta2),
            simd.splat_f32s(gamma2),
            simd.splat_f32s(eps_sq),
        );
        let (zeta_sq, one) = (simd.splat_f32s(ZETA_SQ), simd.splat_f32s(1.0));
        for j in 0..count {
            // data_terms: the colour-constancy term.
            let (gx, gy, gz, duk, dvk) = (gx[j], gy[j], gz[j], dus[j], dvs[j]);
            let norm = add(add(mul(gx, gx), mul(gy, gy)), zeta_sq);
            let r = add(add(gz, mul(gx, duk)), mul(gy, dvk));
            let wc = div(
                div(delta2, simd.sqrt_f32s(add(div(mul(r, r), norm), eps_sq))),
                norm,
            );
            let neg_wc = simd.neg_f32s(wc);
            let m0 = add(mul(mul(wc, gx), gx), zeta_sq);
            let m1 = mul(mul(wc, gx), gy);
            let m2 = add(mul(mul(wc, gy), gy), zeta_sq);
            let m3 = mul(mul(neg_wc, gz), gx);
            let m4 = mul(mul(neg_wc, gz), gy);
            // The gradient-constancy term.
            let (xx, xy, yy, xz, yz) = (xx[j], xy[j], yy[j], xz[j], yz[j]);
            let n1 = add(add(mul(xx, xx), mul(xy, xy)), zeta_sq);
            let n2 = add(add(mul(yy, yy), mul(xy, xy)), zeta_sq);
            let rx = add(add(xz, mul(xx, duk)), mul(xy, dvk));
            let ry = add(add(yz, mul(xy, duk)), mul(yy, dvk));
            let wg = div(
                gamma2,
                simd.sqrt_f32s(add(add(div(mul(rx, rx), n1), div(mul(ry, ry), n2)), eps_sq)),
            );
            let m0 = add(m0, mul(wg, p0[j]));
            let m1 = add(m1, mul(wg, p1[j]));
            let m2 = add(m2, mul(wg, p2[j]));
            let m3 = sub(m3, mul(wg, p3[j]));
            let m4 = sub(m4, mul(wg, p4[j]));
            // The smoothness of the base flow.
            let (er, el, ed, eu) = (er[j], el[j], ed[j], eu[j]);
            let sw = add(add(add(er, el), ed), eu);
            let uc = uc[j];
            let bu = add(
                add(
                    add(add(m3, mul(er, sub(ur[j], uc))), mul(el, sub(ul[j], uc))),
                    mul(ed, sub(ud[j], uc)),
                ),
                mul(eu, sub(uu[j], uc)),
            );
            let vc = vc[j];
            let bv = add(
                add(
                    add(add(m4, mul(er, sub(vr[j], vc))), mul(el, sub(vl[j], vc))),
                    mul(ed, sub(vd[j], vc)),
                ),
                mul(eu, sub(vu[j], vc)),
            );
            b1[j] = bu;
            b2[j] = bv;
            a12[j] = m1;
            i11[j] = div(one, add(m0, sw));
            i22[j] = div(one, add(m2, sw));
        }
    }
}

/// Cells `from..end` of `s` as `count` SIMD vectors.
#[inline(always)]
fn simd_cells<S: pulp::Simd>(s: &[f32], from: usize, end: usize, count: usize) -> &[S::f32s] {
    &S::as_simd_f32s(&s[from..end]).0[..count]
}

/// [`simd_cells`] for writing.
#[inline(always)]
fn simd_cells_mut<S: pulp::Simd>(s: &mut [f32], from: usize, end: usize, count: usize) -> &mut [S::f32s] {
    &mut S::as_mut_simd_f32s(&mut s[from..end]).0[..count]
}

/// One fixed-point iteration's linear system in the padded layout (`(y + 1) * (w + 2) + x + 1`),
/// as `red_black_sor_reference` reads it: `wr`, `wd` the right and down edge weights (zero on
/// and beyond the image edge), `rhs` per pixel `[b1, b2, a12, 1 / a11, 1 / a22]` (diagonals with
/// the smoothness weights folded in).
#[cfg(test)]
struct SorSystem<'a> {
    w: usize,
    h: usize,
    wr: &'a [f32],
    wd: &'a [f32],
    rhs: &'a [[f32; 5]],
}

/// The same system on the red-black split, per colour: the edge weights, and the constants as
/// rows of five planes (plane `k` of padded row `r` at `(5 r + k) * stride`).
struct SorPlanes<'a> {
    wr: &'a [Scratch; 2],
    wd: &'a [Scratch; 2],
    consts: &'a [Scratch; 2],
}

/// The red-black split of a `w x h` plane (OpenCV's `RedBlackBuffer`): colour `c` holds the
/// pixels with `(x + y + c)` even, row by row, `x = 2 j + (y + c) % 2`, in rows of `stride`
/// with one zero cell and one zero row on every side. A pixel's four neighbours are then the
/// other colour's cells `j + p - 1`, `j + p` of its row and `j` of the rows above and below
/// (`p = (y + c) % 2`): contiguous slices, so the sweep vectorises.
struct RedBlack {
    w: usize,
    h: usize,
    stride: usize,
}

impl RedBlack {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            stride: w.div_ceil(2) + 2,
        }
    }

    /// The length of one colour's plane.
    fn len(&self) -> usize {
        self.stride * (self.h + 2)
    }

    /// The first column of colour `c` in row `y`, and the colour's cell count there.
    fn row_span(&self, y: usize, c: usize) -> (usize, usize) {
        let p = (y + c) % 2;
        (p, (self.w + 1 - p.min(self.w)) / 2)
    }

    /// Colour `c` of a plane whose pixel (x, y) is at `offset + y * row + x`, zero-padded.
    #[cfg(test)]
    fn split_from(&self, c: usize, src: &[f32], row: usize, offset: usize) -> Scratch {
        // Every cell is written (the padding as zeros), so a reused buffer needs no clearing.
        let mut out = Scratch::overwritten(self.len());
        let l = self.stride;
        let h = self.h;
        out[..l].fill(0.0);
        out[(h + 1) * l..].fill(0.0);
        out[l..(h + 1) * l]
            .par_chunks_mut(l)
            .enumerate()
            .with_min_len(rows_per_task(self.w, self.h))
            .for_each(|(y, dst)| {
                let (p, n) = self.row_span(y, c);
                split_row(&src[offset + y * row..], p, n, dst);
            });
        out
    }

    /// Both colours of an unpadded plane (`y * w + x`).
    #[cfg(test)]
    fn split_plain(&self, plane: &[f32]) -> [Scratch; 2] {
        [0, 1].map(|c| self.split_from(c, plane, self.w, 0))
    }

    /// Both colours, added to an unpadded plane (`out += merged`).
    fn add_merged(&self, split: &[Scratch; 2], out: &mut [f32]) {
        out.par_chunks_mut(self.w)
            .enumerate()
            .with_min_len(rows_per_task(self.w, self.h))
            .for_each(|(y, row)| {
                for (c, plane) in split.iter().enumerate() {
                    let (p, n) = self.row_span(y, c);
                    let cells = &plane[(y + 1) * self.stride + 1..][..n];
                    for (o, v) in row[p..].iter_mut().step_by(2).zip(cells) {
                        *o += *v;
                    }
                }
            });
    }

    /// Both colours back into an unpadded plane (the two colours cover every pixel).
    #[cfg(test)]
    fn merge_plain(&self, split: &[Scratch; 2], out: &mut [f32]) {
        out.fill(0.0);
        self.add_merged(split, out);
    }

    /// Colour `c` of the five planes of `rhs` (unpadded, `y * w + x`), as rows of five planes
    /// each: plane `k` of padded row `r` starts at `(5 r + k) * stride`.
    #[cfg(test)]
    fn split_rhs(&self, c: usize, rhs: &[[f32; 5]]) -> Vec<f32> {
        let l = self.stride;
        let mut out = vec![0f32; 5 * self.len()];
        for y in 0..self.h {
            let (p, n) = self.row_span(y, c);
            for j in 0..n {
                for (k, &x) in rhs[y * self.w + 2 * j + p].iter().enumerate() {
                    out[(5 * (y + 1) + k) * l + 1 + j] = x;
                }
            }
        }
        out
    }
}

/// `iterations` red-black SOR sweeps with relaxation `omega` of the refinement's system, on
/// the split increments `[du, dv]`, in place. Red (`x + y` even) first, then black; each new
/// `du` is used at once by its `dv`, as OpenCV's `RedBlackSOR_ParBody`. Rows run in parallel
/// (a colour reads only the other one), so the result does not depend on the thread count, and
/// it equals `red_black_sor_reference` bit for bit.
#[inline(never)] // a phase of its own in profiles
fn red_black_sor(
    arch: &pulp::Arch,
    rb: &RedBlack,
    sys: &SorPlanes<'_>,
    [u, v]: [&mut [Scratch; 2]; 2],
    iterations: usize,
    omega: f32,
) {
    let l = rb.stride;
    let rows = rows_per_task(rb.w, rb.h);
    let interior = l..l * (rb.h + 1);
    for _ in 0..iterations {
        for c in 0..2 {
            let o = 1 - c;
            let (cur_u, other_u) = split_pair(u, c);
            let (cur_v, other_v) = split_pair(v, c);
            let colour = SweepColour {
                rb,
                c,
                // Right, left, down, up.
                edge_planes: [&sys.wr[c], &sys.wr[o], &sys.wd[c], &sys.wd[o]],
                other_u,
                other_v,
                consts: &sys.consts[c],
                omega,
            };
            // One task and one dispatch per `rows` rows: per row, both cost about as much as
            // the sweep of a short row itself.
            cur_u[interior.clone()]
                .par_chunks_mut(l * rows)
                .zip(cur_v[interior.clone()].par_chunks_mut(l * rows))
                .enumerate()
                .for_each(|(t, (ru, rv))| {
                    arch.dispatch(SweepRows {
                        colour: &colour,
                        first_row: 1 + t * rows,
                        ru,
                        rv,
                    });
                });
        }
    }
}

/// One colour's half-sweep inputs: the edge weight planes (right, left, down, up, the left
/// and up ones of the other colour), the other colour's increments and this colour's
/// constants.
struct SweepColour<'a> {
    rb: &'a RedBlack,
    c: usize,
    edge_planes: [&'a [f32]; 4],
    other_u: &'a [f32],
    other_v: &'a [f32],
    consts: &'a [f32],
    omega: f32,
}

/// Padded rows `first_row..` of colour `c`'s increments (`ru`, `rv` hold whole padded rows).
struct SweepRows<'a, 'b> {
    colour: &'a SweepColour<'b>,
    first_row: usize,
    ru: &'a mut [f32],
    rv: &'a mut [f32],
}

impl pulp::WithSimd for SweepRows<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let SweepColour {
            rb,
            c,
            edge_planes: [cwr, owr, cwd, owd],
            other_u,
            other_v,
            consts: k,
            omega,
        } = *self.colour;
        let l = rb.stride;
        for (r, (ru, rv)) in self
            .ru
            .chunks_exact_mut(l)
            .zip(self.rv.chunks_exact_mut(l))
            .enumerate()
        {
            let py = self.first_row + r;
            let (p, n) = rb.row_span(py - 1, c);
            let cells = Cells { stride: l, n };
            let at = |a, r, from| cells.of(a, r, from);
            let kr = &k[5 * l * py..5 * l * (py + 1)];
            let plane = |i: usize| &kr[i * l + 1..=i * l + n];
            let row = SorRow {
                edges: [at(cwr, py, 1), at(owr, py, p), at(cwd, py, 1), at(owd, py - 1, 1)],
                u: [
                    at(other_u, py, p + 1),
                    at(other_u, py, p),
                    at(other_u, py + 1, 1),
                    at(other_u, py - 1, 1),
                ],
                v: [
                    at(other_v, py, p + 1),
                    at(other_v, py, p),
                    at(other_v, py + 1, 1),
                    at(other_v, py - 1, 1),
                ],
                consts: [plane(0), plane(1), plane(2), plane(3), plane(4)],
                omega,
            };
            let (ru, rv) = (&mut ru[1..=n], &mut rv[1..=n]);
            SweepKernel { row: &row, ru, rv }.with_simd(simd);
        }
    }
}

/// One colour row of an SOR sweep: edge weights and the other colour's increments (right,
/// left, down, up), and the constants `[b1, b2, a12, 1 / a11, 1 / a22]`.
struct SorRow<'a> {
    edges: [&'a [f32]; 4],
    u: [&'a [f32]; 4],
    v: [&'a [f32]; 4],
    consts: [&'a [f32]; 5],
    omega: f32,
}

impl SorRow<'_> {
    /// The plain loop over cells `from..` of the row (`ru`, `rv` start at cell `from`).
    #[inline(always)]
    fn sweep(&self, from: usize, ru: &mut [f32], rv: &mut [f32]) {
        let n = ru.len();
        let rv = &mut rv[..n];
        let [er, el, ed, eu] = self.edges.map(|s| &s[from..from + n]);
        let [ur, ul, ud, uu] = self.u.map(|s| &s[from..from + n]);
        let [vr, vl, vd, vu] = self.v.map(|s| &s[from..from + n]);
        let [b1, b2, a12, i11, i22] = self.consts.map(|s| &s[from..from + n]);
        let omega = self.omega;
        for j in 0..n {
            let su = er[j] * ur[j] + el[j] * ul[j] + ed[j] * ud[j] + eu[j] * uu[j];
            let sv = er[j] * vr[j] + el[j] * vl[j] + ed[j] * vd[j] + eu[j] * vu[j];
            let nu = (1.0 - omega) * ru[j] + omega * (b1[j] + su - a12[j] * rv[j]) * i11[j];
            rv[j] = (1.0 - omega) * rv[j] + omega * (b2[j] + sv - a12[j] * nu) * i22[j];
            ru[j] = nu;
        }
    }
}

/// [`SorRow::sweep`] in explicit SIMD vectors (8 lanes with AVX2): whole vectors from the
/// start, then, when the row does not end on a vector, one vector ending at the last cell,
/// computed from the old values of its cells (saved before the whole vectors overwrite the
/// ones it shares with them, and put back), so that the shared cells get the same values
/// again; rows shorter than a vector take the plain loop. Rows here are short (20 to 160
/// cells), too short for the compiler's own vectorised loop, which steps 32 cells at a time;
/// the operations are those of the plain loop, without fused multiply-adds, so the result is
/// the same bit for bit.
struct SweepKernel<'a, 'b> {
    row: &'a SorRow<'b>,
    ru: &'a mut [f32],
    rv: &'a mut [f32],
}

impl pulp::WithSimd for SweepKernel<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) {
        let (r, lanes) = (self.row, S::F32_LANES);
        let n = self.ru.len();
        let (ru, rv) = (self.ru, &mut self.rv[..n]);
        if n < lanes {
            r.sweep(0, ru, rv);
            return;
        }
        let whole = n / lanes;
        let last = n - lanes;
        let old = [
            simd_cells::<S>(ru, last, n, 1)[0],
            simd_cells::<S>(rv, last, n, 1)[0],
        ];
        r.sweep_vectors(simd, 0, whole, ru, rv);
        if whole * lanes < n {
            simd_cells_mut::<S>(ru, last, n, 1)[0] = old[0];
            simd_cells_mut::<S>(rv, last, n, 1)[0] = old[1];
            r.sweep_vectors(simd, last, 1, ru, rv);
        }
    }
}

impl SorRow<'_> {
    /// [`Self::sweep`] of `count` vectors from cell `from`, in place.
    #[inline(always)]
    fn sweep_vectors<S: pulp::Simd>(
        &self,
        simd: S,
        from: usize,
        count: usize,
        ru: &mut [f32],
        rv: &mut [f32],
    ) {
        let end = from + count * S::F32_LANES;
        let v = |s| simd_cells::<S>(s, from, end, count);
        // Element by element, not `array::map`: its closure is not inlined here.
        let [er, el, ed, eu] = self.edges;
        let (er, el, ed, eu) = (v(er), v(el), v(ed), v(eu));
        let [ur, ul, ud, uu] = self.u;
        let (ur, ul, ud, uu) = (v(ur), v(ul), v(ud), v(uu));
        let [vr, vl, vd, vu] = self.v;
        let (vr, vl, vd, vu) = (v(vr), v(vl), v(vd), v(vu));
        let [b1, b2, a12, i11, i22] = self.consts;
        let (b1, b2, a12, i11, i22) = (v(b1), v(b2), v(a12), v(i11), v(i22));
        let ru = simd_cells_mut::<S>(ru, from, end, count);
        let rv = simd_cells_mut::<S>(rv, from, end, count);
        let (om, om1) = (simd.splat_f32s(self.omega), simd.splat_f32s(1.0 - self.omega));
        let (add, sub, mul) = (
            |a, b| simd.add_f32s(a, b),
            |a, b| simd.sub_f32s(a, b),
            |a, b| simd.mul_f32s(a, b),
        );
        for j in 0..count {
            let su = add(
                add(add(mul(er[j], ur[j]), mul(el[j], ul[j])), mul(ed[j], ud[j])),
                mul(eu[j], uu[j]),
            );
            let sv = add(
                add(add(mul(er[j], vr[j]), mul(el[j], vl[j])), mul(ed[j], vd[j])),
                mul(eu[j], vu[j]),
            );
            let nu = add(
                mul(om1, ru[j]),
                mul(mul(om, sub(add(b1[j], su), mul(a12[j], rv[j]))), i11[j]),
            );
            rv[j] = add(
                mul(om1, rv[j]),
                mul(mul(om, sub(add(b2[j], sv), mul(a12[j], nu))), i22[j]),
            );
            ru[j] = nu;
        }
    }
}

/// [`gradient_constancy_products`] cell by cell; separate outputs, as
/// [`SystemRow::constants`], so that the loop vectorises.
#[inline(always)]
fn products_of(
    h: [&[f32]; 5],
    o0: &mut [f32],
    o1: &mut [f32],
    o2: &mut [f32],
    o3: &mut [f32],
    o4: &mut [f32],
) {
    let n = o0.len();
    let [xx, xy, yy, xz, yz] = h.map(|s| &s[..n]);
    let (o1, o2, o3, o4) = (&mut o1[..n], &mut o2[..n], &mut o3[..n], &mut o4[..n]);
    for x in 0..n {
        let p = gradient_constancy_products([xx[x], xy[x], yy[x], xz[x], yz[x]]);
        o0[x] = p[0];
        o1[x] = p[1];
        o2[x] = p[2];
        o3[x] = p[3];
        o4[x] = p[4];
    }
}

/// `n` cells of a split plane's padded row `r`, from cell `from`.
#[derive(Clone, Copy)]
struct Cells {
    stride: usize,
    n: usize,
}

impl Cells {
    #[inline(always)]
    fn of<'a>(&self, plane: &'a [f32], r: usize, from: usize) -> &'a [f32] {
        &plane[r * self.stride + from..][..self.n]
    }

    /// Colour `c`'s row `py` (first column `p`) and, from the other colour, its right and
    /// lower neighbours, each as (base, increment).
    #[inline(always)]
    fn centre_right_down<'a>(
        &self,
        base: &'a [Scratch; 2],
        inc: &'a [Scratch; 2],
        c: usize,
        p: usize,
        py: usize,
    ) -> [(&'a [f32], &'a [f32]); 3] {
        let o = 1 - c;
        [
            (self.of(&base[c], py, 1), self.of(&inc[c], py, 1)),
            (self.of(&base[o], py, 1 + p), self.of(&inc[o], py, 1 + p)),
            (self.of(&base[o], py + 1, 1), self.of(&inc[o], py + 1, 1)),
        ]
    }

    /// Colour `c`'s row `py` (first column `p`) and its right, left, lower and upper
    /// neighbours from the other colour.
    #[inline(always)]
    fn neighbours<'a>(&self, planes: &'a [Scratch; 2], c: usize, p: usize, py: usize) -> [&'a [f32]; 5] {
        let o = 1 - c;
        [
            self.of(&planes[c], py, 1),
            self.of(&planes[o], py, 1 + p),
            self.of(&planes[o], py, p),
            self.of(&planes[o], py + 1, 1),
            self.of(&planes[o], py - 1, 1),
        ]
    }
}

/// `(&mut planes[c], &planes[1 - c])`.
fn split_pair(planes: &mut [Scratch; 2], c: usize) -> (&mut [f32], &[f32]) {
    let (a, b) = planes.split_at_mut(1);
    if c == 0 {
        (&mut a[0], &b[0])
    } else {
        (&mut b[0], &a[0])
    }
}

/// The plain version of [`red_black_sor`] on the padded layout, pixel by pixel, for tests.
#[cfg(test)]
fn red_black_sor_reference(
    sys: &SorSystem<'_>,
    du: &mut [f32],
    dv: &mut [f32],
    iterations: usize,
    omega: f32,
) {
    let (w, h) = (sys.w, sys.h);
    let pw = w + 2;
    for _ in 0..iterations {
        for colour in 0..2 {
            for y in 0..h {
                for x in ((y + colour) % 2..w).step_by(2) {
                    let kp = (y + 1) * pw + x + 1;
                    let (er, el, ed, eu) = (sys.wr[kp], sys.wr[kp - 1], sys.wd[kp], sys.wd[kp - pw]);
                    let c = &sys.rhs[y * w + x];
                    let su = er * du[kp + 1] + el * du[kp - 1] + ed * du[kp + pw] + eu * du[kp - pw];
                    let sv = er * dv[kp + 1] + el * dv[kp - 1] + ed * dv[kp + pw] + eu * dv[kp - pw];
                    let nu = (1.0 - omega) * du[kp] + omega * (c[0] + su - c[2] * dv[kp]) * c[3];
                    dv[kp] = (1.0 - omega) * dv[kp] + omega * (c[1] + sv - c[2] * nu) * c[4];
                    du[kp] = nu;
                }
            }
        }
    }
}

/// The plain version of [`variational_refinement`] (per-pixel branches at the edges, the
/// reference SOR), for tests.
#[cfg(test)]
fn variational_refinement_reference(
    p: &DisParams,
    l0: &DisLevel,
    l1: &DisLevel,
    u: &mut [f32],
    v: &mut [f32],
) {
    const OMEGA: f32 = 1.6;
    const SOR_ITERATIONS: usize = 5;
    let eps_sq = p.epsilon * p.epsilon;
    let (alpha2, delta2, gamma2) = (p.alpha / 2.0, p.delta / 2.0, p.gamma / 2.0);
    let (w, h) = (l0.w, l0.h);
    let i0 = &l0.image_f;
    let i1w = warped_by_flow(l1, u, v);
    let (i0x, i0y) = (
        central_diff_reference(i0, w, h, true),
        central_diff_reference(i0, w, h, false),
    );
    let (i1x, i1y) = (
        central_diff_reference(&i1w, w, h, true),
        central_diff_reference(&i1w, w, h, false),
    );
    let ix: Vec<f32> = i0x.iter().zip(&i1x).map(|(a, b)| 0.5 * (a + b)).collect();
    let iy: Vec<f32> = i0y.iter().zip(&i1y).map(|(a, b)| 0.5 * (a + b)).collect();
    let iz: Vec<f32> = i1w.iter().zip(i0.iter()).map(|(a, b)| a - b).collect();
    let ixx = central_diff_reference(&ix, w, h, true);
    let ixy = central_diff_reference(&ix, w, h, false);
    let iyy = central_diff_reference(&iy, w, h, false);
    let ixz: Vec<f32> = i1x.iter().zip(&i0x).map(|(a, b)| a - b).collect();
    let iyz: Vec<f32> = i1y.iter().zip(&i0y).map(|(a, b)| a - b).collect();

    // The increments live in arrays padded by one pixel (zero), and every edge weight that
    // leaves the image is zero, so the SOR loop has no branches.
    let pw = w + 2;
    let mut du = vec![0f32; pw * (h + 2)];
    let mut dv = vec![0f32; pw * (h + 2)];
    // Per pixel (padded layout): right and down edge weights.
    let mut wr = vec![0f32; pw * (h + 2)];
    let mut wd = vec![0f32; pw * (h + 2)];
    // Per pixel (unpadded): constant parts of the two equations and their inverse diagonals.
    let mut rhs = vec![[0f32; 5]; w * h];
    for _ in 0..p.variational_refinement_iterations {
        // Robust smoothness weights from forward differences of the full flow u + du; rows
        // are walked with running indices (no division per pixel).
        let mut weight = vec![0f32; w * h];
        weight.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let (k, kp) = (y * w + x, (y + 1) * pw + x + 1);
                let (fu, fv) = (u[k] + du[kp], v[k] + dv[kp]);
                let (ux, vx) = if x + 1 < w {
                    (u[k + 1] + du[kp + 1] - fu, v[k + 1] + dv[kp + 1] - fv)
                } else {
                    (0.0, 0.0)
                };
                let (uy, vy) = if y + 1 < h {
                    (u[k + w] + du[kp + pw] - fu, v[k + w] + dv[kp + pw] - fv)
                } else {
                    (0.0, 0.0)
                };
                *o = alpha2 / (ux * ux + uy * uy + vx * vx + vy * vy + eps_sq).sqrt();
            }
        });
        wr.par_chunks_mut(pw)
            .zip(wd.par_chunks_mut(pw))
            .skip(1)
            .take(h)
            .enumerate()
            .for_each(|(y, (rr, rd))| {
                for x in 0..w {
                    rr[x + 1] = if x + 1 < w { weight[y * w + x] } else { 0.0 };
                    rd[x + 1] = if y + 1 < h { weight[y * w + x] } else { 0.0 };
                }
            });
        // Data term linearised about the current increment, plus the smoothness of the base
        // flow, folded into constants: rhs = [b1, b2, a12, 1 / (a11 + sum w), 1 / (a22 + sum w)].
        rhs.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let (k, kp) = (y * w + x, (y + 1) * pw + x + 1);
                let (duk, dvk) = (du[kp], dv[kp]);
                let hk = [ixx[k], ixy[k], iyy[k], ixz[k], iyz[k]];
                let m = data_terms(
                    [ix[k], iy[k], iz[k]],
                    hk,
                    gradient_constancy_products(hk),
                    duk,
                    dvk,
                    [delta2, gamma2, eps_sq],
                );
                let (mut sw, mut bu, mut bv) = (0f32, m[3], m[4]);
                let mut edge = |we: f32, n: usize| {
                    sw += we;
                    bu += we * (u[n] - u[k]);
                    bv += we * (v[n] - v[k]);
                };
                if x + 1 < w {
                    edge(wr[kp], k + 1);
                }
                if x > 0 {
                    edge(wr[kp - 1], k - 1);
                }
                if y + 1 < h {
                    edge(wd[kp], k + w);
                }
                if y > 0 {
                    edge(wd[kp - pw], k - w);
                }
                *out = [bu, bv, m[1], 1.0 / (m[0] + sw), 1.0 / (m[2] + sw)];
            }
        });
        let system = SorSystem {
            w,
            h,
            wr: &wr,
            wd: &wd,
            rhs: &rhs,
        };
        red_black_sor_reference(&system, &mut du, &mut dv, SOR_ITERATIONS, OMEGA);
    }
    u.par_chunks_mut(w)
        .zip(v.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (ru, rv))| {
            let o = (y + 1) * pw + 1;
            ru.iter_mut().zip(&du[o..o + w]).for_each(|(a, b)| *a += b);
            rv.iter_mut().zip(&dv[o..o + w]).for_each(|(a, b)| *a += b);
        });
}

/// `f(x + 1) - f(x - 1)` with a replicated border, pixel by pixel, for tests.
#[cfg(test)]
fn central_diff_reference(f: &[f32], w: usize, h: usize, along_x: bool) -> Vec<f32> {
    let at = |x: usize, y: usize| f[y * w + x];
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = if along_x {
                at((x + 1).min(w - 1), y) - at(x.saturating_sub(1), y)
            } else {
                at(x, (y + 1).min(h - 1)) - at(x, y.saturating_sub(1))
            };
        }
    }
    out
}

impl DenseFlow for Dis {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        let mut m = ParamMap::new();
        let int = |v: usize| ParamValue::Int(v as i64);
        let float = |v: f32| ParamValue::Float(f64::from(v));
        m.insert("preset".into(), ParamValue::Str(p.preset.name().into()));
        m.insert("finest_scale".into(), int(p.finest_scale));
        m.insert("patch_size".into(), int(p.patch_size));
        m.insert("patch_stride".into(), int(p.patch_stride));
        m.insert("grad_descent_iterations".into(), int(p.grad_descent_iterations));
        m.insert(
            "variational_refinement_iterations".into(),
            int(p.variational_refinement_iterations),
        );
        m.insert("alpha".into(), float(p.alpha));
        m.insert("delta".into(), float(p.delta));
        m.insert("gamma".into(), float(p.gamma));
        m.insert("epsilon".into(), float(p.epsilon));
        m.insert(
            "use_mean_normalization".into(),
            ParamValue::Bool(p.use_mean_normalization),
        );
        m.insert(
            "use_spatial_propagation".into(),
            ParamValue::Bool(p.use_spatial_propagation),
        );
        m
    }

    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError> {
        compute_via_into(self, prev, next)
    }

    fn compute_into(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        out: &mut FlowField,
    ) -> Result<(), MethodError> {
        MethodError::check_same_size(NAME, prev, next)?;
        let reused = std::mem::replace(out, FlowField::new(0, 0));
        // The same steps as `frame_data` and `flow_between`, reordered: the coarse levels' flow
        // (small levels, many short and partly serial passes) runs alongside the finest level's
        // frame data (independent of it), which fills the second thread's gaps there.
        with_workers_awake(|| {
            let (a, b) = rayon::join(|| self.pyramid_images(prev), || self.pyramid_images(next));
            let (a, b) = (a?, b?);
            let (ca, cb) = rayon::join(|| self.levels_of(&a[1..]), || self.levels_of(&b[1..]));
            let finest = (a[0].width(), a[0].height());
            let (flow, (fa, fb)) = rayon::join(
                || self.flow_over_levels(&ca, &cb, None, Some(finest)),
                || rayon::join(|| self.level_of(&a[0]), || self.level_of(&b[0])),
            );
            *out = self.finest_flow(&fa, &fb, flow, prev.dimensions(), reused);
            Ok(())
        })
    }

    fn stream(&self) -> Box<dyn DenseFlowStream + '_> {
        Box::new(self.dis_stream())
    }
}

/// [`Dis`] fed one frame at a time, each frame's pyramid built once.
pub struct DisStream<'a> {
    method: &'a Dis,
    previous: Option<DisFrame>,
}

impl DenseFlowStream for DisStream<'_> {
    fn push(&mut self, frame: &GrayImage) -> Result<Option<FlowField>, MethodError> {
        if let Some(prev) = &self.previous
            && (prev.width, prev.height) != frame.dimensions()
        {
            return Err(MethodError::SizeMismatch {
                method: NAME.to_string(),
                prev_width: prev.width,
                prev_height: prev.height,
                next_width: frame.width(),
                next_height: frame.height(),
            });
        }
        let method = self.method;
        let previous = self.previous.as_ref();
        let (data, out) = with_workers_awake(|| {
            let Some(prev) = previous else {
                return Ok((method.frame_data(frame)?, None));
            };
            // As `compute`: the coarse levels' flow alongside the new frame's finest level.
            let images = method.pyramid_images(frame)?;
            let coarse = method.levels_of(&images[1..]);
            let finest = (images[0].width(), images[0].height());
            let (flow, level) = rayon::join(
                || method.flow_over_levels(&prev.levels[1..], &coarse, None, Some(finest)),
                || method.level_of(&images[0]),
            );
            let out = method.finest_flow(
                &prev.levels[0],
                &level,
                flow,
                frame.dimensions(),
                FlowField::new(0, 0),
            );
            let levels = std::iter::once(level).chain(coarse).collect();
            let (width, height) = frame.dimensions();
            Ok::<_, MethodError>((
                DisFrame {
                    width,
                    height,
                    levels,
                },
                Some(out),
            ))
        })?;
        self.previous = Some(data);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imgproc::resize::resize_linear;

    #[test]
    fn scratch_planes_are_reused_and_zeros_are_zero() {
        scratch::with_private_pool(scratch_reuse_checks);
    }

    fn scratch_reuse_checks() {
        let mut a = Scratch::zeros(10_000);
        assert!(a.iter().all(|&x| x == 0.0));
        a.fill(7.0);
        let ptr = a.as_ptr();
        drop(a);
        // The same buffer comes back, cleared for `zeros`...
        let b = Scratch::zeros(9000);
        assert_eq!(b.as_ptr(), ptr);
        assert_eq!(b.len(), 9000);
        assert!(b.iter().all(|&x| x == 0.0));
        drop(b);
        // ... and with its old values, at the asked length, for `overwritten`.
        let mut c = Scratch::overwritten(10_000);
        assert_eq!((c.as_ptr(), c.len()), (ptr, 10_000));
        c.fill(3.0);
        drop(c);
        // A much smaller request does not take a large buffer.
        let d = Scratch::overwritten(10);
        assert_ne!(d.as_ptr(), ptr);
        assert_eq!(d.len(), 10);
        // Clones are independent copies.
        let e = d.clone();
        assert_eq!(*e, *d);
        assert_ne!(e.as_ptr(), d.as_ptr());
    }

    #[test]
    fn split_planes_are_zero_padded_even_in_reused_buffers() {
        scratch::with_private_pool(split_padding_checks);
    }

    fn split_padding_checks() {
        let (w, h) = (7, 5);
        let rb = RedBlack::new(w, h);
        let plane: Vec<f32> = (0..w * h).map(|i| i as f32 + 1.0).collect();
        for c in 0..2 {
            // A dirty buffer of the right size in the pool, for the split to reuse.
            let mut dirty = Scratch::overwritten(rb.len());
            dirty.fill(f32::NAN);
            let ptr = dirty.as_ptr();
            drop(dirty);
            let split = rb.split_from(c, &plane, w, 0);
            assert_eq!(split.as_ptr(), ptr);
            for py in 0..h + 2 {
                for j in 0..rb.stride {
                    let want = if (1..=h).contains(&py) {
                        let (p, n) = rb.row_span(py - 1, c);
                        if (1..=n).contains(&j) {
                            plane[(py - 1) * w + p + 2 * (j - 1)]
                        } else {
                            0.0
                        }
                    } else {
                        0.0
                    };
                    assert_eq!(
                        split[py * rb.stride + j].to_bits(),
                        want.to_bits(),
                        "colour {c} at ({j}, {py})"
                    );
                }
            }
        }
    }

    #[test]
    fn a_full_pool_drops_its_smallest_buffers_first() {
        // More small planes than the pool keeps, freed before a large one: the large one must
        // still be kept (a call frees its finest, largest planes last).
        let small: Vec<Scratch> = (0..scratch::MAX_BUFFERS + 8)
            .map(|_| Scratch::overwritten(64))
            .collect();
        let big = Scratch::overwritten(100_000);
        let ptr = big.as_ptr();
        drop(small);
        drop(big);
        // Had the pool freed it, this plain vector would likely reuse its memory.
        let plain = vec![1f32; 100_000];
        assert_eq!(Scratch::overwritten(100_000).as_ptr(), ptr);
        drop(plain);
    }

    /// A textured frame pair: `next` is `prev` moved by about (1.7, -0.6) px with some local
    /// change, so the search has work to do.
    fn search_pair(w: usize, h: usize) -> (GrayImage, GrayImage) {
        let tex = |x: f64, y: f64| {
            let v = 128.0 + 60.0 * (x * 0.31).sin() * (y * 0.17).cos() + 40.0 * ((x + 2.0 * y) * 0.11).sin();
            v.clamp(0.0, 255.0) as u8
        };
        let prev = GrayImage::from_fn(w, h, |x, y| tex(x as f64, y as f64));
        let next = GrayImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as f64, y as f64);
            tex(x - 1.7 - 0.01 * y, y + 0.6 + 0.005 * x)
        });
        (prev, next)
    }

    #[test]
    fn explicit_simd_patch_sums_equal_the_plain_ones() {
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = pulp::x86::V3::try_new() {
            let (prev, next) = search_pair(61, 47);
            let (l0, l1) = (DisLevel::new(&prev, 8, 4), DisLevel::new(&next, 8, 4));
            for (i, j) in [(0usize, 0usize), (3, 5), (39, 53), (20, 17)] {
                for (k, flow) in [(0.0f32, 0.0f32), (1.3, -0.7), (-40.0, 25.5), (9.99, 0.01)]
                    .iter()
                    .enumerate()
                {
                    let smp = sample_at(&l1, 8, i, j, flow.0, flow.1);
                    for grad in [false, true] {
                        let want = patch_sums_8(&l0, &l1, i, j, &smp, grad);
                        let got = simd.vectorize(|| patch_sums_8_v3(simd, &l0, &l1, i, j, &smp, grad));
                        assert_eq!(
                            got.map(f32::to_bits),
                            want.map(f32::to_bits),
                            "({i}, {j}) flow {k} {grad}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn explicit_simd_inverse_search_equals_the_plain_one() {
        let (prev, next) = search_pair(97, 73);
        for preset in [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium] {
            let p = DisParams::preset(preset);
            let (l0, l1) = (
                DisLevel::new(&prev, p.patch_size, p.patch_stride),
                DisLevel::new(&next, p.patch_size, p.patch_stride),
            );
            let n = l0.w * l0.h;
            let ux: Vec<f32> = (0..n).map(|k| ((k * 7) % 13) as f32 * 0.2 - 1.0).collect();
            let uy: Vec<f32> = (0..n).map(|k| ((k * 5) % 11) as f32 * -0.15 + 0.5).collect();
            let (fx, fy) = inverse_search_with(&p, &l0, &l1, &ux, &uy, true);
            let (px, py) = inverse_search_with(&p, &l0, &l1, &ux, &uy, false);
            let bits = |v: &[f32]| -> Vec<u32> { v.iter().map(|x| x.to_bits()).collect() };
            assert_eq!(bits(&fx), bits(&px), "{preset:?} x");
            assert_eq!(bits(&fy), bits(&py), "{preset:?} y");
            // The search moved the patches from their start (the flow at their centres).
            let (psz2, stride) = (p.patch_size / 2, p.patch_stride);
            let moved = (0..l0.ws * l0.hs).filter(|&k| {
                let (is, js) = (k / l0.ws, k % l0.ws);
                let o = (is * stride + psz2) * l0.w + js * stride + psz2;
                (fx[k] - ux[o]).abs() > 0.1
            });
            assert!(moved.count() > l0.ws * l0.hs / 2, "{preset:?}");
        }
    }

    #[test]
    fn search_and_densify_equals_the_search_then_the_plain_densification() {
        // Sizes whose blocks of rows straddle stripes in different ways (and a single block),
        // propagation on and off (one stripe per patch row), on 1 and 2 threads.
        for (w, h) in [(97usize, 73usize), (160, 90), (41, 300), (24, 16)] {
            let (prev, next) = search_pair(w, h);
            for (preset, propagation) in [
                (DisPreset::Fast, true),
                (DisPreset::Medium, true),
                (DisPreset::Fast, false),
            ] {
                let p = DisParams {
                    use_spatial_propagation: propagation,
                    ..DisParams::preset(preset)
                };
                let (l0, l1) = (
                    DisLevel::new(&prev, p.patch_size, p.patch_stride),
                    DisLevel::new(&next, p.patch_size, p.patch_stride),
                );
                let n = w * h;
                let ux: Vec<f32> = (0..n).map(|k| ((k * 7) % 13) as f32 * 0.2 - 1.0).collect();
                let uy: Vec<f32> = (0..n).map(|k| ((k * 5) % 11) as f32 * -0.15 + 0.5).collect();
                let (sx, sy) = inverse_search_with(&p, &l0, &l1, &ux, &uy, true);
                let want = densify_reference(&p, &l0, &l1, &sx, &sy);
                for threads in [1, 2, 3] {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .build()
                        .unwrap();
                    let (u, v) = pool.install(|| search_and_densify(&p, &l0, &l1, &ux, &uy));
                    let got: Vec<[f32; 2]> = u.iter().zip(v.iter()).map(|(&a, &b)| [a, b]).collect();
                    assert_eq!(
                        got, want,
                        "{w}x{h} {preset:?} propagation {propagation}, {threads} threads"
                    );
                }
            }
        }
    }

    #[test]
    fn sobel_and_patch_sums_match_plain_loops() {
        for (w, h) in [(1usize, 3usize), (2, 2), (3, 5), (17, 11), (24, 20)] {
            let img = GrayImage::from_fn(w, h, |x, y| ((x * 97 + y * 57 + x * y * 13) % 256) as u8);
            let (mut gx, mut gy) = (vec![0i16; w * h], vec![0i16; w * h]);
            for y in 0..h {
                sobel_row_i16(&img, y, &mut gx[y * w..(y + 1) * w], &mut gy[y * w..(y + 1) * w]);
            }
            let at = |x: isize, y: isize| i32::from(img.get(reflect101(x, w), reflect101(y, h)));
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let want_x = (at(x + 1, y - 1) - at(x - 1, y - 1))
                        + 2 * (at(x + 1, y) - at(x - 1, y))
                        + (at(x + 1, y + 1) - at(x - 1, y + 1));
                    let want_y = (at(x - 1, y + 1) + 2 * at(x, y + 1) + at(x + 1, y + 1))
                        - (at(x - 1, y - 1) + 2 * at(x, y - 1) + at(x + 1, y - 1));
                    let k = y as usize * w + x as usize;
                    assert_eq!(
                        (i32::from(gx[k]), i32::from(gy[k])),
                        (want_x, want_y),
                        "{w}x{h} ({x}, {y})"
                    );
                }
            }
            for (psz, stride) in [(2usize, 1usize), (3, 2), (8, 4), (8, 3)] {
                if w < psz || h < psz {
                    continue;
                }
                let (ws, hs) = (1 + (w - psz) / stride, 1 + (h - psz) / stride);
                let t = patch_tensor_sums(&gx, &gy, w, psz, stride, (ws, hs));
                for (k, got) in t.iter().enumerate() {
                    let (i0, j0) = ((k / ws) * stride, (k % ws) * stride);
                    let mut s = [0i64; 5];
                    for i in i0..i0 + psz {
                        for j in j0..j0 + psz {
                            let (x, y) = (i64::from(gx[i * w + j]), i64::from(gy[i * w + j]));
                            s = [s[0] + x * x, s[1] + y * y, s[2] + x * y, s[3] + x, s[4] + y];
                        }
                    }
                    assert_eq!(
                        *got,
                        s.map(|v| v as f32),
                        "{w}x{h} psz {psz} stride {stride} patch {k}"
                    );
                }
            }
        }
    }

    /// The densification pixel by pixel and patch by patch (OpenCV's loop), for the test below.
    fn densify_reference(
        p: &DisParams,
        l0: &DisLevel,
        l1: &DisLevel,
        sx: &[f32],
        sy: &[f32],
    ) -> Vec<[f32; 2]> {
        let (w, h, ws, hs) = (l0.w, l0.h, l0.ws, l0.hs);
        let (psz, pstr) = (p.patch_size, p.patch_stride);
        let range = |i: usize, n: usize| {
            let end = (i / pstr).min(n - 1);
            let start = if i >= psz { (i - psz) / pstr + 1 } else { 0 };
            (start.min(end), end)
        };
        let px = |y: usize, x: usize| l1.image_f[y * w + x];
        let mut out = Vec::new();
        for i in 0..h {
            for j in 0..w {
                let ((is0, is1), (js0, js1)) = (range(i, hs), range(j, ws));
                let (mut su, mut sv, mut sc) = (0f32, 0f32, 0f32);
                for is in is0..=is1 {
                    for js in js0..=js1 {
                        let k = is * ws + js;
                        let jm = (j as f32 + sx[k]).clamp(0.0, w as f32 - 1.0 - EPS);
                        let im = (i as f32 + sy[k]).clamp(0.0, h as f32 - 1.0 - EPS);
                        let (jl, il) = (jm.floor() as usize, im.floor() as usize);
                        let (ju, iu) = (jl + 1, il + 1);
                        let diff = (jm - jl as f32) * (im - il as f32) * px(iu, ju)
                            + (ju as f32 - jm) * (im - il as f32) * px(iu, jl)
                            + (jm - jl as f32) * (iu as f32 - im) * px(il, ju)
                            + (ju as f32 - jm) * (iu as f32 - im) * px(il, jl)
                            - l0.image_f[i * w + j];
                        let coef = 1.0 / diff.abs().max(1.0);
                        su += coef * sx[k];
                        sv += coef * sy[k];
                        sc += coef;
                    }
                }
                out.push([su / sc, sv / sc]);
            }
        }
        out
    }

    #[test]
    fn densify_matches_the_plain_reference() {
        for (w, h, stride) in [(37usize, 29usize, 4usize), (24, 16, 3), (8, 8, 8)] {
            let a = GrayImage::from_fn(w, h, |x, y| ((x * 37 + y * 91 + x * y * 7) % 256) as u8);
            let b = GrayImage::from_fn(w, h, |x, y| ((x * 41 + y * 83 + x * y * 5) % 256) as u8);
            let p = DisParams {
                patch_stride: stride,
                ..DisParams::default()
            };
            let (l0, l1) = (DisLevel::new(&a, 8, stride), DisLevel::new(&b, 8, stride));
            let n = l0.ws * l0.hs;
            // Vectors that reach past every border, so the clamps are exercised too.
            let sx: Vec<f32> = (0..n).map(|k| ((k * 13) % 29) as f32 * 0.9 - 12.3).collect();
            let sy: Vec<f32> = (0..n).map(|k| ((k * 7) % 23) as f32 * -0.8 + 8.6).collect();
            let (u, v) = densify(&p, &l0, &l1, &sx, &sy);
            let got: Vec<[f32; 2]> = u.iter().zip(v.iter()).map(|(&a, &b)| [a, b]).collect();
            assert_eq!(
                got,
                densify_reference(&p, &l0, &l1, &sx, &sy),
                "{w}x{h} stride {stride}"
            );
        }
    }

    #[test]
    fn area_reduce_matches_a_plain_mean() {
        let img = GrayImage::from_fn(13, 9, |x, y| ((x * 29 + y * 53) % 256) as u8);
        for f in [2, 4] {
            let r = area_reduce(&img, f);
            assert_eq!(r.dimensions(), (13 / f, 9 / f));
            for y in 0..r.height() {
                for x in 0..r.width() {
                    let mut s = 0u32;
                    for yy in 0..f {
                        for xx in 0..f {
                            s += u32::from(img.get(x * f + xx, y * f + yy));
                        }
                    }
                    let mean = f64::from(s) / (f * f) as f64;
                    let want = if f == 2 {
                        (mean + 0.5).floor()
                    } else {
                        mean.round_ties_even()
                    } as u8;
                    assert_eq!(r.get(x, y), want);
                }
            }
        }
    }

    #[test]
    fn compute_and_streams_equal_the_flow_between_the_frames_data() {
        // One pyramid level (no coarse levels to overlap), two and three with `fast`; every
        // preset.
        for (w, h) in [(100usize, 40usize), (200, 150), (420, 300)] {
            let a = GrayImage::from_fn(w, h, |x, y| {
                (128.0 + 60.0 * ((x as f32) * 0.21).sin() * ((y as f32) * 0.17).cos()) as u8
            });
            let b = GrayImage::from_fn(w, h, |x, y| a.get((x + 2).min(w - 1), (y + 1).min(h - 1)));
            for preset in [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium] {
                let dis = Dis::new(DisParams::preset(preset));
                let levels = dis.frame_data(&a).unwrap().levels.len();
                let fresh = dis.compute(&a, &b).unwrap();
                let staged = dis
                    .flow_between(&dis.frame_data(&a).unwrap(), &dis.frame_data(&b).unwrap())
                    .unwrap();
                assert!(fresh.u().iter().any(|&x| x != 0.0), "{w}x{h} {preset:?}");
                assert_eq!(fresh, staged, "{w}x{h} {preset:?}, {levels} levels");
                // A stream (reusing the previous frame's data) gives the same pairs' flows.
                let mut stream = dis.dis_stream();
                assert!(stream.push(&a).unwrap().is_none());
                assert_eq!(stream.push(&b).unwrap(), Some(fresh), "{w}x{h} {preset:?}");
                let back = stream.push(&a).unwrap();
                assert_eq!(back, Some(dis.compute(&b, &a).unwrap()), "{w}x{h} {preset:?}");
            }
        }
    }

    #[test]
    fn variational_refinement_matches_the_plain_reference() {
        // Odd and even widths (patch 8 needs at least 8x8): with an even width the second colour
        // owns the last column.
        for (w, h) in [(37usize, 29usize), (36, 28), (48, 12), (10, 9), (9, 8)] {
            let a = GrayImage::from_fn(w, h, |x, y| {
                (128.0
                    + 60.0 * ((x as f32) * 0.4).sin() * ((y as f32) * 0.3).cos()
                    + 20.0 * ((x * y) as f32 * 0.05).sin()) as u8
            });
            let b = GrayImage::from_fn(w, h, |x, y| a.get((x + 1).min(w - 1), y));
            let p = DisParams::default();
            let (l0, l1) = (DisLevel::new(&a, 8, 4), DisLevel::new(&b, 8, 4));
            let u0: Vec<f32> = (0..w * h)
                .map(|k| 0.6 + 0.3 * ((k % w) as f32 * 0.2).sin())
                .collect();
            let v0: Vec<f32> = (0..w * h)
                .map(|k| -0.2 + 0.1 * ((k / w) as f32 * 0.3).cos())
                .collect();
            let (mut u, mut v) = (u0.clone(), v0.clone());
            let (mut ru, mut rv) = (u0.clone(), v0.clone());
            variational_refinement(&p, &l0, &l1, &mut u, &mut v);
            variational_refinement_reference(&p, &l0, &l1, &mut ru, &mut rv);
            assert_ne!(u, u0, "the refinement moves the flow at {w}x{h}");
            assert_eq!((u, v), (ru, rv), "{w}x{h}");
        }
    }

    #[test]
    fn simd_system_constants_equal_the_plain_loop() {
        // Whole vectors only (8, 16, 40 cells with AVX2), an overlapping last vector (9, 13,
        // 21, 83), and rows shorter than a vector, which take the plain loop.
        let val = |i: usize, s: usize| {
            ((i as u32)
                .wrapping_mul(2_654_435_761)
                .wrapping_add(s as u32 * 7919)
                % 2000) as f32
                / 400.0
                - 2.5
        };
        let inputs: Vec<Vec<f32>> = (0..31).map(|s| (0..100).map(|i| val(i, s)).collect()).collect();
        let sl = |k: usize| &inputs[k][..];
        // Edge weights are non-negative.
        let weights: Vec<f32> = inputs[29].iter().map(|x| x.abs()).collect();
        let row = SystemRow {
            g: [sl(0), sl(1), sl(2)],
            hh: [sl(3), sl(4), sl(5), sl(6), sl(7)],
            products: [8, 9, 10, 11, 12].map(sl),
            du: sl(13),
            dv: sl(14),
            edges: [0, 1, 2, 3].map(|k| &weights[k..]),
            u: [19, 20, 21, 22, 23].map(sl),
            v: [24, 25, 26, 27, 28].map(sl),
            weights: [0.25, 5.0, 0.0001],
        };
        struct Dispatched<'a, 'b> {
            row: &'a SystemRow<'b>,
            out: [&'a mut [f32]; 5],
        }
        impl pulp::WithSimd for Dispatched<'_, '_> {
            type Output = ();
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, simd: S) {
                let [b1, b2, a12, i11, i22] = self.out;
                if b1.len() < S::F32_LANES {
                    self.row.constants(b1, b2, a12, i11, i22);
                } else {
                    self.row.constants_simd(simd, [b1, b2, a12, i11, i22]);
                }
            }
        }
        for n in [1usize, 3, 4, 7, 8, 9, 13, 16, 21, 40, 83] {
            let mut plain = vec![vec![f32::NAN; n]; 5];
            let (p0, rest) = plain.split_at_mut(1);
            let (p1, rest) = rest.split_at_mut(1);
            let (p2, rest) = rest.split_at_mut(1);
            let (p3, p4) = rest.split_at_mut(1);
            row.constants(&mut p0[0], &mut p1[0], &mut p2[0], &mut p3[0], &mut p4[0]);
            let mut fast = vec![vec![f32::NAN; n]; 5];
            let out: [&mut [f32]; 5] = {
                let mut it = fast.iter_mut().map(Vec::as_mut_slice);
                std::array::from_fn(|_| it.next().unwrap_or_default())
            };
            pulp::Arch::new().dispatch(Dispatched { row: &row, out });
            for (k, (a, b)) in plain.iter().zip(&fast).enumerate() {
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(a), bits(b), "constant {k} of a row of {n}");
                assert!(a.iter().all(|x| x.is_finite()), "constant {k} of a row of {n}");
            }
        }
    }

    #[test]
    fn red_black_sor_matches_the_plain_reference() {
        // Rows of up to 7 cells run the plain loop only; 37 and 40 wide, the SIMD vectors and tails too.
        for (w, h) in [
            (7usize, 5usize),
            (8, 6),
            (1, 3),
            (2, 1),
            (13, 10),
            (37, 9),
            (40, 4),
            // Several tasks of `rows_per_task` rows.
            (300, 40),
        ] {
            let pw = w + 2;
            let n = pw * (h + 2);
            let val = |i: usize, s: u32| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(s) % 1000) as f32 / 500.0 - 1.0
            };
            let mut wr = vec![0f32; n];
            let mut wd = vec![0f32; n];
            for y in 0..h {
                for x in 0..w {
                    let kp = (y + 1) * pw + x + 1;
                    wr[kp] = if x + 1 < w { val(kp, 1).abs() } else { 0.0 };
                    wd[kp] = if y + 1 < h { val(kp, 2).abs() } else { 0.0 };
                }
            }
            let rhs: Vec<[f32; 5]> = (0..w * h)
                .map(|k| {
                    [
                        val(k, 3),
                        val(k, 4),
                        val(k, 5),
                        0.2 + val(k, 6).abs(),
                        0.2 + val(k, 7).abs(),
                    ]
                })
                .collect();
            let mut du = vec![0f32; n];
            let mut dv = vec![0f32; n];
            for y in 0..h {
                for x in 0..w {
                    du[(y + 1) * pw + x + 1] = val(x + 7 * y, 8);
                    dv[(y + 1) * pw + x + 1] = val(x + 7 * y, 9);
                }
            }
            let sys = SorSystem {
                w,
                h,
                wr: &wr,
                wd: &wd,
                rhs: &rhs,
            };
            // The fast sweep on the red-black split of the same system, merged back.
            let rb = RedBlack::new(w, h);
            let split = |f: &[f32]| [0, 1].map(|c| rb.split_from(c, f, pw, pw + 1));
            let (wr_s, wd_s) = (split(&wr), split(&wd));
            let consts = [0, 1].map(|c| Scratch::from_vec(rb.split_rhs(c, &rhs)));
            let (mut su, mut sv) = (split(&du), split(&dv));
            let planes = SorPlanes {
                wr: &wr_s,
                wd: &wd_s,
                consts: &consts,
            };
            red_black_sor(&pulp::Arch::new(), &rb, &planes, [&mut su, &mut sv], 5, 1.6);
            red_black_sor_reference(&sys, &mut du, &mut dv, 5, 1.6);
            let interior = |f: &[f32]| -> Vec<f32> {
                (0..h).flat_map(|y| f[(y + 1) * pw + 1..][..w].to_vec()).collect()
            };
            let (mut mu, mut mv) = (vec![0f32; w * h], vec![0f32; w * h]);
            rb.merge_plain(&su, &mut mu);
            rb.merge_plain(&sv, &mut mv);
            assert_ne!(
                interior(&du),
                vec![0f32; w * h],
                "{w}x{h}: the sweeps move the increments"
            );
            assert_eq!((mu, mv), (interior(&du), interior(&dv)), "{w}x{h}");
        }
    }

    #[test]
    fn upsampling_to_the_field_equals_resize_then_scale() {
        let (sw, sh) = (13usize, 7usize);
        let u: Vec<f32> = (0..sw * sh)
            .map(|k| ((k * 37) % 23) as f32 * 0.37 - 3.0)
            .collect();
        let mut v: Vec<f32> = (0..sw * sh)
            .map(|k| ((k * 11) % 17) as f32 * -0.21 + 1.0)
            .collect();
        v[5] = f32::NAN;
        v[20] = 3e9;
        // Into a fresh field and into reused ones holding other vectors (same size, larger).
        let sizes = [(52usize, 28usize), (53, 30), (13, 7), (7, 3)];
        let reused = |w: usize, h: usize| {
            [
                FlowField::new(0, 0),
                FlowField::uniform(w, h, 9.0, -9.0),
                FlowField::uniform(w + 5, h + 2, 1.0, 1.0),
            ]
        };
        for ((w, h), before) in sizes.iter().flat_map(|&(w, h)| reused(w, h).map(|f| ((w, h), f))) {
            let field = upsample_to_field(&u, &v, (sw, sh), 4.0, (w, h), before);
            let (ru, rv) = (
                resize_linear(&u, sw, sh, 1, w, h),
                resize_linear(&v, sw, sh, 1, w, h),
            );
            let want = FlowField::from_planes(
                w,
                h,
                ru.iter().map(|a| a * 4.0).collect(),
                rv.iter().map(|a| a * 4.0).collect(),
            );
            assert!(
                field.valid().iter().any(|k| !k),
                "{w}x{h}: the bad vectors spread"
            );
            let bits =
                |f: &FlowField| -> Vec<u32> { f.u().iter().chain(f.v()).map(|x| x.to_bits()).collect() };
            assert_eq!(bits(&field), bits(&want), "{w}x{h}");
            assert_eq!(field.valid(), want.valid(), "{w}x{h}");
        }
    }

    #[test]
    fn level_flow_upscaling_equals_resize_then_double() {
        let (sw, sh) = (41usize, 23usize);
        let u: Vec<f32> = (0..sw * sh)
            .map(|k| ((k * 37) % 23) as f32 * 0.37 - 3.0)
            .collect();
        let v: Vec<f32> = (0..sw * sh)
            .map(|k| ((k * 11) % 17) as f32 * -0.21 + 1.0)
            .collect();
        // The pyramid's sizes (odd ones included), one that is no upscaling, and enough rows
        // for several tasks (`rows_per_task`).
        for (w, h) in [
            (82usize, 46usize),
            (83, 47),
            (41, 23),
            (7, 3),
            (160, 90),
            (320, 180),
        ] {
            let (gu, gv) = upscaled_level_flow(&u, &v, (sw, sh), (w, h));
            let bits = |p: &[f32]| -> Vec<u32> { p.iter().map(|x| x.to_bits()).collect() };
            let want = |p: &[f32]| -> Vec<u32> {
                resize_linear(p, sw, sh, 1, w, h)
                    .iter()
                    .map(|x| (x * 2.0).to_bits())
                    .collect()
            };
            assert_eq!(bits(&gu), want(&u), "u {w}x{h}");
            assert_eq!(bits(&gv), want(&v), "v {w}x{h}");
        }
    }

    #[test]
    fn tasks_split_rows_evenly_in_an_even_count() {
        for (w, h) in [
            (160usize, 90usize),
            (320, 180),
            (160, 120),
            (80, 45),
            (40, 22),
            (1, 1),
            (7, 4096),
        ] {
            let rows = rows_per_task(w, h);
            let tasks = h.div_ceil(rows);
            assert!(rows >= 1 && rows * w >= 1 << 11, "{w}x{h}: {rows} rows");
            if tasks > 1 {
                assert_eq!(tasks % 2, 0, "{w}x{h}: {tasks} tasks of {rows} rows");
                // The last task is at most one row per task short of the others.
                assert!(
                    h - (tasks - 1) * rows + tasks >= rows,
                    "{w}x{h}: {tasks} x {rows}"
                );
            }
        }
        assert_eq!(rows_per_task(160, 90), 23);
        assert_eq!(rows_per_task(80, 45), 52);
    }

    #[test]
    fn warp_by_flow_matches_a_plain_clamped_bilinear_read() {
        let (w, h) = (23usize, 17usize);
        let img = GrayImage::from_fn(w, h, |x, y| ((x * 37 + y * 91 + x * y * 7) % 256) as u8);
        let l1 = DisLevel::new(&img, 8, 4);
        // Flows inside, across and far beyond every border.
        let u: Vec<f32> = (0..w * h).map(|k| ((k * 13) % 29) as f32 * 1.7 - 24.0).collect();
        let v: Vec<f32> = (0..w * h).map(|k| ((k * 7) % 31) as f32 * -1.1 + 16.0).collect();
        let got = warped_by_flow(&l1, &u, &v);
        let px = |x: usize, y: usize| f32::from(img.get(x, y));
        for y in 0..h {
            for x in 0..w {
                let k = y * w + x;
                let sx = (x as f32 + u[k]).clamp(0.0, (w - 1) as f32);
                let sy = (y as f32 + v[k]).clamp(0.0, (h - 1) as f32);
                let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let want = (1.0 - fy) * ((1.0 - fx) * px(x0, y0) + fx * px(x1, y0))
                    + fy * ((1.0 - fx) * px(x0, y1) + fx * px(x1, y1));
                assert_eq!(got[k].to_bits(), want.to_bits(), "({x}, {y})");
            }
        }
    }

    #[test]
    fn fused_refinement_inputs_equal_the_plane_by_plane_pipeline() {
        scratch::with_private_pool(fused_inputs_checks);
    }

    fn fused_inputs_checks() {
        for (w, h) in [(1usize, 1usize), (2, 3), (3, 2), (17, 9), (40, 30)] {
            let val = |k: usize, s: usize| ((k * (31 + s) + 7 * s) % 23) as f32 * 0.37 - 4.0;
            let i0: Vec<f32> = (0..w * h).map(|k| val(k, 0)).collect();
            let i1w: Vec<f32> = (0..w * h).map(|k| val(k, 1) * 1.3).collect();
            let u: Vec<f32> = (0..w * h).map(|k| val(k, 2) * 0.1).collect();
            let v: Vec<f32> = (0..w * h).map(|k| val(k, 3) * -0.2).collect();
            let rb = RedBlack::new(w, h);
            // Dirty buffers in the pool: the fused pass must write every cell.
            for k in [1, DERIV_PLANES] {
                for _ in 0..6 {
                    drop(Scratch::from_vec(vec![f32::NAN; k * rb.len()]));
                }
            }
            let got = refinement_inputs(&pulp::Arch::new(), &rb, &i0, &i1w, &u, &v);
            // The same steps plane by plane: differences, means, split, products.
            let (i0x, i0y) = (central_diff(&i0, w, h, true), central_diff(&i0, w, h, false));
            let (i1x, i1y) = (central_diff(&i1w, w, h, true), central_diff(&i1w, w, h, false));
            let ix = zip_map(&i0x, &i1x, w, |a, b| 0.5 * (a + b));
            let iy = zip_map(&i0y, &i1y, w, |a, b| 0.5 * (a + b));
            let iz = zip_map(&i1w, &i0, w, |a, b| a - b);
            let ixx = central_diff(&ix, w, h, true);
            let ixy = central_diff(&ix, w, h, false);
            let iyy = central_diff(&iy, w, h, false);
            let ixz = zip_map(&i1x, &i0x, w, |a, b| a - b);
            let iyz = zip_map(&i1y, &i0y, w, |a, b| a - b);
            let derivs: Vec<[Scratch; 2]> = [&ix, &iy, &iz, &ixx, &ixy, &iyy, &ixz, &iyz]
                .iter()
                .map(|f| rb.split_plain(f))
                .collect();
            let bits = |f: &[f32]| -> Vec<u32> { f.iter().map(|x| x.to_bits()).collect() };
            for c in 0..2 {
                let len = rb.len();
                let mut products = [(); 5].map(|()| vec![0f32; len]);
                let [o0, o1, o2, o3, o4] = &mut products;
                products_of([3, 4, 5, 6, 7].map(|k| &derivs[k][c][..]), o0, o1, o2, o3, o4);
                let want: Vec<&[f32]> = derivs
                    .iter()
                    .map(|d| &d[c][..])
                    .chain(products.iter().map(|p| &p[..]))
                    .collect();
                let l = rb.stride;
                for (k, plane) in want.iter().enumerate() {
                    let fused: Vec<f32> = (0..h + 2)
                        .flat_map(|r| got.derivs[c][(DERIV_PLANES * r + k) * l..][..l].to_vec())
                        .collect();
                    assert_eq!(bits(&fused), bits(plane), "{w}x{h} colour {c} plane {k}");
                }
                assert_eq!(
                    bits(&got.base_u[c]),
                    bits(&rb.split_plain(&u)[c]),
                    "{w}x{h} u {c}"
                );
                assert_eq!(
                    bits(&got.base_v[c]),
                    bits(&rb.split_plain(&v)[c]),
                    "{w}x{h} v {c}"
                );
            }
            assert!(
                ixy.iter().chain(&iyz[..]).any(|&x| x != 0.0) || h < 2,
                "{w}x{h}: non-trivial"
            );
        }
    }

    #[test]
    fn central_diff_matches_the_plain_reference() {
        for (w, h) in [(1usize, 1usize), (2, 3), (3, 2), (17, 9)] {
            let f: Vec<f32> = (0..w * h).map(|k| ((k * 31) % 19) as f32 * 0.7 - 4.0).collect();
            for along_x in [true, false] {
                assert_eq!(
                    *central_diff(&f, w, h, along_x),
                    central_diff_reference(&f, w, h, along_x),
                    "{w}x{h} {along_x}"
                );
            }
        }
    }

    #[test]
    fn coarsest_scale_is_opencvs() {
        let d = Dis::default();
        assert_eq!(d.coarsest_scale(640, 480), 4);
        assert_eq!(d.coarsest_scale(1280, 720), 5);
        // C's truncation toward zero: log2(20 / 32) + 0.5 = -0.18 becomes 0.
        assert_eq!(d.coarsest_scale(20, 20), 0);
        assert_eq!(d.coarsest_scale(10, 10), -1);
    }

    #[test]
    fn presets_carry_opencvs_values() {
        let m =
            Dis::from_params(&crate::params::parse_key_values(&["preset=medium".into()]).unwrap()).unwrap();
        assert_eq!(
            (
                m.params.finest_scale,
                m.params.patch_stride,
                m.params.grad_descent_iterations
            ),
            (1, 3, 25)
        );
        let e = Dis::from_params(&crate::params::parse_key_values(&["patch_stride=9".into()]).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("patch_stride"), "{e}");
    }
}
