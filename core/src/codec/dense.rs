//! A linear layer applied to a batch of rows, in plain Rust over a maintained
//! GEMM kernel (`matrixmultiply`), so robots need no ML framework.

/// `y = x Wᵀ + b`, optionally followed by ReLU.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    inputs: usize,
    outputs: usize,
    /// Row-major `[outputs, inputs]`, as PyTorch and candle store it.
    weight: Vec<f32>,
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
        Self {
            inputs,
            outputs,
            weight,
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
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        debug_assert_eq!(x.len(), rows * self.inputs);
        let mut y = Vec::with_capacity(rows * self.outputs);
        for _ in 0..rows {
            y.extend_from_slice(&self.bias);
        }
        // SAFETY: the pointers cover rows×inputs (x), outputs×inputs (weight)
        // and rows×outputs (y) elements, with the strides given.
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
        if self.relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }
}

/// Multiplies `rows × inner` matrix `a` by the transpose of `cols × inner`
/// matrix `b`: the score of every row of `a` against every row of `b`.
pub fn matmul_transposed(a: &[f32], rows: usize, b: &[f32], cols: usize, inner: usize) -> Vec<f32> {
    debug_assert_eq!(a.len(), rows * inner);
    debug_assert_eq!(b.len(), cols * inner);
    let mut c = vec![0.0; rows * cols];
    // SAFETY: as in `Dense::forward`.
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
    fn forward_matches_a_hand_computed_product() {
        // W = [[1, 2], [3, 4], [-5, 0]], b = [0.5, 0, 0]
        let d = Dense::new(2, 3, vec![1., 2., 3., 4., -5., 0.], vec![0.5, 0., 0.], true);
        let y = d.forward(&[1., 1., 2., 0.], 2);
        assert_eq!(y, vec![3.5, 7., 0., 2.5, 6., 0.]);
    }
}
