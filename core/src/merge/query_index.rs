//! [`QueryIndex`]: the global nodes' query features, the one copy of each,
//! as the rows of a matrix that a query scans.
//!
//! - Rows live in chunks of [`CHUNK_ROWS`], each behind an `Arc`: a
//!   [`QueryRows`] snapshot is a clone of the chunk list (a few thousand
//!   pointer copies at 1e6 nodes), so a query scans it with no lock held while
//!   the writer goes on; a write to a chunk a snapshot still holds copies
//!   that chunk first (`Arc::make_mut`), and only that one. Every write
//!   stamps its chunk, so that a follower (the ANN index) finds what changed
//!   by comparing stamps, without holding the rows.
//! - Each row is kept as int8 codes with a per-row scale, and exactly: a
//!   raw feature as it came off the wire ([`QueryRow::Wire`]) by its bytes,
//!   which are its codes, and the scale and norm that make its floats
//!   (a quarter of the floats' memory; the bytes are the robot graph
//!   node's own `Arc`, shared, not copied), any other as f32, its codes
//!   with the chunk's other float rows' codes, one after another. A query
//!   scans the codes (a quarter of the memory traffic; a raw row's bytes,
//!   apart on the heap, fetched a few rows ahead), keeps a short list in a
//!   bounded heap, and re-ranks the short list exactly, so its top k are the
//!   exact top k unless one of them fell outside the short list by more than
//!   the codes' error. [`ScanMode::Exact`] scores every row exactly.
//! - The inner loops (the int8 scan here, `vector::dot` for the exact
//!   scores) are compiled for several instruction sets and chosen at run
//!   time (`multiversion`: AVX-512, AVX2, NEON, or the baseline).

use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

use rustc_hash::FxHashMap as HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering as AtomicOrdering};

use multiversion::multiversion;

use crate::graph::QuantizedFeature;
use crate::vector::{PREFETCH_AHEAD, dot, dot_i8, prefetch};

/// Rows per chunk: the unit a snapshot shares and a write copies (a chunk
/// of f32 rows at 384 dims is about 1 MB; a raw row is a pointer to its bytes).
pub const CHUNK_ROWS: usize = 512;

// A chunk's row numbers fit the u16 its float codes name their row by.
const _: () = assert!(CHUNK_ROWS <= 1 << 16);

/// Re-ranked short list of a quantized scan: this many times `k`, and at
/// least [`MIN_SHORTLIST`].
const SHORTLIST_FACTOR: usize = 4;
/// The smallest short list.
const MIN_SHORTLIST: usize = 64;

// The short list of a top-`k` quantized scan, re-ranked exactly.
fn shortlist(k: usize) -> usize {
    (k * SHORTLIST_FACTOR).max(MIN_SHORTLIST)
}

/// How a query scores the rows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ScanMode {
    /// int8 codes, then the short list re-ranked exactly (the default).
    #[default]
    Quantized,
    /// Every row in f32.
    Exact,
}

/// A row as given to [`QueryIndex::upsert_row`].
#[derive(Clone, Copy, Debug)]
pub enum QueryRow<'a> {
    /// The floats.
    Floats(&'a [f32]),
    /// A raw feature as the wire carries it: held as its bytes (the same
    /// `Arc`, not a copy), its floats those [`QuantizedFeature::values`] gives.
    Wire(&'a QuantizedFeature),
}

// A row apart from its place: what is put in a chunk and taken out of it.
enum Row {
    // A raw feature, its bytes shared with the robot graph's node (one
    // copy): they are its codes, and its floats `QuantizedFeature::values`.
    Wire(QuantizedFeature),
    // The floats and their codes (`quantize`).
    Floats { floats: Box<[f32]>, codes: Vec<i8> },
}

impl Row {
    // `row` as held, and its codes' scale (code × scale ≈ value).
    fn of(row: QueryRow<'_>) -> (Self, f32) {
        match row {
            QueryRow::Floats(f) => {
                let mut codes = vec![0i8; f.len()];
                let scale = quantize(f, &mut codes);
                let floats = f.into();
                (Self::Floats { floats, codes }, scale)
            }
            QueryRow::Wire(q) => (Self::Wire(q.clone()), q.scale / 127.0 / q.norm),
        }
    }
}

// How a chunk holds a row: a raw one by its (shared) bytes, any other by its
// floats and its codes' place among the chunk's float codes, which lie one
// after another (a scan of them is one run of memory).
#[derive(Clone, Debug)]
enum Held {
    Wire(QuantizedFeature),
    Floats { floats: Box<[f32]>, at: u32 },
}

impl Held {
    // The exact floats.
    fn exact(&self) -> Cow<'_, [f32]> {
        match self {
            Self::Wire(q) => Cow::Owned(q.values()),
            Self::Floats { floats, .. } => Cow::Borrowed(floats),
        }
    }

    // `query`'s dot product with the exact floats (a wire row's summed from
    // its bytes, its factor taken out).
    fn exact_dot(&self, query: &[f32]) -> f32 {
        match self {
            Self::Wire(q) => dot_i8(query, &q.bytes) / 127.0 * q.scale / q.norm,
            Self::Floats { floats, .. } => dot(query, floats),
        }
    }
}

