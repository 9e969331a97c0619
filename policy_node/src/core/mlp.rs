//! The policy network: observation normaliser + SiLU MLP + `tanh` of the mean (f32, nalgebra).
//!
//! Each layer's weights live in a column-major `nalgebra::DMatrix<f32>` of shape `out × in`,
//! which has exactly the byte layout of the exported row-major `[in, out]` kernel, so loading is
//! a copy. The product `W·x` is a hand-blocked loop over the matrix's contiguous columns (block
//! of [`BLOCK`] outputs kept in registers while streaming the columns); it is checked against
//! nalgebra's own `gemv` and an f64 reference in the tests. SiLU uses a branch-free
//! polynomial `exp` (Cephes `expf`, ≈1 ulp) that vectorises, instead of calling libm 512 times.
//!
//! The whole forward pass runs inside `pulp`'s safe run-time CPU dispatch: on x86-64 with
//! AVX2/FMA the same plain Rust loops are compiled a second time with those features enabled
//! (8-wide instead of SSE2's 4-wide), without `unsafe` in this crate and without build flags.
//! Both paths do the same operations in the same order, so they give identical results (tested).
//!
//! [`Mlp::forward`] allocates nothing.

use crate::core::contract::Weights;
use nalgebra::{DMatrix, DVector};

/// Buffers are padded to a multiple of this.
const BLOCK: usize = 128;

/// One dense layer, `y = W x + b`.
#[derive(Debug, Clone)]
pub struct Layer {
    /// `out × in`, column-major: column `i` is the weights of input `i`.
    pub w: DMatrix<f32>,
    pub b: DVector<f32>,
}

/// The whole inference function of the exported policy.
#[derive(Debug, Clone)]
pub struct Mlp {
    arch: pulp::Arch,
    mean: Vec<f32>,
    std: Vec<f32>,
    layers: Vec<Layer>,
    buf_a: Vec<f32>,
    buf_b: Vec<f32>,
}

impl Mlp {
    /// Build from validated weights (shapes were checked by the contract loader).
    pub fn new(weights: &Weights) -> Mlp {
        let layers: Vec<Layer> = weights
            .layers
            .iter()
            .map(|d| Layer {
                w: DMatrix::from_column_slice(d.outputs, d.inputs, &d.kernel),
                b: DVector::from_column_slice(&d.bias),
            })
            .collect();
        let width = layers
            .iter()
            .map(|l| l.w.nrows().max(l.w.ncols()))
            .max()
            .unwrap_or(0);
        let width = width.div_ceil(BLOCK) * BLOCK;
        Mlp {
            arch: pulp::Arch::new(),
            mean: weights.obs_mean.clone(),
            std: weights.obs_std.clone(),
            layers,
            buf_a: vec![0.0; width],
            buf_b: vec![0.0; width],
        }
    }

    pub fn input_size(&self) -> usize {
        self.mean.len()
    }

    pub fn output_size(&self) -> usize {
        self.layers.last().map_or(0, |l| l.w.nrows())
    }

    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// `loc` = the network's output for a raw (un-normalised) observation.
    ///
    /// Panics if `obs` or `loc` have the wrong length (a programming error: the observation
    /// builder sizes them from the same contract).
    pub fn forward(&mut self, obs: &[f32], loc: &mut [f32]) {
        assert_eq!(obs.len(), self.mean.len(), "observation size");
        assert_eq!(loc.len(), self.output_size(), "output size");
        let arch = self.arch;
        arch.dispatch(Forward {
            mlp: self,
            obs,
            loc,
        });
    }

    /// Use this CPU dispatch instead of the detected one (tests compare the paths).
    pub fn with_arch(mut self, arch: pulp::Arch) -> Mlp {
        self.arch = arch;
        self
    }

    /// The deterministic action `a = tanh(loc)`.
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        self.forward(obs, action);
        for a in action.iter_mut() {
            *a = a.tanh();
        }
    }
}

struct Forward<'a> {
    mlp: &'a mut Mlp,
    obs: &'a [f32],
    loc: &'a mut [f32],
}

impl pulp::WithSimd for Forward<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        // Accumulators: 64 rows (16 xmm / 8 ymm registers) for SSE2 and AVX2, 128 rows
        // (8 zmm) for AVX-512 (measured best on an AMD EPYC, see BENCHMARKS.md).
        let max_block = (8 * std::mem::size_of::<S::f32s>() / std::mem::size_of::<f32>()).max(64);
        // Plain loops: inlined into pulp's `#[target_feature]` function, they auto-vectorise
        // for the dispatched instruction set.
        let m = self.mlp;
        let (mut x, mut y) = (&mut m.buf_a, &mut m.buf_b);
        for ((xi, o), (mu, s)) in x.iter_mut().zip(self.obs).zip(m.mean.iter().zip(&m.std)) {
            *xi = (o - mu) / s;
        }
        let last = m.layers.len() - 1;
        for (l, layer) in m.layers.iter().enumerate() {
            let (rows, cols) = layer.w.shape();
            gemv_bias(
                layer.w.as_slice(),
                rows,
                layer.b.as_slice(),
                &x[..cols],
                &mut y[..rows],
                max_block,
            );
            if l != last {
                silu_in_place(&mut y[..rows]);
            }
            std::mem::swap(&mut x, &mut y);
        }
        let rows = self.loc.len();
        self.loc.copy_from_slice(&x[..rows]);
    }
}

