//! Image-processing kernels shared by the methods under test: filters, pyramids, gradients,
//! resampling. Each optimised kernel is tested against a plain reference version of itself.
//!
//! - [`filter`]: OpenCV border modes, Gaussian kernels (`getGaussianKernel`), separable and
//!   box filters.
//! - [`resize`]: bilinear resampling (`INTER_LINEAR`) and whole-factor area reduction.
//! - [`pyramid`]: `pyrDown` and Gaussian pyramids.
//! - [`gradient`]: 3x3 Sobel and Scharr derivatives.
//! - `pool`: bounded pools of plane buffers reused across calls (process-wide or per method).
//! - `prefetch`: a cache hint for kernels whose input streams come from beyond L2.

pub mod filter;
pub mod gradient;
pub mod integral;
pub(crate) mod pool;
pub(crate) mod prefetch;
pub mod pyramid;
pub mod resize;
