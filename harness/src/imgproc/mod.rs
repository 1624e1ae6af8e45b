//! Image-processing kernels shared by the methods under test: filters, pyramids, gradients,
//! resampling. Each optimised kernel is tested against a plain reference version of itself.
