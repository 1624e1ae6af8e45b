//! A software prefetch hint for the kernels whose input streams come from beyond the L2
//! cache. The hardware prefetchers follow a few sequential streams; a kernel that reads a
//! second-frame row at flow-displaced positions, plus its first-frame row, its flow row and
//! its output, has more fresh streams than they track, and at 1280x720 (a 5-channel
//! expansion row is 25 KB, a frame's expansion 18 MB) its loads stalled on L3. A hint a row
//! ahead hides that latency; it changes no value.
//!
//! This is the crate's one `unsafe` block (the workspace denies `unsafe_code`): the
//! intrinsic is `unsafe` to call, though it can neither fault nor read memory
//! architecturally, whatever the address.

/// Asks the caches for the line holding `p`. `p` may point anywhere (past the end of a
/// slice, or nowhere): a prefetch never faults. Build `p` with `wrapping_add`, which is
/// defined for any offset. A no-op off x86-64.
#[inline(always)]
#[allow(unsafe_code)]
pub(crate) fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `prefetcht0` is a hint: it reads nothing architecturally, cannot fault for
    // any address, and has no effect on memory or on program values.
    unsafe {
        core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(p.cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}