#[derive(Clone, Debug, Default)]
struct Chunk {
    // Taken from `STAMPS` at every write: a chunk whose stamp a follower
    // saw is the same rows ([`QueryRows::changes_since`]).
    stamp: u64,
    ids: Vec<u64>,
    rows: Vec<Held>,
    // Row r's codes × scales[r] ≈ its exact floats; side by side, for the scan.
    scales: Vec<f32>,
    // The float rows' codes, row after row: the `at`-th is of row owner[at].
    codes: Vec<i8>,
    owner: Vec<u16>,
}

impl Chunk {
    // Row r's codes.
    fn codes(&self, r: usize, dim: usize) -> &[i8] {
        match &self.rows[r] {
            Held::Wire(q) => &q.bytes,
            Held::Floats { at, .. } => {
                let at = *at as usize;
                &self.codes[at * dim..(at + 1) * dim]
            }
        }
    }

    // Holds `row` as row r (a new last row when r is the length).
    fn put(&mut self, r: usize, (row, scale): (Row, f32), dim: usize) {
        if r < self.rows.len() {
            self.release(r, dim);
        }
        let held = match row {
            Row::Wire(q) => Held::Wire(q),
            Row::Floats { floats, codes } => {
                let at = self.owner.len() as u32;
                self.codes.extend_from_slice(&codes);
                // A chunk holds at most CHUNK_ROWS rows, which u16 counts.
                self.owner.push(r as u16);
                Held::Floats { floats, at }
            }
        };
        if r < self.rows.len() {
            self.rows[r] = held;
            self.scales[r] = scale;
        } else {
            self.rows.push(held);
            self.scales.push(scale);
        }
    }

    // Takes the last row out: its id, the row and its codes' scale.
    fn take_last(&mut self, dim: usize) -> Option<(u64, Row, f32)> {
        let r = self.rows.len().checked_sub(1)?;
        // A float row's codes are copied out before its place is given up.
        let codes = match self.rows[r] {
            Held::Floats { .. } => self.codes(r, dim).to_vec(),
            Held::Wire(_) => Vec::new(),
        };
        self.release(r, dim);
        let (id, held, scale) = (self.ids.pop()?, self.rows.pop()?, self.scales.pop()?);
        let row = match held {
            Held::Wire(q) => Row::Wire(q),
            Held::Floats { floats, .. } => Row::Floats { floats, codes },
        };
        Some((id, row, scale))
    }

    // Frees row r's place among the float codes (the last float row's codes
    // move into it); the row itself stays, to be replaced or dropped.
    fn release(&mut self, r: usize, dim: usize) {
        let Held::Floats { at, .. } = self.rows[r] else {
            return;
        };
        let at = at as usize;
        let last = self.owner.len() - 1;
        if at != last {
            self.codes
                .copy_within(last * dim..(last + 1) * dim, at * dim);
            let moved = self.owner[last];
            self.owner[at] = moved;
            if let Held::Floats { at: a, .. } = &mut self.rows[moved as usize] {
                *a = at as u32;
            }
        }
        self.owner.pop();
        self.codes.truncate(last * dim);
    }
}

