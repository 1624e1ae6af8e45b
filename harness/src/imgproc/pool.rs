//! Process-wide pools of plane buffers, reused across calls instead of freshly allocated.
//!
//! A method that allocates its planes per call pays for fresh memory every time: the
//! allocator zero-fills it (`vec![0; n]`) and the kernel faults its pages in, about a tenth of
//! Lucas-Kanade's time here. A buffer taken from a pool keeps its old values, so [`take`] is
//! for callers that overwrite every element (or clear what they do not). The pools are
//! shared by all threads (one lock per take or give, a few per call), bounded in count and
//! bytes, and drop their smallest buffers first when full. They never change a result:
//! callers treat a taken buffer as holding arbitrary values.

use std::sync::Mutex;

/// Buffers kept per element type at most.
const MAX_BUFFERS: usize = 64;
/// Bytes kept per element type at most.
const MAX_BYTES: usize = 64 << 20;

/// An element type with its own pool.
pub(crate) trait Pooled: Copy + Default + Send + 'static {
    /// The pool of this element type.
    fn pool() -> &'static Mutex<Vec<Vec<Self>>>;
}

macro_rules! pooled {
    ($($t:ty => $name:ident),*) => {$(
        static $name: Mutex<Vec<Vec<$t>>> = Mutex::new(Vec::new());
        impl Pooled for $t {
            fn pool() -> &'static Mutex<Vec<Vec<Self>>> {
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

/// A buffer of `len` elements with unspecified (old) values: the smallest pooled one that holds
/// `len` (and at most about twice that), or a new zeroed one.
pub(crate) fn take<T: Pooled>(len: usize) -> Vec<T> {
    let reused = T::pool().lock().ok().and_then(|mut pool| {
        let best = (0..pool.len())
            .filter(|&i| (len..=2 * len + 4096).contains(&pool[i].len()))
            .min_by_key(|&i| pool[i].len())?;
        Some(pool.swap_remove(best))
    });
    match reused {
        Some(mut buf) => {
            buf.truncate(len);
            buf
        }
        None => vec![T::default(); len],
    }
}

/// Returns a buffer to its pool (or frees it when it is too large to keep).
pub(crate) fn give<T: Pooled>(buf: Vec<T>) {
    let bytes_of = |v: &Vec<T>| v.len() * std::mem::size_of::<T>();
    if buf.is_empty() || bytes_of(&buf) > MAX_BYTES {
        return;
    }
    let Ok(mut pool) = T::pool().lock() else {
        return;
    };
    pool.push(buf);
    let mut bytes: usize = pool.iter().map(bytes_of).sum();
    while pool.len() > MAX_BUFFERS || bytes > MAX_BYTES {
        let Some(smallest) = (0..pool.len()).min_by_key(|&i| pool[i].len()) else {
            break;
        };
        bytes -= bytes_of(&pool.swap_remove(smallest));
    }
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