/// `y = W x + b` for column-major `W` (`rows × x.len()`).
///
/// Rows are done in register-resident blocks of 128/64/32/16/8 outputs (then one by one; the
/// largest block is `max_block`, chosen as 8 vector registers of the instruction set), streaming
/// the matrix columns; two columns are added per step so the accumulator dependency chain is
/// half as long.
#[inline(always)]
pub fn gemv_bias(w: &[f32], rows: usize, b: &[f32], x: &[f32], y: &mut [f32], max_block: usize) {
    assert_eq!(w.len(), rows * x.len(), "matrix size");
    assert!(b.len() >= rows && y.len() >= rows, "bias/output size");
    let mut r0 = 0;
    while max_block >= 128 && r0 + 128 <= rows {
        block::<128>(w, rows, r0, b, x, y);
        r0 += 128;
    }
    while max_block >= 64 && r0 + 64 <= rows {
        block::<64>(w, rows, r0, b, x, y);
        r0 += 64;
    }
    while r0 + 32 <= rows {
        block::<32>(w, rows, r0, b, x, y);
        r0 += 32;
    }
    if r0 + 16 <= rows {
        block::<16>(w, rows, r0, b, x, y);
        r0 += 16;
    }
    if r0 + 8 <= rows {
        block::<8>(w, rows, r0, b, x, y);
        r0 += 8;
    }
    while r0 < rows {
        block::<1>(w, rows, r0, b, x, y);
        r0 += 1;
    }
}

#[inline(always)]
fn block<const B: usize>(w: &[f32], rows: usize, r0: usize, b: &[f32], x: &[f32], y: &mut [f32]) {
    let mut acc = [0.0f32; B];
    acc.copy_from_slice(&b[r0..r0 + B]);
    let col = |i: usize| -> &[f32; B] {
        w[i * rows + r0..i * rows + r0 + B]
            .try_into()
            .expect("block")
    };
    let n = x.len();
    let mut i = 0;
    while i + 1 < n {
        let (c0, c1) = (col(i), col(i + 1));
        let (x0, x1) = (x[i], x[i + 1]);
        for k in 0..B {
            acc[k] += x0 * c0[k] + x1 * c1[k];
        }
        i += 2;
    }
    if i < n {
        let c0 = col(i);
        for k in 0..B {
            acc[k] += x[i] * c0[k];
        }
    }
    y[r0..r0 + B].copy_from_slice(&acc);
}

/// SiLU `x · σ(x)` over a slice.
#[inline(always)]
pub fn silu_in_place(v: &mut [f32]) {
    for x in v.iter_mut() {
        *x /= 1.0 + exp_f32(-*x);
    }
}