/// Stamps of chunk writes, unique in the process (so that a chunk of one
/// index never passes for a chunk of another, such as a rebuilt map's).
static STAMPS: AtomicU64 = AtomicU64::new(1);

// The chunk `c` of `chunks`, to write (copied first when a snapshot holds
// it), with a new stamp.
fn write(chunks: &mut [Arc<Chunk>], c: usize) -> &mut Chunk {
    let ch = Arc::make_mut(&mut chunks[c]);
    ch.stamp = STAMPS.fetch_add(1, AtomicOrdering::Relaxed);
    ch
}

/// What a follower of an index last saw of it: each chunk's stamp and ids
/// ([`QueryRows::changes_since`]); holds no rows.
#[derive(Clone, Debug, Default)]
pub struct SeenRows {
    chunks: Vec<(u64, Vec<u64>)>,
}

/// An immutable view of the rows: what a query scans.
#[derive(Clone, Debug, Default)]
pub struct QueryRows {
    dim: usize,
    len: usize,
    chunks: Vec<Arc<Chunk>>,
}

/// The query features by id (mutable; [`Self::snapshot`] for queries).
#[derive(Clone, Debug, Default)]
pub struct QueryIndex {
    rows: QueryRows,
    slot_of: HashMap<u64, usize>,
}

/// The rows written and removed since a follower last looked
/// ([`QueryRows::changes_since`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RowChanges {
    /// Slots (in these rows) of every row that may have changed: the rows
    /// of the chunks written since.
    pub slots: Vec<usize>,
    /// Ids that are gone, sorted.
    pub gone: Vec<u64>,
}

/// A scored row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scored {
    /// The row's id.
    pub id: u64,
    /// Dot product with the query.
    pub score: f32,
}

impl Eq for Scored {}

// Greater is better: the higher score, then the lower id.
impl Ord for Scored {
    fn cmp(&self, o: &Self) -> Ordering {
        self.score.total_cmp(&o.score).then(o.id.cmp(&self.id))
    }
}

impl PartialOrd for Scored {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// The `k` best of a stream of scores, in a heap whose top is the worst kept.
struct TopK {
    k: usize,
    heap: BinaryHeap<std::cmp::Reverse<(Scored, usize)>>,
}

impl TopK {
    fn new(k: usize) -> Self {
        Self {
            k,
            heap: BinaryHeap::with_capacity(k + 1),
        }
    }

    // The score a row must beat to enter.
    fn bar(&self) -> Option<Scored> {
        (self.heap.len() == self.k)
            .then(|| self.heap.peek().map(|r| r.0.0))
            .flatten()
    }

    fn offer(&mut self, s: Scored, slot: usize) {
        if self.k == 0 {
            return;
        }
        if self.heap.len() < self.k {
            self.heap.push(std::cmp::Reverse((s, slot)));
        } else if self.bar().is_some_and(|b| s > b) {
            self.heap.pop();
            self.heap.push(std::cmp::Reverse((s, slot)));
        }
    }

    // Best first.
    fn into_sorted(self) -> Vec<(Scored, usize)> {
        let mut v: Vec<_> = self.heap.into_iter().map(|r| r.0).collect();
        v.sort_by_key(|s| std::cmp::Reverse(s.0));
        v
    }
}

impl QueryIndex {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.rows.len == 0
    }

    /// The row length (0 before the first row).
    pub fn dim(&self) -> usize {
        self.rows.dim
    }

