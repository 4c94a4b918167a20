//! Element-wise kernels at inference on the CPU, vectorised and split between threads: the MLPs'
//! activations (GELU in its tanh form, SiLU(gate)·up) and the rotary embedding.
//!
//! candle computes the activations on one thread with libm's scalar tanh and exp; in the vision
//! tower that was a tenth of the prefill on one core, and no faster on more. Both are `x·σ(z)` with the
//! logistic σ(z) = 1 / (1 + e⁻ᶻ) (GELU's `0.5·(1 + tanh(u))` is σ(2u)), so they need only an
//! exponential, computed here without branches so that the compiler vectorises the loops. The
//! arithmetic is the same on every CPU (no fused multiply-adds), so results do not depend on
//! which path ran.

use candle_core::{CpuStorage, Device, Layout, Result, Storage, Tensor};
use rayon::prelude::*;

/// Elements per parallel task.
const CHUNK: usize = 16 * 1024;

/// `e^x` for f32, within a few units in the last place of libm's (Cephes' polynomial after
/// reducing by powers of two); inputs are clamped to where the result is a normal float.
#[inline(always)]
fn exp(x: f32) -> f32 {
    // 1.5·2²³: adding it rounds to an integer, which then sits in the low bits of the mantissa.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * std::f32::consts::LOG2_E + ROUND;
    let n = t - ROUND;
    // x − n·ln 2, with ln 2 split in two so that the product is exact.
    let r = x - n * 0.693_359_4 + n * 2.121_944_4e-4;
    let p = ((((1.987_569_1e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 0.166_666_65)
        * r
        + 0.5;
    let e = p * r * r + r + 1.0;
    let power = (t.to_bits() as i32 - ROUND.to_bits() as i32 + 127) << 23;
    e * f32::from_bits(power as u32)
}

/// `gelu_pytorch_tanh`: `x·σ(2u)` for u = √(2/π)·(x + 0.044715·x³).
#[inline(always)]
fn gelu_tanh_one(x: f32) -> f32 {
    let u = 0.797_884_6 * (x + 0.044_715 * x * x * x);
    x / (1.0 + exp(-2.0 * u))
}

/// SiLU(g)·up = g·σ(g)·up.
#[inline(always)]
fn silu_mul_one(g: f32, up: f32) -> f32 {
    g / (1.0 + exp(-g)) * up
}

fn gelu_slice(src: &[f32], dst: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has the feature the function is compiled for.
        return unsafe { gelu_avx2(src, dst) };
    }
    for (d, &x) in dst.iter_mut().zip(src) {
        *d = gelu_tanh_one(x);
    }
}

fn silu_mul_slice(gate: &[f32], up: &[f32], dst: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: as above.
        return unsafe { silu_mul_avx2(gate, up, dst) };
    }
    for ((d, &g), &u) in dst.iter_mut().zip(gate).zip(up) {
        *d = silu_mul_one(g, u);
    }
}

// The same loops compiled for AVX2: the inlined element functions become 8-wide.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gelu_avx2(src: &[f32], dst: &mut [f32]) {
    for (d, &x) in dst.iter_mut().zip(src) {
        *d = gelu_tanh_one(x);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn silu_mul_avx2(gate: &[f32], up: &[f32], dst: &mut [f32]) {
    for ((d, &g), &u) in dst.iter_mut().zip(gate).zip(up) {
        *d = silu_mul_one(g, u);
    }
}

/// `Σ e^(x − shift)` over `values`, summed in blocks of f32 lanes and then in f64: the softmax's
/// normaliser, which decoding computes over the whole vocabulary for every token's
/// log-probability.
pub fn sum_exp(values: &[f32], shift: f32) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: as above.
        return unsafe { sum_exp_avx2(values, shift) };
    }
    sum_exp_lanes(values, shift)
}