/// `e^x` in f32, branch-free (Cephes `expf` polynomial, ≈1 ulp on the clamped range). Saturates
/// to 0 below −87.3 and to e^88 above 88, so `1 + exp(−x)` never becomes `inf·0`.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23: adding it rounds to an integer
    let x = x.clamp(-87.3, 88.0);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let ni = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    e * f32::from_bits(((ni + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::contract::Dense;

    /// Small deterministic generator for test weights.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        }
    }

    fn weights(sizes: &[usize], seed: u64) -> Weights {
        let mut g = Lcg(seed);
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(l, w)| Dense {
                name: format!("hidden_{l}"),
                inputs: w[0],
                outputs: w[1],
                kernel: (0..w[0] * w[1]).map(|_| g.next() * 0.3).collect(),
                bias: (0..w[1]).map(|_| g.next() * 0.1).collect(),
            })
            .collect();
        Weights {
            obs_mean: (0..sizes[0]).map(|_| g.next() * 0.5).collect(),
            obs_std: (0..sizes[0]).map(|_| 0.5 + g.next().abs()).collect(),
            layers,
        }
    }

    /// Straightforward f64 reference of the same function.
    fn reference(w: &Weights, obs: &[f32]) -> Vec<f64> {
        let mut x: Vec<f64> = obs
            .iter()
            .zip(&w.obs_mean)
            .zip(&w.obs_std)
            .map(|((o, m), s)| (*o as f64 - *m as f64) / *s as f64)
            .collect();
        let n = w.layers.len();
        for (l, d) in w.layers.iter().enumerate() {
            let mut y: Vec<f64> = d.bias.iter().map(|b| *b as f64).collect();
            for i in 0..d.inputs {
                for o in 0..d.outputs {
                    y[o] += x[i] * d.kernel[i * d.outputs + o] as f64;
                }
            }
            if l + 1 != n {
                for v in y.iter_mut() {
                    *v /= 1.0 + (-*v).exp();
                }
            }
            x = y;
        }
        x.iter().map(|v| v.tanh()).collect()
    }

    #[test]
    fn exp_matches_std() {
        let mut worst = 0.0f32;
        let mut x = -87.0f32;
        while x < 87.9 {
            let rel = ((exp_f32(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(exp_f32(-1e4), exp_f32(-87.3));
        assert!(exp_f32(-1e4) < 1e-37 && exp_f32(-1e4) >= 0.0);
        assert!(exp_f32(1e4).is_finite());
        // silu stays finite for huge inputs of either sign
        let mut v = [1e30f32, -1e30, 0.0, 3.0];
        silu_in_place(&mut v);
        assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
        assert_eq!(v[0], 1e30);
        assert!(v[1] <= 0.0 && v[1] > -1e-7);
        assert!((v[3] - 3.0 / (1.0 + (-3.0f32).exp())).abs() < 1e-6);
    }

    #[test]
    fn gemv_matches_nalgebra() {
        for (rows, cols) in [
            (128, 45),
            (12, 128),
            (128, 128),
            (256, 9),
            (200, 17),
            (33, 7),
            (5, 3),
        ] {
            let mut g = Lcg(rows as u64 * 31 + cols as u64);
            let w = DMatrix::<f32>::from_fn(rows, cols, |_, _| g.next());
            let b = DVector::<f32>::from_fn(rows, |_, _| g.next());
            let x = DVector::<f32>::from_fn(cols, |_, _| g.next());
            let mut want = b.clone();
            want.gemv(1.0, &w, &x, 1.0);
            let mut got = vec![0.0; rows];
            gemv_bias(
                w.as_slice(),
                rows,
                b.as_slice(),
                x.as_slice(),
                &mut got,
                128,
            );
            let mut got32 = vec![0.0; rows];
            gemv_bias(
                w.as_slice(),
                rows,
                b.as_slice(),
                x.as_slice(),
                &mut got32,
                32,
            );
            assert_eq!(got, got32, "block size does not change the result");
            for (g, w) in got.iter().zip(want.iter()) {
                assert!((g - w).abs() < 1e-5, "{rows}x{cols}: {g} vs {w}");
            }
        }
    }

    #[test]
    fn forward_matches_f64_reference() {
        let sizes = [45, 128, 128, 128, 128, 12];
        let w = weights(&sizes, 7);
        let mut mlp = Mlp::new(&w);
        assert_eq!((mlp.input_size(), mlp.output_size()), (45, 12));
        let mut g = Lcg(99);
        let mut worst = 0.0f64;
        for _ in 0..50 {
            let obs: Vec<f32> = (0..45).map(|_| g.next() * 2.0).collect();
            let mut a = [0.0f32; 12];
            mlp.act(&obs, &mut a);
            for (x, r) in a.iter().zip(reference(&w, &obs)) {
                worst = worst.max((*x as f64 - r).abs());
            }
        }
        assert!(worst < 1e-5, "worst abs error {worst}");
        assert!(
            worst > 0.0,
            "suspiciously exact: is the reference the same code?"
        );
    }

    #[test]
    fn dispatched_and_scalar_paths_agree_exactly() {
        let w = weights(&[45, 128, 128, 128, 128, 12], 21);
        let mut fast = Mlp::new(&w);
        let mut scalar = Mlp::new(&w).with_arch(pulp::Arch::Scalar);
        let mut g = Lcg(4);
        for _ in 0..20 {
            let obs: Vec<f32> = (0..45).map(|_| g.next() * 3.0).collect();
            let (mut a, mut b) = ([0.0f32; 12], [0.0f32; 12]);
            fast.act(&obs, &mut a);
            scalar.act(&obs, &mut b);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn odd_sizes_work() {
        let sizes = [7, 33, 5, 3];
        let w = weights(&sizes, 3);
        let mut mlp = Mlp::new(&w);
        let obs = [0.3f32, -1.0, 2.0, 0.0, 0.5, 0.25, -0.75];
        let mut a = [0.0f32; 3];
        mlp.act(&obs, &mut a);
        for (x, r) in a.iter().zip(reference(&w, &obs)) {
            assert!((*x as f64 - r).abs() < 1e-6);
        }
    }

    #[test]
    fn weights_are_laid_out_as_exported() {
        // kernel [in=2, out=3] row-major: y_o = sum_i x_i k[i*3+o]
        let w = Weights {
            obs_mean: vec![0.0, 0.0],
            obs_std: vec![1.0, 1.0],
            layers: vec![Dense {
                name: "hidden_0".into(),
                inputs: 2,
                outputs: 3,
                kernel: vec![1.0, 2.0, 3.0, 10.0, 20.0, 30.0],
                bias: vec![0.5, 0.0, -0.5],
            }],
        };
        let mut mlp = Mlp::new(&w);
        let mut loc = [0.0; 3];
        mlp.forward(&[1.0, 0.1], &mut loc);
        assert_eq!(loc, [1.0 + 1.0 + 0.5, 2.0 + 2.0, 3.0 + 3.0 - 0.5]);
        assert_eq!(mlp.layers()[0].w[(1, 0)], 2.0); // W[o=1, i=0] = kernel[0*3+1]
    }
}