    /// The exact feature of `id`.
    pub fn get(&self, id: u64) -> Option<Cow<'_, [f32]>> {
        let &slot = self.slot_of.get(&id)?;
        Some(self.rows.exact(slot))
    }

    /// The bytes `id`'s row is held as, when it is a raw feature's.
    #[cfg(test)]
    pub(crate) fn wire_bytes(&self, id: u64) -> Option<&Arc<[i8]>> {
        let (c, r) = QueryRows::at(*self.slot_of.get(&id)?);
        match &self.rows.chunks[c].rows[r] {
            Held::Wire(q) => Some(&q.bytes),
            Held::Floats { .. } => None,
        }
    }

    /// The slot (row number in [`Self::snapshot`]) of `id`.
    pub fn slot(&self, id: u64) -> Option<usize> {
        self.slot_of.get(&id).copied()
    }

    /// The ids in slot order (the order a rebuild must upsert them in to
    /// give every row its slot again).
    pub fn ids_in_slot_order(&self) -> impl Iterator<Item = u64> + '_ {
        self.rows.chunks.iter().flat_map(|c| c.ids.iter().copied())
    }

    /// The rows as they are now; later writes do not change it.
    pub fn snapshot(&self) -> QueryRows {
        self.rows.clone()
    }

    /// Inserts or replaces the feature of `id`; false (and no row for `id`)
    /// when its length differs from the rows already held.
    pub fn upsert(&mut self, id: u64, feature: &[f32]) -> bool {
        self.upsert_row(id, QueryRow::Floats(feature))
    }

    /// [`Self::upsert`] of a row as it is given.
    pub fn upsert_row(&mut self, id: u64, row: QueryRow<'_>) -> bool {
        let len = match row {
            QueryRow::Floats(f) => f.len(),
            QueryRow::Wire(q) => q.bytes.len(),
        };
        if self.rows.len == 0 {
            self.rows.dim = len;
        }
        let dim = self.rows.dim;
        if len != dim || dim == 0 {
            self.remove(id);
            return false;
        }
        match self.slot_of.get(&id) {
            Some(&s) => self.rows.set(s, row),
            None => {
                let s = self.rows.push(id, row);
                self.slot_of.insert(id, s);
            }
        }
        true
    }

    /// Removes `id`'s row (the last row moves into its place).
    pub fn remove(&mut self, id: u64) {
        let Some(slot) = self.slot_of.remove(&id) else {
            return;
        };
        if let Some(moved) = self.rows.swap_remove(slot) {
            self.slot_of.insert(moved, slot);
        }
    }
}

