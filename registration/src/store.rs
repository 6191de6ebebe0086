//! The arrays of a [`crate::surface::Surface`]: each one either a vector of its own (a surface
//! built from a model file) or a view into the bytes of a prepared model, used where they lie.
//!
//! A prepared model is mapped from its file ([`Bytes::Mapped`]): its arrays are then the page
//! cache's pages, which the kernel maps in 64 KiB at a fault, where copying them into vectors
//! faulted in every 4 KiB page of fresh memory (on this VM ~3.5 µs a page: a prepared femur's
//! 2.6 MB took ~3 ms to read that way and takes ~0.5 ms mapped; docs/registration.md, *Speed*).

use bytemuck::Pod;
use std::fmt;
use std::ops::Deref;
use std::sync::Arc;

/// A prepared model's bytes, whole (header included), which [`Store`]s view.
#[derive(Debug)]
pub(crate) enum Bytes {
    /// The file, mapped read-only (page-aligned).
    Mapped(memmap2::Mmap),
    /// A copy in memory, in 8-byte words so that every array's alignment holds (`len` bytes).
    Heap { words: Vec<u64>, len: usize },
}

impl Bytes {
    /// `bytes` copied into 8-byte-aligned memory.
    pub(crate) fn copied(bytes: &[u8]) -> Bytes {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Bytes::Heap {
            words,
            len: bytes.len(),
        }
    }

    /// The bytes.
    pub(crate) fn as_slice(&self) -> &[u8] {
        match self {
            Bytes::Mapped(m) => m,
            Bytes::Heap { words, len } => &bytemuck::cast_slice(words)[..*len],
        }
    }
}

/// An array of `T`: owned, or `len` elements at `offset` in shared [`Bytes`] (checked to fit
/// and to be aligned when made, so reading it cannot fail). Reads as a slice; [`Store::to_mut`]
/// gives a vector to change (copying a view first).
#[derive(Clone)]
pub(crate) struct Store<T: Pod> {
    /// The elements when there is no view.
    own: Vec<T>,
    view: Option<View>,
}

/// Where a view's elements are.
#[derive(Debug, Clone)]
struct View {
    bytes: Arc<Bytes>,
    offset: usize,
    len: usize,
}

impl View {
    #[inline]
    fn slice<T: Pod>(&self) -> &[T] {
        // Checked to fit and to be aligned in `Store::view`; the bytes never change.
        bytemuck::cast_slice(
            &self.bytes.as_slice()[self.offset..self.offset + self.len * size_of::<T>()],
        )
    }
}

impl<T: Pod> Store<T> {
    /// `len` elements of `T` at byte `offset` of `bytes`, or `None` when they do not fit or are
    /// not aligned for `T`.
    pub(crate) fn view(bytes: &Arc<Bytes>, offset: usize, len: usize) -> Option<Store<T>> {
        let end = len
            .checked_mul(size_of::<T>())
            .and_then(|n| n.checked_add(offset))?;
        let slice = bytes.as_slice().get(offset..end)?;
        bytemuck::try_cast_slice::<u8, T>(slice).ok()?;
        Some(Store {
            own: Vec::new(),
            view: Some(View {
                bytes: Arc::clone(bytes),
                offset,
                len,
            }),
        })
    }

    /// The elements as a vector of their own, to change (a view's copied first).
    #[cfg(test)]
    pub(crate) fn to_mut(&mut self) -> &mut Vec<T> {
        if let Some(v) = self.view.take() {
            self.own = v.slice().to_vec();
        }
        &mut self.own
    }
}

impl<T: Pod> From<Vec<T>> for Store<T> {
    fn from(own: Vec<T>) -> Self {
        Store { own, view: None }
    }
}

impl<T: Pod> Deref for Store<T> {
    type Target = [T];

    #[inline]
    fn deref(&self) -> &[T] {
        match &self.view {
            None => &self.own,
            Some(v) => v.slice(),
        }
    }
}

impl<T: Pod + PartialEq> PartialEq for Store<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: Pod> fmt::Debug for Store<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.view.is_some() { "view" } else { "owned" };
        write!(f, "Store({kind}, {} elements)", self.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_reads_the_bytes_it_was_made_over_and_a_change_copies_it_first() {
        let mut file = vec![0u8; 8];
        for x in [1.5f64, -2.0, 3.25] {
            file.extend_from_slice(&x.to_le_bytes());
        }
        let bytes = Arc::new(Bytes::copied(&file));
        let mut s = Store::<f64>::view(&bytes, 8, 3).unwrap();
        assert_eq!(&*s, &[1.5, -2.0, 3.25]);
        s.to_mut()[1] = 7.0;
        assert_eq!(&*s, &[1.5, 7.0, 3.25]);
        // The bytes are as they were for every other view.
        assert_eq!(
            &*Store::<f64>::view(&bytes, 8, 3).unwrap(),
            &[1.5, -2.0, 3.25]
        );
    }

    #[test]
    fn a_view_that_does_not_fit_or_is_misaligned_is_refused() {
        let bytes = Arc::new(Bytes::copied(&[0u8; 32]));
        assert!(Store::<f64>::view(&bytes, 0, 4).is_some());
        assert!(Store::<f64>::view(&bytes, 8, 4).is_none());
        assert!(Store::<f64>::view(&bytes, 4, 1).is_none());
        assert!(Store::<f64>::view(&bytes, usize::MAX, 2).is_none());
        assert!(Store::<f64>::view(&bytes, 0, usize::MAX).is_none());
    }
}
