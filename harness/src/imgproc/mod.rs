//! Image-processing kernels shared by the methods under test: filters, pyramids, gradients,
//! resampling. Each optimised kernel is tested against a plain reference version of itself.
//!
//! - [`filter`]: OpenCV border modes, Gaussian kernels (`getGaussianKernel`), separable and
//!   box filters.
//! - [`resize`]: bilinear resampling (`INTER_LINEAR`) and whole-factor area reduction.
//! - [`pyramid`]: `pyrDown` and Gaussian pyramids.
//! - [`gradient`]: 3x3 Sobel and Scharr derivatives.

pub mod filter;
pub mod gradient;
pub mod integral;
pub mod pyramid;
pub mod resize;