impl QueryRows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.len
    }

    /// The row length (0 before the first row).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Whether there is no row.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// How many rows are held as a raw feature's bytes ([`QueryRow::Wire`]).
    pub fn wire_rows(&self) -> usize {
        self.chunks
            .iter()
            .flat_map(|c| &c.rows)
            .filter(|h| matches!(h, Held::Wire(_)))
            .count()
    }

    fn at(slot: usize) -> (usize, usize) {
        (slot / CHUNK_ROWS, slot % CHUNK_ROWS)
    }

    fn exact(&self, slot: usize) -> Cow<'_, [f32]> {
        let (c, r) = Self::at(slot);
        self.chunks[c].rows[r].exact()
    }

    fn exact_dot(&self, query: &[f32], slot: usize) -> f32 {
        let (c, r) = Self::at(slot);
        self.chunks[c].rows[r].exact_dot(query)
    }

    // Appends `row` for `id`; its slot.
    fn push(&mut self, id: u64, row: QueryRow<'_>) -> usize {
        let slot = self.len;
        let (c, r) = Self::at(slot);
        if c == self.chunks.len() {
            // Whole at once: grown row by row, a chunk was copied a few
            // times over as it filled.
            self.chunks.push(Arc::new(Chunk {
                stamp: 0,
                ids: Vec::with_capacity(CHUNK_ROWS),
                rows: Vec::with_capacity(CHUNK_ROWS),
                scales: Vec::with_capacity(CHUNK_ROWS),
                codes: Vec::new(),
                owner: Vec::new(),
            }));
        }
        let ch = write(&mut self.chunks, c);
        ch.ids.push(id);
        ch.put(r, Row::of(row), self.dim);
        self.len += 1;
        slot
    }

    fn set(&mut self, slot: usize, row: QueryRow<'_>) {
        let (c, r) = Self::at(slot);
        write(&mut self.chunks, c).put(r, Row::of(row), self.dim);
    }

    // Moves the last row into `slot` and drops the last; the moved row's id
    // (None when `slot` was the last).
    fn swap_remove(&mut self, slot: usize) -> Option<u64> {
        let last = self.len - 1;
        let (lc, _) = Self::at(last);
        let ch = write(&mut self.chunks, lc);
        let taken = ch.take_last(self.dim);
        if ch.ids.is_empty() {
            self.chunks.pop();
        }
        self.len -= 1;
        let (id, row, scale) = taken.filter(|_| slot != last)?;
        let (c, r) = Self::at(slot);
        let ch = write(&mut self.chunks, c);
        ch.ids[r] = id;
        ch.put(r, (row, scale), self.dim);
        Some(id)
    }

    /// The bytes of the raw row in `slot` (the very `Arc`) and the scale that
    /// makes their values (byte × scale); None for any other row.
    pub(crate) fn wire_codes(&self, slot: usize) -> Option<(Arc<[i8]>, f32)> {
        let (c, r) = Self::at(slot);
        let ch = self.chunks.get(c)?;
        match ch.rows.get(r)? {
            Held::Wire(q) => Some((q.bytes.clone(), ch.scales[r])),
            Held::Floats { .. } => None,
        }
    }

    /// The row in `slot`: its id and exact feature; None past the end.
    pub fn row(&self, slot: usize) -> Option<(u64, Cow<'_, [f32]>)> {
        (slot < self.len).then(|| {
            let (c, r) = Self::at(slot);
            (self.chunks[c].ids[r], self.exact(slot))
        })
    }

    /// What changed since `seen` (what a follower saw of this index or of
    /// an earlier one), and `seen` brought up to these rows. Only chunks
    /// written since are read: a chunk with the stamp `seen` holds is the
    /// same rows.
    pub fn changes_since(&self, seen: &mut SeenRows) -> RowChanges {
        let mut slots = Vec::new();
        let mut before = std::collections::HashSet::new();
        let mut after = std::collections::HashSet::new();
        for c in 0..self.chunks.len().max(seen.chunks.len()) {
            let (new, was) = (self.chunks.get(c), seen.chunks.get(c));
            if let (Some(a), Some(b)) = (new, was)
                && a.stamp == b.0
            {
                continue;
            }
            if let Some((_, ids)) = was {
                before.extend(ids.iter().copied());
            }
            if let Some(ch) = new {
                slots.extend((0..ch.ids.len()).map(|r| c * CHUNK_ROWS + r));
                after.extend(ch.ids.iter().copied());
                let entry = (ch.stamp, ch.ids.clone());
                match seen.chunks.get_mut(c) {
                    Some(e) => *e = entry,
                    None => seen.chunks.push(entry),
                }
            }
        }
        seen.chunks.truncate(self.chunks.len());
        // A row that moved went from one written chunk to another, so an id
        // of a written chunk before that is in none after has been removed.
        let mut gone: Vec<u64> = before.difference(&after).copied().collect();
        gone.sort_unstable();
        RowChanges { slots, gone }
    }

    /// The `k` rows most similar to `query` (unit norm, the rows' length),
    /// best first, ties by id; only the rows of `slots` when given.
    pub fn top_k(
        &self,
        query: &[f32],
        k: usize,
        slots: Option<&[usize]>,
        mode: ScanMode,
    ) -> Vec<Scored> {
        if query.len() != self.dim || self.len == 0 || k == 0 {
            return Vec::new();
        }
        // A short list would hold every one of so few rows (an ANN index's
        // candidates): score them exactly at once, the same answer.
        let few = slots.is_some_and(|s| s.len() <= shortlist(k));
        let best = match mode {
            ScanMode::Exact => self.scan_exact(query, k, slots),
            ScanMode::Quantized if few => self.scan_exact(query, k, slots),
            ScanMode::Quantized => {
                let short = self.scan_codes(query, shortlist(k), slots);
                let mut top = TopK::new(k);
                for (s, slot) in short {
                    let score = self.exact_dot(query, slot);
                    top.offer(Scored { id: s.id, score }, slot);
                }
                top.into_sorted()
            }
        };
        best.into_iter().map(|(s, _)| s).collect()
    }

    fn scan_exact(&self, query: &[f32], k: usize, slots: Option<&[usize]>) -> Vec<(Scored, usize)> {
        let mut top = TopK::new(k);
        match slots {
            Some(slots) => {
                for &slot in slots.iter().filter(|&&s| s < self.len) {
                    let (c, r) = Self::at(slot);
                    let score = self.exact_dot(query, slot);
                    top.offer(
                        Scored {
                            id: self.chunks[c].ids[r],
                            score,
                        },
                        slot,
                    );
                }
            }
            None => {
                for (c, ch) in self.chunks.iter().enumerate() {
                    for (r, &id) in ch.ids.iter().enumerate() {
                        let score = ch.rows[r].exact_dot(query);
                        top.offer(Scored { id, score }, c * CHUNK_ROWS + r);
                    }
                }
            }
        }
        top.into_sorted()
    }

    fn scan_codes(&self, query: &[f32], n: usize, slots: Option<&[usize]>) -> Vec<(Scored, usize)> {
        let mut q = vec![0i8; self.dim];
        quantize(query, &mut q);
        let mut top = TopK::new(n);
        match slots {
            Some(slots) => {
                for &slot in slots.iter().filter(|&&s| s < self.len) {
                    let (c, r) = Self::at(slot);
                    let ch = &self.chunks[c];
                    let d = dots_i8_one(&q, ch.codes(r, self.dim));
                    let score = d as f32 * ch.scales[r];
                    top.offer(
                        Scored {
                            id: ch.ids[r],
                            score,
                        },
                        slot,
                    );
                }
            }
            None => {
                let mut dots = vec![0i32; CHUNK_ROWS];
                let mut codes: Vec<&[i8]> = Vec::with_capacity(CHUNK_ROWS);
                for (c, ch) in self.chunks.iter().enumerate() {
                    let rows = ch.ids.len();
                    codes.clear();
                    codes.extend((0..rows).map(|r| ch.codes(r, self.dim)));
                    dots_i8_rows(&q, &codes, &mut dots[..rows]);
                    let scored = dots[..rows].iter().zip(&ch.scales).zip(&ch.ids);
                    for (r, ((&d, &scale), &id)) in scored.enumerate() {
                        let score = d as f32 * scale;
                        if top.bar().is_none_or(|b| score >= b.score) {
                            top.offer(Scored { id, score }, c * CHUNK_ROWS + r);
                        }
                    }
                }
            }
        }
        top.into_sorted()
    }
}

