//! [`Decoded`]: the codes a codec has decoded, kept by code, so that a code
//! seen again (a still object re-sent) costs a look-up, not a forward pass.

use std::sync::Arc;

use quick_cache::sync::Cache;

/// How many decoded codes a codec keeps. Codes cluster: 257,402 coded nodes
/// of 16 robots' load held 424 distinct codes; each kept one costs `4 D`
/// bytes (1.5 KB at D = 384), so this bounds a memo at about 6 MB.
const DECODED_KEPT: usize = 4096;

/// Decoded codes by code, shared by the clones of a codec. Sound only for a
/// decoder run row by row (never a batch kernel that rounds by the batch):
/// then a code's feature is a function of the code alone, whichever batch
/// first decoded it.
#[derive(Clone, Debug)]
pub(crate) struct Decoded(Arc<Cache<Vec<i8>, Arc<[f32]>>>);

impl Default for Decoded {
    fn default() -> Self {
        Self(Arc::new(Cache::new(DECODED_KEPT)))
    }
}

impl Decoded {
    /// `rows` codes of `code_len` bytes as `rows × dim` features: those kept
    /// are looked up, the others decoded by `decode_rows` in one call and
    /// kept.
    pub(crate) fn decode(
        &self,
        codes: &[i8],
        code_len: usize,
        dim: usize,
        decode_rows: impl FnOnce(&[i8], usize) -> Vec<f32>,
    ) -> Vec<f32> {
        let rows = codes.len().checked_div(code_len).unwrap_or(0);
        let mut out = vec![0.0; rows * dim];
        let mut missing: Vec<usize> = Vec::new();
        for (r, code) in codes.chunks_exact(code_len).enumerate() {
            match self.0.get(code) {
                Some(f) => out[r * dim..(r + 1) * dim].copy_from_slice(&f),
                None => missing.push(r),
            }
        }
        if missing.is_empty() {
            return out;
        }
        let flat: Vec<i8> = missing
            .iter()
            .flat_map(|&r| codes[r * code_len..(r + 1) * code_len].iter().copied())
            .collect();
        let fresh = decode_rows(&flat, missing.len());
        for (&r, f) in missing.iter().zip(fresh.chunks_exact(dim)) {
            out[r * dim..(r + 1) * dim].copy_from_slice(f);
            self.0
                .insert(codes[r * code_len..(r + 1) * code_len].to_vec(), f.into());
        }
        out
    }

    /// Forgets every code kept.
    pub(crate) fn clear(&self) {
        self.0.clear();
    }
}
