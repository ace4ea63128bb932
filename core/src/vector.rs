//! Small dense-vector operations shared by the codec, validation and retrieval.

/// Dot product of two equal-length slices.
///
/// Compiled for several instruction sets and chosen at run time: the same
/// adds in the same order in wider registers (no fused multiply-add), so
/// every CPU gets the same bits (merge decisions compare these sums).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2", "aarch64+neon"))]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    dot_of(a, b)
}

// The sums of [`dot`] and [`dot_i8`], inlined into each one's compiled
// versions: eight independent sums, so the compiler can keep them in one
// SIMD register; a single running sum is a serial chain of float adds.
#[inline(always)]
fn dot_of<T: Copy + Into<f32>>(a: &[f32], b: &[T]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, &y)| x * y.into())
        .sum();
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i].into();
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Dot product of floats with int8 values (each the float it is), by the
/// adds of [`dot`]: a row held as int8 bytes and a factor is scored without
/// making its floats.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2", "aarch64+neon"))]
pub fn dot_i8(a: &[f32], b: &[i8]) -> f32 {
    dot_of(a, b)
}

/// `out[i * n + j]` = the dot product of row `i` of `a` (`m` rows) with row
/// `j` of `b` (`n` rows), both row-major with `dim` columns: one blocked
/// matrix product (`matrixmultiply`'s GEMM), not `m * n` calls of [`dot`].
/// Its sums round differently from [`dot`]'s.
///
/// # Panics
/// When a slice is shorter than its shape says.
pub fn dots_abt(a: &[f32], m: usize, b: &[f32], n: usize, dim: usize, out: &mut [f32]) {
    assert!(a.len() >= m * dim && b.len() >= n * dim && out.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the assert above, in release builds too, says `a` holds m × dim
    // floats, `b` n × dim and `out` m × n; the strides below describe exactly
    // those row-major shapes (b read transposed), so every access is in
    // bounds.
    unsafe {
        matrixmultiply::sgemm(
            m,
            dim,
            n,
            1.0,
            a.as_ptr(),
            dim as isize,
            1,
            b.as_ptr(),
            1,
            dim as isize,
            0.0,
            out.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Euclidean distance between two points.
pub fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Euclidean norm.
pub fn norm(a: &[f32]) -> f32 {
    dot(a, a).sqrt()
}

/// Whether two rows are the same bits (not merely equal: -0 is not 0, and
/// a NaN is itself).
pub(crate) fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// A hash of a row's bits (rows of the same bits hash alike), its bytes
/// eight at a time.
pub(crate) fn hash_bits(row: &[f32]) -> u64 {
    use std::hash::Hasher;
    let mut h = rustc_hash::FxHasher::default();
    h.write(bytemuck::cast_slice(row));
    h.finish()
}

/// Scales `a` to unit norm in place; a zero vector stays zero.
pub fn normalize(a: &mut [f32]) {
    let n = norm(a);
    if n > 0.0 {
        a.iter_mut().for_each(|x| *x /= n);
    }
}

/// Cosine similarity; 0 when either vector is zero.
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let d = norm(a) * norm(b);
    if d > 0.0 { dot(a, b) / d } else { 0.0 }
}

/// Indices of the `k` largest scores, best first (ties broken by index).
pub fn top_k(scores: &[f32], k: usize) -> Vec<usize> {
    let order = |a: &usize, b: &usize| scores[*b].total_cmp(&scores[*a]).then(a.cmp(b));
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    // Select the k best first: validation asks for 2 of 355 labels per
    // node, and a full sort per node was most of its cost.
    if k < idx.len() {
        idx.select_nth_unstable_by(k, order);
        idx.truncate(k);
    }
    idx.sort_by(order);
    idx
}

/// 1-based rank of entry `target` among `scores` (1 = best); ties count against it.
pub fn rank_of(scores: &[f32], target: usize) -> usize {
    let s = scores[target];
    1 + scores
        .iter()
        .enumerate()
        .filter(|&(i, &x)| i != target && x >= s)
        .count()
}

/// Rows held apart (each its own allocation) are fetched this many rows
/// ahead of the one scored: the memory's prefetcher follows one run, not
/// rows scattered over the heap.
pub(crate) const PREFETCH_AHEAD: usize = 8;

/// Asks for `row`'s cache lines to be fetched (a hint: it reads and
/// changes nothing).
#[inline(always)]
pub(crate) fn prefetch(row: &[i8]) {
    #[cfg(target_arch = "x86_64")]
    for line in row.chunks(64) {
        // SAFETY: SSE is part of every x86_64 CPU; a prefetch neither reads
        // into the program nor faults, and `line` is a live slice.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(
                line.as_ptr().cast(),
            )
        };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = row;
}

#[cfg(test)]
mod tests {
    use super::*;

    // The order of operations `dot` promises, one float at a time.
    fn dot_in_order(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0.0f32; 8];
        let whole = a.len() / 8 * 8;
        for i in 0..whole {
            acc[i % 8] = std::hint::black_box(acc[i % 8] + a[i] * b[i]);
        }
        let mut tail = 0.0f32;
        for i in whole..a.len() {
            tail += a[i] * b[i];
        }
        let mut sum = 0.0f32;
        for x in acc {
            sum += x;
        }
        sum + tail
    }

    #[test]
    fn dot_gives_the_same_bits_as_its_scalar_order() {
        let mut x = 0.37f32;
        let mut next = || {
            x = (x * 3.7 + 0.11).fract();
            x - 0.5
        };
        for len in [0, 1, 7, 8, 9, 31, 384, 512, 1001] {
            let a: Vec<f32> = (0..len).map(|_| next()).collect();
            let b: Vec<f32> = (0..len).map(|_| next()).collect();
            assert_eq!(
                dot(&a, &b).to_bits(),
                dot_in_order(&a, &b).to_bits(),
                "{len}"
            );
        }
    }

    #[test]
    fn rank_and_top_k_agree() {
        let s = [0.1, 0.9, 0.5, 0.7];
        assert_eq!(top_k(&s, 2), vec![1, 3]);
        assert_eq!(rank_of(&s, 1), 1);
        assert_eq!(rank_of(&s, 2), 3);
        assert_eq!(rank_of(&s, 0), 4);
    }

    #[test]
    fn normalize_gives_unit_norm_and_keeps_zero() {
        let mut a = [3.0, 4.0];
        normalize(&mut a);
        assert!((norm(&a) - 1.0).abs() < 1e-6);
        let mut z = [0.0, 0.0];
        normalize(&mut z);
        assert_eq!(z, [0.0, 0.0]);
    }
}