// int8 codes of `x` with one scale (code * scale ≈ x); the scale. Compiled
// per instruction set too: the baseline rounds by calling `roundf` per
// value, which was most of the cost of loading a large map's rows.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2", "aarch64+neon"))]
pub(crate) fn quantize(x: &[f32], codes: &mut [i8]) -> f32 {
    let max = x.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if max == 0.0 || !max.is_finite() {
        codes.iter_mut().for_each(|c| *c = 0);
        return 0.0;
    }
    let scale = max / 127.0;
    for (c, v) in codes.iter_mut().zip(x) {
        *c = (v / scale).round().clamp(-127.0, 127.0) as i8;
    }
    scale
}

/// The dot product of two int8 rows (exact in i32), by the scan's own loop.
pub(crate) fn dots_i8_one(a: &[i8], b: &[i8]) -> i32 {
    let mut d = [0i32];
    dots_i8(a, b, &mut d);
    d[0]
}

// `out[r]` = the int8 query's dot product with int8 row r of `rows`, the
// rows one after another.
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2", "aarch64+neon"))]
pub(crate) fn dots_i8(q: &[i8], rows: &[i8], out: &mut [i32]) {
    for (row, o) in rows.chunks_exact(q.len()).zip(out) {
        *o = dot_codes(q, row);
    }
}

// [`dots_i8`] of rows held apart (the query index's and the ANN index's: a
// raw row is the robot graph's own bytes).
#[multiversion(targets("x86_64+avx512f+avx512bw+avx512vl", "x86_64+avx2", "aarch64+neon"))]
pub(crate) fn dots_i8_rows(q: &[i8], rows: &[&[i8]], out: &mut [i32]) {
    for (i, (row, o)) in rows.iter().zip(out).enumerate() {
        if let Some(ahead) = rows.get(i + PREFETCH_AHEAD) {
            prefetch(ahead);
        }
        *o = dot_codes(q, row);
    }
}

