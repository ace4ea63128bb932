//! A linear layer applied to a batch of rows, in plain Rust, so robots need
//! no ML framework.
//!
//! Large batches go through a maintained GEMM kernel (`matrixmultiply`). It
//! repacks the weights on every call, which dominates for a handful of rows,
//! so small batches use an axpy loop over the transposed weights instead:
//! contiguous, vectorised, and it skips the zeros that ReLU leaves (about
//! half of every hidden activation).

use multiversion::multiversion;

/// Below this many rows the axpy path beats the GEMM (see `benches/codec.rs`).
const GEMM_MIN_ROWS: usize = 16;

/// `y = x Wᵀ + b`, optionally followed by ReLU.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    inputs: usize,
    outputs: usize,
    /// Row-major `[outputs, inputs]`, as PyTorch and candle store it.
    weight: Vec<f32>,
    /// The same weights row-major `[inputs, outputs]`, for the axpy path.
    weight_t: Vec<f32>,
    bias: Vec<f32>,
    relu: bool,
}

impl Dense {
    /// A layer from a row-major `[outputs, inputs]` weight and a bias.
    ///
    /// # Panics
    /// When the lengths do not match the shape (callers check shapes first).
    pub fn new(
        inputs: usize,
        outputs: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
        relu: bool,
    ) -> Self {
        assert_eq!(weight.len(), inputs * outputs, "weight shape");
        assert_eq!(bias.len(), outputs, "bias shape");
        let mut weight_t = vec![0.0; weight.len()];
        for o in 0..outputs {
            for i in 0..inputs {
                weight_t[i * outputs + o] = weight[o * inputs + i];
            }
        }
        Self {
            inputs,
            outputs,
            weight,
            weight_t,
            bias,
            relu,
        }
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.inputs
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// Applies the layer to `rows` rows of `x` (row-major, `rows × inputs`)
    /// and returns `rows × outputs`.
    ///
    /// # Panics
    /// When `x` is not `rows × inputs` long: the GEMM below reads that many
    /// floats through a raw pointer, so the check holds in release builds.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        self.forward_with(x, rows, rows >= GEMM_MIN_ROWS)
    }

    /// As [`Self::forward`], but each row's result is the same in any batch:
    /// always the axpy path, whose sums run in one order whatever the row
    /// count (the GEMM rounds otherwise), so a row can be computed once and
    /// kept.
    ///
    /// # Panics
    /// When `x` is not `rows × inputs` long.
    pub fn forward_rowwise(&self, x: &[f32], rows: usize) -> Vec<f32> {
        self.forward_with(x, rows, false)
    }

    fn forward_with(&self, x: &[f32], rows: usize, gemm: bool) -> Vec<f32> {
        assert_eq!(x.len(), rows * self.inputs, "input rows × width");
        let mut y = Vec::with_capacity(rows * self.outputs);
        for _ in 0..rows {
            y.extend_from_slice(&self.bias);
        }
        if !gemm {
            axpy_forward(&self.weight_t, self.inputs, self.outputs, x, &mut y);
        } else {
            self.gemm_forward(x, rows, &mut y);
        }
        if self.relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }

    fn gemm_forward(&self, x: &[f32], rows: usize, y: &mut [f32]) {
        // SAFETY: `forward` checked that x holds rows×inputs floats, `new`
        // that weight holds outputs×inputs, and y was built with
        // rows×outputs; the strides are those shapes'.
        unsafe {
            matrixmultiply::sgemm(
                rows,
                self.inputs,
                self.outputs,
                1.0,
                x.as_ptr(),
                self.inputs as isize,
                1,
                // Wᵀ without a copy: element (i, j) of Wᵀ is weight[j * inputs + i].
                self.weight.as_ptr(),
                1,
                self.inputs as isize,
                1.0,
                y.as_mut_ptr(),
                self.outputs as isize,
                1,
            );
        }
    }
}

/// `y[r] += Σ_i x[r][i] · Wᵀ[i]` for each row r; `y` holds the bias already.
#[multiversion(targets("x86_64+avx512f+avx2+fma", "x86_64+avx2+fma", "aarch64+neon"))]
fn axpy_forward(weight_t: &[f32], inputs: usize, outputs: usize, x: &[f32], y: &mut [f32]) {
    for (xr, yr) in x.chunks_exact(inputs).zip(y.chunks_exact_mut(outputs)) {
        for (&xv, w) in xr.iter().zip(weight_t.chunks_exact(outputs)) {
            if xv == 0.0 {
                continue;
            }
            for (a, &wv) in yr.iter_mut().zip(w) {
                *a += xv * wv;
            }
        }
    }
}

/// Multiplies `rows × inner` matrix `a` by the transpose of `cols × inner`
/// matrix `b`: the score of every row of `a` against every row of `b`.
///
/// # Panics
/// When `a` or `b` is not of the size given: the GEMM reads through raw
/// pointers, so the check holds in release builds.
pub fn matmul_transposed(a: &[f32], rows: usize, b: &[f32], cols: usize, inner: usize) -> Vec<f32> {
    assert_eq!(a.len(), rows * inner, "a: rows × inner");
    assert_eq!(b.len(), cols * inner, "b: cols × inner");
    let mut c = vec![0.0; rows * cols];
    // SAFETY: a and b were checked above to hold rows×inner and
    // cols×inner floats, and c is allocated rows×cols.
    unsafe {
        matrixmultiply::sgemm(
            rows,
            inner,
            cols,
            1.0,
            a.as_ptr(),
            inner as isize,
            1,
            b.as_ptr(),
            1,
            inner as isize,
            0.0,
            c.as_mut_ptr(),
            cols as isize,
            1,
        );
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[should_panic(expected = "input rows × width")]
    fn forward_refuses_an_input_of_the_wrong_size() {
        let layer = Dense::new(2, 1, vec![1.0, 1.0], vec![0.0], false);
        // 64 rows claimed, one given: the GEMM path would read past it.
        layer.forward(&[1.0, 2.0], 64);
    }

    #[test]
    #[should_panic(expected = "b: cols × inner")]
    fn matmul_refuses_matrices_of_the_wrong_size() {
        matmul_transposed(&[1.0, 2.0], 1, &[1.0, 2.0], 8, 2);
    }

    #[test]
    fn forward_matches_a_hand_computed_product() {
        // W = [[1, 2], [3, 4], [-5, 0]], b = [0.5, 0, 0]
        let d = Dense::new(2, 3, vec![1., 2., 3., 4., -5., 0.], vec![0.5, 0., 0.], true);
        let y = d.forward(&[1., 1., 2., 0.], 2);
        assert_eq!(y, vec![3.5, 7., 0., 2.5, 6., 0.]);
    }

    #[test]
    fn the_axpy_and_gemm_paths_agree() {
        let (i, o) = (37, 29);
        let w: Vec<f32> = (0..i * o)
            .map(|k| ((k * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let b: Vec<f32> = (0..o).map(|k| k as f32 / 10.0).collect();
        let d = Dense::new(i, o, w, b, false);
        let rows = GEMM_MIN_ROWS + 3;
        let x: Vec<f32> = (0..rows * i)
            .map(|k| ((k * 31) % 17) as f32 / 8.0 - 1.0)
            .collect();
        let batched = d.forward(&x, rows);
        for r in 0..rows {
            let one = d.forward(&x[r * i..(r + 1) * i], 1);
            for (a, b) in one.iter().zip(&batched[r * o..(r + 1) * o]) {
                assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            }
        }
    }
}
