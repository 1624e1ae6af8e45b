//! Pools of plane buffers, reused across calls instead of freshly allocated.
//!
//! A method that allocates its planes per call pays for fresh memory every time: the
//! allocator zero-fills it (`vec![0; n]`) and the kernel faults its pages in, about a tenth of
//! Lucas-Kanade's time here. A buffer taken from a pool keeps its old values, so
//! [`Pool::take`] is for callers that overwrite every element (or clear what they do not).
//! A [`Pool`] is bounded in count and bytes and drops its smallest buffers first when full.
//! Pools never change a result: callers treat a taken buffer as holding arbitrary values.
//!
//! The process-wide pools behind [`take`] and [`give`] (one per element type, shared by all
//! threads) serve Lucas-Kanade and the corner detector; Farneback keeps [`Pool`]s of its own
//! in the method (`farneback_kernels::BufferPool`), freed with it.

use std::sync::{Mutex, PoisonError};

/// A bounded pool of buffers of `T` (one lock per take or give, a few per call).
#[derive(Debug)]
pub(crate) struct Pool<T> {
    kept: Mutex<Vec<Vec<T>>>,
    max_buffers: usize,
    max_bytes: usize,
}

impl<T: Copy + Default> Pool<T> {
    /// An empty pool keeping at most `max_buffers` buffers and `max_bytes` bytes.
    pub(crate) const fn new(max_buffers: usize, max_bytes: usize) -> Self {
        Self {
            kept: Mutex::new(Vec::new()),
            max_buffers,
            max_bytes,
        }
    }

    /// A buffer of `len` elements with unspecified (old) values: the smallest kept one that
    /// holds `len` (and at most about twice that), or a new zeroed one.
    pub(crate) fn take(&self, len: usize) -> Vec<T> {
        let mut kept = self.kept.lock().unwrap_or_else(PoisonError::into_inner);
        let best = (0..kept.len())
            .filter(|&i| (len..=2 * len + 4096).contains(&kept[i].len()))
            .min_by_key(|&i| kept[i].len());
        let reused = best.map(|i| kept.swap_remove(i));
        drop(kept);
        match reused {
            Some(mut buf) => {
                buf.truncate(len);
                buf
            }
            None => vec![T::default(); len],
        }
    }

    /// `len` zeros (a kept buffer, cleared).
    pub(crate) fn zeros(&self, len: usize) -> Vec<T> {
        let mut buf = self.take(len);
        buf.fill(T::default());
        buf
    }

    /// Keeps a buffer for a later [`Self::take`] (or frees it when it is too large to keep).
    pub(crate) fn give(&self, buf: Vec<T>) {
        let bytes_of = |v: &Vec<T>| v.len() * std::mem::size_of::<T>();
        if buf.is_empty() || bytes_of(&buf) > self.max_bytes {
            return;
        }
        let mut kept = self.kept.lock().unwrap_or_else(PoisonError::into_inner);
        kept.push(buf);
        let mut bytes: usize = kept.iter().map(bytes_of).sum();
        while kept.len() > self.max_buffers || bytes > self.max_bytes {
            let Some(smallest) = (0..kept.len()).min_by_key(|&i| kept[i].len()) else {
                break;
            };
            bytes -= bytes_of(&kept.swap_remove(smallest));
        }
    }
}

/// Buffers kept per element type at most, process-wide.
const MAX_BUFFERS: usize = 64;
/// Bytes kept per element type at most, process-wide.
const MAX_BYTES: usize = 64 << 20;

/// An element type with a process-wide pool.
pub(crate) trait Pooled: Copy + Default + Send + 'static {
    /// The process-wide pool of this element type.
    fn pool() -> &'static Pool<Self>;
}

macro_rules! pooled {
    ($($t:ty => $name:ident),*) => {$(
        static $name: Pool<$t> = Pool::new(MAX_BUFFERS, MAX_BYTES);
        impl Pooled for $t {
            fn pool() -> &'static Pool<Self> {
                &$name
            }
        }
    )*};
}

pooled!(u8 => POOL_U8, i16 => POOL_I16, f32 => POOL_F32);
// A type of its own for the pool's test, which the crate's other tests (running in parallel,
// sharing the pools) never touch.
#[cfg(test)]
pooled!(u64 => POOL_U64_TEST);

/// [`Pool::take`] from the process-wide pool of `T`.
pub(crate) fn take<T: Pooled>(len: usize) -> Vec<T> {
    T::pool().take(len)
}

/// [`Pool::give`] to the process-wide pool of `T`.
pub(crate) fn give<T: Pooled>(buf: Vec<T>) {
    T::pool().give(buf);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_buffer_comes_back_at_the_asked_length_and_small_requests_do_not_take_it() {
        let mut a = take::<u64>(50_000);
        assert_eq!(a.len(), 50_000);
        a.fill(7);
        let ptr = a.as_ptr();
        give(a);
        let b = take::<u64>(40_000);
        assert_eq!((b.as_ptr(), b.len()), (ptr, 40_000));
        assert!(b.iter().all(|&v| v == 7), "old values are kept");
        give(b);
        let c = take::<u64>(100);
        assert_ne!(c.as_ptr(), ptr);
        assert_eq!(c, vec![0; 100], "a new buffer is zeroed");
        let d = take::<u64>(40_000);
        assert_eq!(d.as_ptr(), ptr);
    }
}