// The int8 dot product (exact in i32: 127² × a dimension far below 2^17
// fits); inlined into each instruction set's compiled callers.
#[inline(always)]
fn dot_codes(q: &[i8], row: &[i8]) -> i32 {
    let mut acc = [0i32; 32];
    let (cq, cr) = (q.chunks_exact(32), row.chunks_exact(32));
    let tail: i32 = cq
        .remainder()
        .iter()
        .zip(cr.remainder())
        .map(|(&x, &y)| x as i32 * y as i32)
        .sum();
    for (x, y) in cq.zip(cr) {
        for i in 0..32 {
            acc[i] += x[i] as i16 as i32 * y[i] as i16 as i32;
        }
    }
    acc.iter().sum::<i32>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn unit(rng: &mut impl Rng, dim: usize) -> Vec<f32> {
        let mut v: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        crate::vector::normalize(&mut v);
        v
    }

    #[test]
    fn codes_round_half_away_from_zero_on_every_instruction_set() {
        // max 127, so the scale is 1 and each value is its own code: the
        // halves tell rounding to even (or truncation) from `f32::round`,
        // whichever loop the CPU runs. 40 values: past the vector width.
        let mut x: Vec<f32> = vec![127.0, 2.5, -2.5, 0.5, -0.5, 126.5, -3.5, 1.49, -0.49];
        x.extend((0..31).map(|i| i as f32 - 15.5));
        let mut codes = vec![0i8; x.len()];
        assert_eq!(quantize(&x, &mut codes), 1.0);
        let want: Vec<i8> = x.iter().map(|v| v.round() as i8).collect();
        assert_eq!(codes, want);
        assert_eq!(&codes[1..7], &[3, -3, 1, -1, 127, -4]);
    }

    // A unit raw feature as the team map holds one: the wire's bytes and
    // scale, and the norm `Feature::normalize` notes.
    fn wire(rng: &mut impl Rng, dim: usize) -> QuantizedFeature {
        let bytes: Vec<i8> = (0..dim).map(|_| rng.random_range(-127..=127)).collect();
        let mut q = QuantizedFeature::from_wire(rng.random_range(0.1..3.0), bytes);
        q.norm = crate::vector::norm(&q.values());
        q
    }

    // The plain answer: every row scored exactly, sorted whole.
    fn brute(rows: &[(u64, Vec<f32>)], q: &[f32], k: usize) -> Vec<u64> {
        let mut s: Vec<Scored> = rows
            .iter()
            .map(|(id, f)| Scored {
                id: *id,
                score: crate::vector::dot(q, f),
            })
            .collect();
        s.sort_by(|a, b| b.cmp(a));
        s.into_iter().take(k).map(|s| s.id).collect()
    }

    #[test]
    fn both_scans_find_the_exact_top_k_through_inserts_updates_and_removals() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let dim = 40;
        let mut idx = QueryIndex::default();
        let mut truth: Vec<(u64, Vec<f32>)> = Vec::new();
        // Every third row held as a raw feature's bytes; a replaced row
        // changes how it is held.
        let put = |idx: &mut QueryIndex, id: u64, rng: &mut rand_chacha::ChaCha8Rng| {
            if rng.random_range(0..3) == 0 {
                let q = wire(rng, dim);
                assert!(idx.upsert_row(id, QueryRow::Wire(&q)));
                q.values()
            } else {
                let f = unit(rng, dim);
                assert!(idx.upsert(id, &f));
                f
            }
        };
        for id in 0..(3 * CHUNK_ROWS as u64 + 17) {
            let f = put(&mut idx, id, &mut rng);
            truth.push((id, f));
        }
        // Replace some, remove some (from the middle, the first and the last chunk).
        for id in (0..truth.len() as u64).step_by(7) {
            let f = put(&mut idx, id, &mut rng);
            truth.iter_mut().find(|r| r.0 == id).unwrap().1 = f;
        }
        for id in [0u64, 5, 600, 1000, 3 * CHUNK_ROWS as u64 + 16] {
            idx.remove(id);
            truth.retain(|r| r.0 != id);
        }
        assert_eq!(idx.len(), truth.len());
        for (id, f) in &truth {
            assert_eq!(idx.get(*id).as_deref(), Some(f.as_slice()));
        }
        let rows = idx.snapshot();
        for _ in 0..20 {
            let q = unit(&mut rng, dim);
            let want = brute(&truth, &q, 10);
            for mode in [ScanMode::Exact, ScanMode::Quantized] {
                let got: Vec<u64> = rows
                    .top_k(&q, 10, None, mode)
                    .iter()
                    .map(|s| s.id)
                    .collect();
                assert_eq!(got, want, "{mode:?}");
            }
        }
    }

    #[test]
    fn a_snapshot_keeps_its_rows_while_the_index_changes() {
        let mut idx = QueryIndex::default();
        idx.upsert(1, &[1.0, 0.0]);
        idx.upsert(2, &[0.0, 1.0]);
        let before = idx.snapshot();
        idx.upsert(1, &[0.0, -1.0]);
        idx.remove(2);
        idx.upsert(3, &[0.6, 0.8]);
        let top = |rows: &QueryRows| -> Vec<u64> {
            rows.top_k(&[1.0, 0.0], 5, None, ScanMode::Exact)
                .iter()
                .map(|s| s.id)
                .collect()
        };
        assert_eq!(top(&before), vec![1, 2]);
        assert_eq!(top(&idx.snapshot()), vec![3, 1]);
    }

    #[test]
    fn slots_restrict_the_scan_and_ties_go_to_the_lower_id() {
        let mut idx = QueryIndex::default();
        for id in [9u64, 4, 7, 2] {
            idx.upsert(id, &[1.0, 0.0]);
        }
        let rows = idx.snapshot();
        let all: Vec<u64> = rows
            .top_k(&[1.0, 0.0], 3, None, ScanMode::Quantized)
            .iter()
            .map(|s| s.id)
            .collect();
        assert_eq!(all, vec![2, 4, 7]);
        let some = [idx.slot(9).unwrap(), idx.slot(7).unwrap()];
        let got: Vec<u64> = rows
            .top_k(&[1.0, 0.0], 3, Some(&some), ScanMode::Exact)
            .iter()
            .map(|s| s.id)
            .collect();
        assert_eq!(got, vec![7, 9]);
    }

    #[test]
    fn changes_since_reads_only_written_chunks_and_finds_removals() {
        let mut idx = QueryIndex::default();
        for id in 0..(2 * CHUNK_ROWS as u64 + 10) {
            idx.upsert(id, &[1.0, id as f32]);
        }
        let mut seen = SeenRows::default();
        let first = idx.snapshot().changes_since(&mut seen);
        assert_eq!(first.slots.len(), idx.len());
        assert!(first.gone.is_empty());
        assert_eq!(
            idx.snapshot().changes_since(&mut seen),
            RowChanges::default()
        );
        // A change in the first chunk; a removal from the second, whose place
        // the last row (third chunk) takes.
        idx.upsert(3, &[0.0, 1.0]);
        idx.remove(CHUNK_ROWS as u64 + 1);
        let next = idx.snapshot().changes_since(&mut seen);
        assert_eq!(next.gone, vec![CHUNK_ROWS as u64 + 1]);
        assert_eq!(next.slots.len(), idx.len(), "all three chunks were written");
        // Another index with the same rows is not mistaken for this one.
        let mut other = QueryIndex::default();
        for id in 0..idx.len() as u64 {
            other.upsert(id, &[1.0, 0.0]);
        }
        assert_eq!(
            other.snapshot().changes_since(&mut seen).slots.len(),
            idx.len()
        );
    }

    #[test]
    fn a_row_of_another_length_is_refused() {
        let mut idx = QueryIndex::default();
        assert!(idx.upsert(1, &[1.0, 0.0]));
        assert!(!idx.upsert(2, &[1.0, 0.0, 0.0]));
        assert_eq!(idx.len(), 1);
        assert!(
            idx.snapshot()
                .top_k(&[1.0], 1, None, ScanMode::Exact)
                .is_empty()
        );
    }
}
