//! [`SavedBytes`]: a saved team map as it comes out of
//! [`TeamMap::save`](super::TeamMap::save), piece by piece ([`SavedPiece`]:
//! the top, the global map's head, a piece per chunk of its ids, then one
//! per robot),
//! each piece's bytes kept as the
//! [`Segments`] they were made in, so that a large map is never copied
//! into one buffer to be stored.

use std::borrow::Cow;

use crate::graph::RobotName;

/// Bytes held as the segments they were made in: joined, they are one piece
/// of a saved map ([`SavedPiece`]). A large part is never copied into one
/// buffer with the rest to be stored.
#[derive(Debug, Default)]
pub struct Segments {
    segments: Vec<Vec<u8>>,
    // Whether the last segment takes small writes (it is not a large part).
    open: bool,
    len: usize,
}

impl Segments {
    pub(super) fn push_small(&mut self, bytes: &[u8]) {
        self.len += bytes.len();
        match self.segments.last_mut() {
            Some(last) if self.open => last.extend_from_slice(bytes),
            _ => {
                self.segments.push(bytes.to_vec());
                self.open = true;
            }
        }
    }

    pub(super) fn push_large(&mut self, bytes: Vec<u8>) {
        self.len += bytes.len();
        self.segments.push(bytes);
        self.open = false;
    }

    // `bytes` as postcard writes a byte string: its length, then it.
    pub(super) fn length_prefixed(bytes: Vec<u8>) -> Result<Self, postcard::Error> {
        let mut out = Self::default();
        out.push_small(&postcard::to_stdvec(&bytes.len())?);
        out.push_large(bytes);
        Ok(out)
    }

    /// The bytes' length.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no bytes (never, for a saved map).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The segments, in order.
    pub fn segments(&self) -> &[Vec<u8>] {
        &self.segments
    }

    /// The bytes in parts of `size` (the last one shorter), as one buffer
    /// cut up would give them; a part within one segment is borrowed.
    pub fn parts(&self, size: usize) -> Vec<Cow<'_, [u8]>> {
        let size = size.max(1);
        self.parts_in(size, 0..self.len.div_ceil(size))
    }

    /// The parts of [`Self::parts`] numbered in `range` only, made without
    /// the others (a large piece stored a few parts at a time).
    pub fn parts_in(&self, size: usize, range: std::ops::Range<usize>) -> Vec<Cow<'_, [u8]>> {
        let size = size.max(1);
        let end = range.end.min(self.len.div_ceil(size));
        let mut out = Vec::with_capacity(end.saturating_sub(range.start));
        // The segment holding byte `at` and where it begins, moved on only.
        let (mut seg, mut seg_start) = (0usize, 0usize);
        for i in range.start..end {
            let (from, to) = (i * size, ((i + 1) * size).min(self.len));
            while seg_start + self.segments[seg].len() <= from {
                seg_start += self.segments[seg].len();
                seg += 1;
            }
            let first = &self.segments[seg];
            if to <= seg_start + first.len() {
                out.push(Cow::Borrowed(&first[from - seg_start..to - seg_start]));
                continue;
            }
            let mut part = Vec::with_capacity(to - from);
            let (mut k, mut k_start) = (seg, seg_start);
            while k_start < to {
                let s = &self.segments[k];
                let lo = from.max(k_start) - k_start;
                let hi = to.min(k_start + s.len()) - k_start;
                part.extend_from_slice(&s[lo..hi]);
                k_start += s.len();
                k += 1;
            }
            out.push(Cow::Owned(part));
        }
        out
    }

    /// The bytes in one buffer.
    pub fn to_vec(&self) -> Vec<u8> {
        self.segments.concat()
    }
}

/// Which part of a map a piece of its saved form holds, besides the top
/// (the form, the anchor and the counts: first, and always saved).
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PieceKey {
    /// The global map's head: its next id, the order of its query rows and
    /// of its matching buckets' rows.
    Head,
    /// The global map's nodes and edges of one chunk of ids (numbered
    /// `chunk_of(id)`, `global_map/saved.rs`).
    Chunk(u64),
    /// One robot.
    Robot(RobotName),
}

