//! Saved team maps (`snapshots`, `snapshot_pieces`, `snapshot_parts`):
//! stored with the delta they follow, a few parts in its transaction and
//! a few in each batch's after it, its rows with the last parts (or at
//! shutdown, after the last delta, all at once), a robot or a chunk of the
//! global map unchanged since the last save as the piece stored then, found
//! for a time, and read back checked against each piece's checksum and
//! against the deltas stored before them.

use sha2::{Digest, Sha256};

/// Bytes per stored part: far under SQLite's 1 GB cap on one value, and
/// small enough that the copies SQLite and sqlx make of each part as it is
/// read are served again and again from the allocator's free memory: with
/// 8 MB parts each copy grew the heap into fresh pages, and reading a 327 MB
/// snapshot took 550 to 690 ms instead of 350 to 450.
pub(super) const PART_BYTES: usize = 256 << 10;

/// Parts of a saved map that one batch's transaction stores besides its
/// deltas, while the map is stored a few parts a batch ([`SaveStep`]):
/// 512 KB, a few milliseconds more on a commit, where all 9.6 MB of a
/// 64-robot map in one commit held its batch's answers for 61 to 107 ms.
pub const PARTS_A_BATCH: usize = 2;

/// A step of storing a saved map in a batch's transaction: some of its
/// parts, and with the last of them its rows, which is when it can be read
/// (never half of it). Parts stored ahead of the rows of a save that never
/// gets them (a failed batch, a crash) are deleted when the next save
/// begins: they are the only parts after the newest snapshot.
#[derive(Debug)]
pub struct SaveStep<'a> {
    /// The save.
    pub save: &'a SnapshotWrite,
    /// The delta it follows.
    pub after: SaveAfter,
    /// Its parts to store now, numbered from 0 in the order of its pieces
    /// (of [`SnapshotWrite::parts`]).
    pub parts: std::ops::Range<usize>,
    /// Whether its rows go too (its last step: every part stored by then).
    pub finish: bool,
}

/// The delta a saved map follows, for a [`SaveStep`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SaveAfter {
    /// A delta stored before: its ingest order.
    Stored(i64),
    /// The delta at this index of the batch being stored.
    InBatch(usize),
}

/// A saved team map to store.
#[derive(Debug)]
pub struct SnapshotWrite {
    /// What it was made under (`TeamMap::basis`).
    pub basis: String,
    /// The saved map (`TeamMap::save_leaving_out`): a piece left out is
    /// stored as the newest piece of its robot (or chunk) with its edit
    /// stamp.
    pub bytes: cograph_core::merge::SavedBytes,
    /// The digest of the deltas it holds ([`digest_step`] over their
    /// content hashes in order, from zeros).
    pub digest: [u8; 32],
    /// Snapshots kept: older ones are deleted as this one is stored (0:
    /// every one is kept).
    pub keep: usize,
    /// Besides those, the newest of every `spaced_secs` is kept (0: none):
    /// with retention, the saved maps a later compaction's base is chosen
    /// from.
    pub spaced_secs: u64,
    /// The service's facts about each robot at that point (JSON, read back
    /// as written): what a start would otherwise total over every delta.
    pub robots: String,
}

impl SnapshotWrite {
    /// How many parts of [`PART_BYTES`] its pieces take (each piece its own).
    pub fn parts(&self) -> usize {
        self.bytes
            .pieces()
            .iter()
            .filter_map(|p| p.bytes())
            .map(parts_of)
            .sum()
    }
}

/// How many parts of [`PART_BYTES`] a piece made this time is stored in
/// (numbered on from the piece before it).
pub(super) fn parts_of(piece: &cograph_core::merge::Segments) -> usize {
    piece.len().div_ceil(PART_BYTES)
}

/// A stored snapshot, without its bytes.
#[derive(Clone, Debug)]
pub struct SnapshotInfo {
    /// The ingest order of the last delta it holds.
    pub order: i64,
    /// What it was made under.
    pub basis: String,
    /// Its size in bytes.
    pub size: u64,
    /// [`SnapshotWrite::robots`]; None for a snapshot stored before it
    /// was kept ([`Store::robot_totals`] tells them then).
    pub robots: Option<String>,
}

/// One robot's totals over a prefix of the history (what the service shows
/// beside its graph).
#[derive(Clone, Debug)]
pub struct RobotTotals {
    /// The robot.
    pub robot: String,
    /// Request bytes of its deltas.
    pub bytes: u64,
    /// The codec its latest coded delta named.
    pub codec: Option<String>,
    /// Nodes its deltas carried: (the delta's codec, code length (0 raw), nodes).
    pub tiers: Vec<(Option<String>, usize, u64)>,
}

/// The digest of a history one delta longer: SHA-256(digest before ‖ the
/// delta's content hash). Zeros before the first delta.
pub fn digest_step(before: [u8; 32], content_hash: &[u8]) -> [u8; 32] {
    Sha256::new()
        .chain_update(before)
        .chain_update(content_hash)
        .finalize()
        .into()
}

// The saved bytes' checksum: XXH3-128, little-endian (it catches damage;
// what the bytes hold is checked by the digest).
pub(super) fn checksum(bytes: &[u8]) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(bytes).to_le_bytes()
}

/// [`checksum`] of the bytes that `bytes`' segments join into.
pub(super) fn checksum_segments(bytes: &cograph_core::merge::Segments) -> [u8; 16] {
    let mut h = xxhash_rust::xxh3::Xxh3::new();
    for segment in bytes.segments() {
        h.update(segment);
    }
    h.digest128().to_le_bytes()
}