#[inline(always)]
fn sum_exp_lanes(values: &[f32], shift: f32) -> f64 {
    let mut total = 0f64;
    for block in values.chunks(1024) {
        // Eight independent sums, which the compiler keeps in one vector register.
        let mut lanes = [0f32; 8];
        let mut eights = block.chunks_exact(8);
        for c in &mut eights {
            for (l, &v) in lanes.iter_mut().zip(c) {
                *l += exp(v - shift);
            }
        }
        let tail: f32 = eights.remainder().iter().map(|&v| exp(v - shift)).sum();
        total += lanes.iter().map(|&l| l as f64).sum::<f64>() + tail as f64;
    }
    total
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sum_exp_avx2(values: &[f32], shift: f32) -> f64 {
    sum_exp_lanes(values, shift)
}

/// `x·cos + rotate_half(x)·sin` for `x` (tokens, heads, head_dim) in f32 on the CPU whose
/// tokens each hold their heads contiguously (a slice of a fused projection will do), and cos
/// and sin contiguous f32 of (tokens, head_dim) values; `None` for other tensors. The products
/// and sums are those of the differentiable form, in the same order, so the results are equal.
pub fn rotary(x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<Option<Tensor>> {
    let Ok((n, heads, d)) = x.dims3() else {
        return Ok(None);
    };
    let (storage, layout) = x.storage_and_layout();
    let stride = layout.stride();
    let Storage::Cpu(CpuStorage::F32(xs)) = &*storage else {
        return Ok(None);
    };
    if d % 2 != 0 || stride[2] != 1 || (heads > 1 && stride[1] != d) {
        return Ok(None);
    }
    let (cs, cl) = cos.storage_and_layout();
    let (ss, sl) = sin.storage_and_layout();
    let (Some(c), Some(s)) = (f32_values(&cs, cl), f32_values(&ss, sl)) else {
        return Ok(None);
    };
    if c.len() != n * d || s.len() != n * d {
        return Ok(None);
    }
    let (start, half, row) = (layout.start_offset(), d / 2, heads * d);
    let mut dst = vec![0f32; n * row];
    dst.par_chunks_mut(row)
        .enumerate()
        .with_min_len(16)
        .for_each(|(t, out)| {
            let src = &xs[start + t * stride[0]..][..row];
            let (c, s) = (&c[t * d..][..d], &s[t * d..][..d]);
            for (x, o) in src.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
                for i in 0..half {
                    o[i] = x[i] * c[i] + -x[i + half] * s[i];
                    o[i + half] = x[i + half] * c[i + half] + x[i] * s[i + half];
                }
            }
        });
    Tensor::from_vec(dst, (n, heads, d), &Device::Cpu).map(Some)
}

/// The values of a contiguous f32 CPU tensor's storage, or `None`.
fn f32_values<'a>(storage: &'a Storage, layout: &Layout) -> Option<&'a [f32]> {
    match (storage, layout.contiguous_offsets()) {
        (Storage::Cpu(CpuStorage::F32(v)), Some((start, end))) => Some(&v[start..end]),
        _ => None,
    }
}

/// GELU (tanh form) of a contiguous f32 CPU tensor; `None` for other tensors.
pub fn gelu_tanh(x: &Tensor) -> Result<Option<Tensor>> {
    let (storage, layout) = x.storage_and_layout();
    let Some(src) = f32_values(&storage, layout) else {
        return Ok(None);
    };
    let mut dst = vec![0f32; src.len()];
    dst.par_chunks_mut(CHUNK)
        .zip(src.par_chunks(CHUNK))
        .for_each(|(d, s)| gelu_slice(s, d));
    Tensor::from_vec(dst, x.shape(), &Device::Cpu).map(Some)
}