impl std::fmt::Display for PieceKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Head => write!(f, "the global map's head"),
            Self::Chunk(c) => write!(f, "chunk {c} of the global map"),
            Self::Robot(r) => write!(f, "robot {r}"),
        }
    }
}

/// One piece of a saved map: the top (the form, the anchor, the counts),
/// the global map's head, one chunk of the global map, or one robot. A map's
/// saved bytes are its pieces' joined in order.
#[derive(Debug)]
pub struct SavedPiece {
    pub(super) key: Option<PieceKey>,
    pub(super) edit: u64,
    pub(super) bytes: Option<Segments>,
}

impl SavedPiece {
    /// The part it holds (None: the top, which comes first).
    pub fn key(&self) -> Option<&PieceKey> {
        self.key.as_ref()
    }

    /// The robot it is, if it is one.
    pub fn robot(&self) -> Option<&RobotName> {
        match &self.key {
            Some(PieceKey::Robot(r)) => Some(r),
            _ => None,
        }
    }

    /// The part's edit stamp as saved: the same stamp, the same bytes
    /// (never 0 but for the top's).
    pub fn edit(&self) -> u64 {
        self.edit
    }

    /// Its bytes; None when left out because they were saved before
    /// (`saved_before`, [`TeamMap::save_leaving_out`](super::TeamMap::save_leaving_out)).
    pub fn bytes(&self) -> Option<&Segments> {
        self.bytes.as_ref()
    }
}

/// A saved team map, piece by piece.
#[derive(Debug)]
pub struct SavedBytes {
    pub(super) pieces: Vec<SavedPiece>,
}

impl SavedBytes {
    /// The pieces, in order.
    pub fn pieces(&self) -> &[SavedPiece] {
        &self.pieces
    }

    /// The bytes of the pieces made this time.
    pub fn len(&self) -> usize {
        self.pieces
            .iter()
            .filter_map(|p| p.bytes.as_ref())
            .map(Segments::len)
            .sum()
    }

    /// Whether no piece was made (never: the top always is).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The bytes [`TeamMap::load`](super::TeamMap::load) reads; None if a
    /// piece was left out.
    pub fn to_vec(&self) -> Option<Vec<u8>> {
        let mut out = Vec::with_capacity(self.len());
        for p in &self.pieces {
            out.extend(p.bytes.as_ref()?.to_vec());
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_cut_the_joined_bytes_whatever_the_segments() {
        let mut saved = Segments::default();
        saved.push_small(&[1, 2]);
        saved.push_small(&[3]);
        saved.push_large((10..30).collect());
        saved.push_small(&[4]);
        saved.push_large(vec![5; 7]);
        saved.push_small(&[6, 7, 8]);
        let joined = saved.to_vec();
        assert_eq!(saved.len(), joined.len());
        // Small writes after one another share a segment.
        assert_eq!(saved.segments().len(), 5);
        for size in [1, 2, 3, 5, 8, 20, 64] {
            let pieces = saved.parts(size);
            assert_eq!(pieces.concat(), joined, "pieces of {size}");
            let cut: Vec<&[u8]> = joined.chunks(size).collect();
            assert_eq!(
                pieces.iter().map(|p| p.len()).collect::<Vec<_>>(),
                cut.iter().map(|c| c.len()).collect::<Vec<_>>(),
                "pieces of {size}"
            );
        }
    }

    #[test]
    fn parts_in_a_range_are_those_parts_of_all() {
        let mut saved = Segments::default();
        saved.push_small(&[1, 2]);
        saved.push_large((10..30).collect());
        saved.push_small(&[4]);
        saved.push_large(vec![5; 7]);
        for size in [1, 3, 8, 64] {
            let all = saved.parts(size);
            for (a, b) in [(0, 1), (1, 3), (2, all.len()), (0, all.len() + 5)] {
                let some = saved.parts_in(size, a..b);
                assert_eq!(
                    some,
                    all[a.min(all.len())..b.min(all.len())],
                    "{size}: {a}..{b}"
                );
            }
        }
    }
}
