//! Products of a few rows with a linear layer's weight on the CPU, for decoding.
//!
//! Decoding one token multiplies a single row by every weight matrix, so its speed is how fast
//! the weights stream from memory. candle's general matrix product is built for large blocks;
//! here each output is the dot product of one contiguous weight row with each input row, the
//! weight rows are split between threads, and bf16 weights are widened to f32 as they are read
//! (half the bytes to stream, and the sums stay in f32).

use candle_core::{CpuStorage, DType, Device, Result, Storage, Tensor};
use rayon::prelude::*;

/// The most input rows this path takes: beyond that the weights are reused enough for a
/// blocked matrix product to win.
pub const MAX_ROWS: usize = 8;

/// Weight rows per parallel task (a few hundred KiB of f32 weights).
const ROWS_PER_TASK: usize = 64;

/// `x · weightᵀ` for `x` (rows, in) with at most [`MAX_ROWS`] rows and a contiguous f32 or bf16
/// `weight` (out, in), both on the CPU, in f32; `None` when the product is not of that kind.
pub fn matvec(x: &Tensor, weight: &Tensor) -> Result<Option<Tensor>> {
    if !super::fast_paths::own_kernels(x.device()) || !weight.device().is_cpu() {
        return Ok(None);
    }
    let (Ok((rows, inp)), Ok((out, w_in))) = (x.dims2(), weight.dims2()) else {
        return Ok(None);
    };
    if rows == 0 || rows > MAX_ROWS || inp != w_in || !weight.is_contiguous() {
        return Ok(None);
    }
    let xs: Vec<f32> = x.to_dtype(DType::F32)?.flatten_all()?.to_vec1()?;
    let (storage, layout) = weight.storage_and_layout();
    let start = layout.start_offset();
    // Each task fills the outputs of its weight rows for every input row: `y` is laid out
    // (out, rows) here and transposed at the end.
    let fill = |task: usize, dst: &mut [f32], dot: &(dyn Fn(usize, &[f32]) -> f32 + Sync)| {
        for (i, cell) in dst.iter_mut().enumerate() {
            let (j, r) = (task * ROWS_PER_TASK + i / rows, i % rows);
            *cell = dot(j, &xs[r * inp..(r + 1) * inp]);
        }
    };
    let mut by_weight = vec![0f32; rows * out];
    match &*storage {
        Storage::Cpu(CpuStorage::F32(w)) => {
            let w = &w[start..start + out * inp];
            let dot = |j: usize, x: &[f32]| dot_f32(&w[j * inp..(j + 1) * inp], x);
            by_weight
                .par_chunks_mut(ROWS_PER_TASK * rows)
                .enumerate()
                .for_each(|(t, dst)| fill(t, dst, &dot));
        }
        Storage::Cpu(CpuStorage::BF16(w)) => {
            let w = &w[start..start + out * inp];
            // SAFETY: half::bf16 is a transparent u16.
            let bits: &[u16] = unsafe { std::slice::from_raw_parts(w.as_ptr().cast(), w.len()) };
            let dot = |j: usize, x: &[f32]| dot_bf16(&bits[j * inp..(j + 1) * inp], x);
            by_weight
                .par_chunks_mut(ROWS_PER_TASK * rows)
                .enumerate()
                .for_each(|(t, dst)| fill(t, dst, &dot));
        }
        _ => return Ok(None),
    }
    drop(storage);
    let mut y = vec![0f32; rows * out];
    for j in 0..out {
        for r in 0..rows {
            y[r * out + j] = by_weight[j * rows + r];
        }
    }
    Ok(Some(Tensor::from_vec(y, (rows, out), &Device::Cpu)?))
}

/// The dot product of two equally long f32 slices.
fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for.
        return unsafe { x86::dot_f32(a, b) };
    }
    dot_portable(a.iter().copied(), b)
}

/// The dot product of bf16 values (as bits) with f32 values.
fn dot_bf16(a: &[u16], b: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: as above.
        return unsafe { x86::dot_bf16(a, b) };
    }
    dot_portable(a.iter().map(|&h| f32::from_bits((h as u32) << 16)), b)
}