/// SiLU(gate)·up of two contiguous f32 CPU tensors of one shape; `None` for other tensors.
pub fn silu_mul(gate: &Tensor, up: &Tensor) -> Result<Option<Tensor>> {
    if gate.shape() != up.shape() {
        return Ok(None);
    }
    let (gs, gl) = gate.storage_and_layout();
    let (us, ul) = up.storage_and_layout();
    let (Some(g), Some(u)) = (f32_values(&gs, gl), f32_values(&us, ul)) else {
        return Ok(None);
    };
    let mut dst = vec![0f32; g.len()];
    dst.par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK).zip(u.par_chunks(CHUNK)))
        .for_each(|(d, (g, u))| silu_mul_slice(g, u, d));
    Tensor::from_vec(dst, gate.shape(), &Device::Cpu).map(Some)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exponential agrees with libm's to a few ulp over the whole range it is used on, and
    /// saturates instead of overflowing.
    #[test]
    fn exp_agrees_with_libm() {
        let mut worst = 0f32;
        for i in -86_999..88_000 {
            let x = i as f32 * 1e-3;
            worst = worst.max((exp(x) - x.exp()).abs() / x.exp());
        }
        assert!(worst < 4.0 * f32::EPSILON, "relative error {worst}");
        assert!(exp(200.0).is_finite() && exp(-200.0) > 0.0);
    }

    /// The softmax's normaliser agrees with a plain f64 sum over a vocabulary-sized row.
    #[test]
    fn sum_exp_agrees_with_a_plain_sum() {
        let row: Vec<f32> = (0..151_937)
            .map(|i| ((i as f32) * 0.37).sin() * 12.0)
            .collect();
        let max = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
        let want: f64 = row.iter().map(|&v| ((v - max) as f64).exp()).sum();
        assert!((sum_exp(&row, max) - want).abs() < 1e-6 * want);
        assert_eq!(sum_exp(&[], 0.0), 0.0);
    }

    /// The rotary kernel gives exactly the differentiable form's values, on a contiguous input
    /// and on a slice of a fused projection; other layouts are declined.
    #[test]
    fn rotary_equals_the_differentiable_form() {
        let dev = Device::Cpu;
        let (n, heads, d) = (5, 3, 8);
        let fused = Tensor::randn(0f32, 1.0, (n, 3, heads, d), &dev).unwrap();
        let cos = Tensor::randn(0f32, 1.0, (n, d), &dev).unwrap();
        let sin = Tensor::randn(0f32, 1.0, (n, d), &dev).unwrap();
        let slice = fused.narrow(1, 1, 1).unwrap().squeeze(1).unwrap();
        for x in [slice.contiguous().unwrap(), slice] {
            let got = rotary(&x, &cos, &sin).unwrap().expect("taken");
            let (c, s) = (cos.unsqueeze(1).unwrap(), sin.unsqueeze(1).unwrap());
            let want = x
                .broadcast_mul(&c)
                .unwrap()
                .add(
                    &crate::vlm::nn::rotate_half(&x)
                        .unwrap()
                        .broadcast_mul(&s)
                        .unwrap(),
                )
                .unwrap();
            assert_eq!(crate::vlm::max_diff(&got, &want), 0.0);
        }
        let across = fused.narrow(2, 0, 1).unwrap().squeeze(2).unwrap();
        assert!(
            rotary(&across.transpose(0, 1).unwrap(), &cos, &sin)
                .unwrap()
                .is_none()
        );
    }

    /// Both activations equal candle's ops, on odd lengths (vector tails, several tasks) and on
    /// values far out in either direction.
    #[test]
    fn activations_match_candle() {
        let dev = Device::Cpu;
        for n in [1, 7, CHUNK + 13] {
            let x = (Tensor::randn(0f32, 4.0, n, &dev).unwrap() * 3.0).unwrap();
            let up = Tensor::randn(0f32, 1.0, n, &dev).unwrap();
            let got = gelu_tanh(&x).unwrap().expect("taken");
            assert!(crate::vlm::max_diff(&got, &x.gelu().unwrap()) < 1e-5);
            let want = (x.silu().unwrap() * &up).unwrap();
            let got = silu_mul(&x, &up).unwrap().expect("taken");
            assert!(crate::vlm::max_diff(&got, &want) < 1e-5);
        }
        let far = Tensor::new(&[-1e30f32, -1e4, -30.0, 0.0, 30.0, 1e4, 1e30], &dev).unwrap();
        let got = gelu_tanh(&far).unwrap().unwrap();
        let want = Tensor::new(&[0f32, 0.0, 0.0, 0.0, 30.0, 1e4, 1e30], &dev).unwrap();
        assert!(crate::vlm::max_diff(&got, &want) < 1e-5);
        let bf = far.to_dtype(candle_core::DType::BF16).unwrap();
        assert!(gelu_tanh(&bf).unwrap().is_none());
        assert!(
            silu_mul(&far, &far.narrow(0, 0, 2).unwrap())
                .unwrap()
                .is_none()
        );
    }
}