/// Eight running sums, which compilers keep in vector registers.
fn dot_portable(a: impl Iterator<Item = f32>, b: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    for (i, (x, y)) in a.zip(b).enumerate() {
        acc[i % 8] += x * y;
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// Sum of the eight lanes.
    #[target_feature(enable = "avx2,fma")]
    fn lanes(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut i = 0;
        // SAFETY: every load reads 8 values at i < n - 7.
        unsafe {
            while i + 32 <= n {
                for (k, s) in acc.iter_mut().enumerate() {
                    let o = i + 8 * k;
                    *s =
                        _mm256_fmadd_ps(_mm256_loadu_ps(pa.add(o)), _mm256_loadu_ps(pb.add(o)), *s);
                }
                i += 32;
            }
            while i + 8 <= n {
                acc[0] = _mm256_fmadd_ps(
                    _mm256_loadu_ps(pa.add(i)),
                    _mm256_loadu_ps(pb.add(i)),
                    acc[0],
                );
                i += 8;
            }
        }
        let sum = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
        let tail: f32 = a[i..n].iter().zip(&b[i..n]).map(|(x, y)| x * y).sum();
        lanes(sum) + tail
    }

    /// Eight bf16 values at `p` widened to f32.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn widen(p: *const u16) -> __m256 {
        // SAFETY: the caller makes sure 8 values can be read at p.
        let h = unsafe { _mm_loadu_si128(p.cast()) };
        _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_cvtepu16_epi32(h), 16))
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot_bf16(a: &[u16], b: &[f32]) -> f32 {
        let n = a.len().min(b.len());
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mut acc = [_mm256_setzero_ps(); 4];
        let mut i = 0;
        // SAFETY: as in dot_f32.
        unsafe {
            while i + 32 <= n {
                for (k, s) in acc.iter_mut().enumerate() {
                    let o = i + 8 * k;
                    *s = _mm256_fmadd_ps(widen(pa.add(o)), _mm256_loadu_ps(pb.add(o)), *s);
                }
                i += 32;
            }
            while i + 8 <= n {
                acc[0] = _mm256_fmadd_ps(widen(pa.add(i)), _mm256_loadu_ps(pb.add(i)), acc[0]);
                i += 8;
            }
        }
        let sum = _mm256_add_ps(_mm256_add_ps(acc[0], acc[1]), _mm256_add_ps(acc[2], acc[3]));
        let tail: f32 = a[i..n]
            .iter()
            .zip(&b[i..n])
            .map(|(&h, y)| f32::from_bits((h as u32) << 16) * y)
            .sum();
        lanes(sum) + tail
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The product equals candle's for f32 and bf16 weights, odd widths (vector tails) and
    /// several rows; shapes outside the path are declined, and so is everything when the
    /// plain-ops switch is on.
    #[test]
    fn matches_candle_matmul() {
        let dev = Device::Cpu;
        for (rows, inp, out) in [(1, 67, 130), (3, 256, 64), (8, 1000, 9), (1, 7, 3)] {
            let x = Tensor::randn(0f32, 1.0, (rows, inp), &dev).unwrap();
            let w = Tensor::randn(0f32, 1.0, (out, inp), &dev).unwrap();
            let want = x.matmul(&w.t().unwrap()).unwrap();
            if crate::vlm::fast_paths::plain_ops() {
                // VTI_PLAIN_OPS=1: the product is left to candle, as on CUDA.
                assert!(matvec(&x, &w).unwrap().is_none());
                continue;
            }
            let got = matvec(&x, &w).unwrap().expect("taken");
            assert!(crate::vlm::max_diff(&got, &want) < 1e-3 * (inp as f32).sqrt());
            let wb = w.to_dtype(DType::BF16).unwrap();
            let want = x
                .matmul(&wb.to_dtype(DType::F32).unwrap().t().unwrap())
                .unwrap();
            let got = matvec(&x, &wb).unwrap().expect("taken");
            assert!(crate::vlm::max_diff(&got, &want) < 1e-3 * (inp as f32).sqrt());
        }
        let big = Tensor::zeros((MAX_ROWS + 1, 4), DType::F32, &dev).unwrap();
        let w = Tensor::zeros((2, 4), DType::F32, &dev).unwrap();
        assert!(matvec(&big, &w).unwrap().is_none());
        assert!(
            matvec(&big.narrow(0, 0, 1).unwrap(), &w.t().unwrap())
                .unwrap()
                .is_none()
        );
    }
}
