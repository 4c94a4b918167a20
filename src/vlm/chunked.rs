//! Attention over chunks of heads and query rows, so that no pass holds the score matrices of
//! all heads at once: 32 frames of 768×384 give the 8B's decoder about 10k tokens, whose scores
//! take 6 GB per layer in bf16 and more than that again for the softmax and its gradient.
//!
//! For generation only the forward pass is chunked. For training, [`attend`] gives the chunked
//! output a backward pass of its own (a candle custom op) that recomputes each chunk's scores
//! from the queries and keys instead of keeping them, as FlashAttention's backward does: only the
//! queries, keys, values and the output stay alive between the passes.

use candle_core::{CpuStorage, CustomOp3, D, DType, Layout, Result, Shape, Tensor};

use super::nn::{attention, cpu_storage, hand_over};

/// The most attention scores one chunk holds (64 MiB in f32).
pub const SCORE_BUDGET: usize = 1 << 24;

/// How the model runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Generation: a KV cache, attention chunked only where its scores would exceed the budget.
    #[default]
    Generate,
    /// Training: no KV cache, and attention whose backward pass recomputes its scores chunk by
    /// chunk, holding at most `budget` of them at once.
    Train {
        /// Scores per chunk.
        budget: usize,
    },
}

/// Heads per chunk and query rows per chunk for (heads, q, k) scores within `budget`.
fn chunking(heads: usize, q: usize, k: usize, budget: usize) -> (usize, usize) {
    let per_head = (q * k).max(1);
    if budget >= per_head {
        ((budget / per_head).min(heads), q)
    } else {
        (1, (budget / k.max(1)).clamp(1, q))
    }
}

/// The chunks (first head, heads, first row, rows) of (heads, q, k) scores.
fn chunks(heads: usize, q: usize, k: usize, budget: usize) -> Vec<(usize, usize, usize, usize)> {
    let (hs, rs) = chunking(heads, q, k, budget);
    let mut out = Vec::new();
    for h in (0..heads).step_by(hs) {
        for r in (0..q).step_by(rs) {
            out.push((h, hs.min(heads - h), r, rs.min(q - r)));
        }
    }
    out
}

/// Scaled dot-product attention of (heads, q, d) queries on (heads, k, d) keys and values with
/// an optional additive (q, k) mask, computed chunk by chunk (no gradient is recorded).
pub fn forward(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    budget: usize,
) -> Result<Tensor> {
    let (heads, lq, _) = q.dims3()?;
    let lk = k.dim(1)?;
    let parts = chunks(heads, lq, lk, budget);
    if parts.len() == 1 {
        return attention(q, k, v, mask);
    }
    let mut rows = Vec::new();
    let mut out = Vec::new();
    for (h, hn, r, rn) in parts {
        let m = mask.map(|m| m.narrow(0, r, rn)).transpose()?;
        rows.push(attention(
            &q.narrow(0, h, hn)?.narrow(1, r, rn)?,
            &k.narrow(0, h, hn)?,
            &v.narrow(0, h, hn)?,
            m.as_ref(),
        )?);
        if r + rn == lq {
            out.push(Tensor::cat(&rows, 1)?);
            rows.clear();
        }
    }
    Tensor::cat(&out, 0)
}

/// Attention as [`forward`] computes it; in [`Mode::Train`] with a backward pass that
/// recomputes the scores chunk by chunk.
pub fn attend(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    mask: Option<&Tensor>,
    mode: Mode,
) -> Result<Tensor> {
    match mode {
        Mode::Generate => forward(q, k, v, mask, SCORE_BUDGET),
        Mode::Train { budget } => {
            let out = hand_over(forward(
                &q.detach(),
                &k.detach(),
                &v.detach(),
                mask,
                budget,
            )?)?;
            let op = Recomputed {
                out,
                mask: mask.map(Tensor::detach),
                budget,
            };
            q.apply_op3(k, v, op)
        }
    }
}

/// The op whose forward hands over the output computed beforehand and whose backward
/// recomputes the scores.
struct Recomputed {
    /// The output, contiguous from offset 0 (its storage is handed over as it is).
    out: Tensor,
    mask: Option<Tensor>,
    budget: usize,
}

impl CustomOp3 for Recomputed {
    fn name(&self) -> &'static str {
        "chunked-attention"
    }

    fn cpu_fwd(
        &self,
        _: &CpuStorage,
        _: &Layout,
        _: &CpuStorage,
        _: &Layout,
        _: &CpuStorage,
        _: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        cpu_storage(&self.out)
    }

    #[cfg(feature = "cuda")]
    fn cuda_fwd(
        &self,
        _: &candle_core::CudaStorage,
        _: &Layout,
        _: &candle_core::CudaStorage,
        _: &Layout,
        _: &candle_core::CudaStorage,
        _: &Layout,
    ) -> Result<(candle_core::CudaStorage, Shape)> {
        super::nn::cuda_storage(&self.out)
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dq, dk, dv) = backward(
            &q.detach(),
            &k.detach(),
            &v.detach(),
            &self.out,
            &grad.detach(),
            self.mask.as_ref(),
            self.budget,
        )?;
        Ok((Some(dq), Some(dk), Some(dv)))
    }
}

/// The gradients of attention's queries, keys and values given the output `o` and its gradient
/// `go`, in f32 and chunk by chunk: with P = softmax(S), S = q·kᵀ·scale + mask,
/// dv = Pᵀ·go, dS = P ⊙ (go·vᵀ − rowsum(go ⊙ o)), dq = dS·k·scale, dk = dSᵀ·q·scale.
fn backward(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    o: &Tensor,
    go: &Tensor,
    mask: Option<&Tensor>,
    budget: usize,
) -> Result<(Tensor, Tensor, Tensor)> {
    let dtype = q.dtype();
    let (heads, lq, d) = q.dims3()?;
    let lk = k.dim(1)?;
    let scale = 1.0 / (d as f64).sqrt();
    let f = |t: &Tensor| t.to_dtype(DType::F32);
    let (mut dq, mut dk, mut dv) = (Vec::new(), Vec::new(), Vec::new());
    let mut rows = Vec::new();
    let (mut dk_h, mut dv_h): (Option<Tensor>, Option<Tensor>) = (None, None);
    for (h, hn, r, rn) in chunks(heads, lq, lk, budget) {
        let qc = f(&q.narrow(0, h, hn)?.narrow(1, r, rn)?)?;
        let kc = f(&k.narrow(0, h, hn)?)?;
        let vc = f(&v.narrow(0, h, hn)?)?;
        let oc = f(&o.narrow(0, h, hn)?.narrow(1, r, rn)?)?;
        let gc = f(&go.narrow(0, h, hn)?.narrow(1, r, rn)?)?;
        let mut s = (qc.matmul(&kc.t()?)? * scale)?;
        if let Some(m) = mask {
            s = s.broadcast_add(&f(&m.narrow(0, r, rn)?)?)?;
        }
        let p = candle_nn::ops::softmax_last_dim(&s)?;
        drop(s);
        let pv = p.t()?.matmul(&gc)?;
        dv_h = Some(match dv_h.take() {
            Some(acc) => (acc + pv)?,
            None => pv,
        });
        let dp = gc.matmul(&vc.t()?)?;
        let delta = (&gc * &oc)?.sum_keepdim(D::Minus1)?;
        let ds = (p * dp.broadcast_sub(&delta)?)?;
        rows.push((ds.matmul(&kc)? * scale)?);
        let kq = (ds.t()?.matmul(&qc)? * scale)?;
        dk_h = Some(match dk_h.take() {
            Some(acc) => (acc + kq)?,
            None => kq,
        });
        if r + rn == lq {
            dq.push(Tensor::cat(&rows, 1)?);
            rows.clear();
            dk.extend(dk_h.take());
            dv.extend(dv_h.take());
        }
    }
    let join = |parts: Vec<Tensor>| Tensor::cat(&parts, 0)?.to_dtype(dtype);
    Ok((join(dq)?, join(dk)?, join(dv)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    use crate::vlm::max_diff;

    #[test]
    fn chunks_cover_every_head_and_row_once() {
        for (heads, q, k, budget) in [
            (6, 40, 40, 1),
            (6, 40, 40, 3200),
            (6, 40, 40, 5000),
            (3, 7, 9, 20),
        ] {
            let mut seen = vec![0; heads * q];
            for (h, hn, r, rn) in chunks(heads, q, k, budget) {
                assert!(
                    hn == 1 || rn == q,
                    "a chunk of several heads takes all their rows"
                );
                for hh in h..h + hn {
                    for rr in r..r + rn {
                        seen[hh * q + rr] += 1;
                    }
                }
            }
            assert!(seen.iter().all(|&n| n == 1), "{heads} {q} {k} {budget}");
        }
    }

    #[test]
    fn chunked_forward_equals_the_whole() {
        let dev = Device::Cpu;
        let t = |seed: u64| {
            let mut x = crate::rng::Rng::new(seed);
            let v: Vec<f32> = (0..6 * 40 * 8).map(|_| x.range(-2.0, 2.0) as f32).collect();
            Tensor::from_vec(v, (6, 40, 8), &dev).unwrap()
        };
        let (q, k, v) = (t(1), t(2), t(3));
        let whole = attention(&q, &k, &v, None).unwrap();
        for budget in [1, 3200, 5000] {
            let parts = forward(&q, &k, &v, None, budget).unwrap();
            assert!(max_diff(&whole, &parts) < 1e-6, "budget {budget}");
        }
    }

    /// The recomputed gradients equal those of candle's own ops through the whole score matrix,
    /// with a causal mask and chunks of one head and a few rows.
    #[test]
    fn recomputed_gradients_equal_the_plain_ones() {
        let dev = Device::Cpu;
        let mut rng = crate::rng::Rng::new(7);
        let mut var = |shape: (usize, usize, usize)| {
            let n = shape.0 * shape.1 * shape.2;
            let v: Vec<f32> = (0..n).map(|_| rng.range(-2.0, 2.0) as f32).collect();
            Var::from_tensor(&Tensor::from_vec(v, shape, &dev).unwrap()).unwrap()
        };
        let (q, k, v) = (var((4, 12, 8)), var((4, 12, 8)), var((4, 12, 8)));
        let w = var((4, 12, 8));
        let mask: Vec<f32> = (0..12)
            .flat_map(|i| (0..12).map(move |j| if j > i { f32::NEG_INFINITY } else { 0.0 }))
            .collect();
        let mask = Tensor::from_vec(mask, (12, 12), &dev).unwrap();
        let loss = |o: Tensor| (o * w.as_tensor()).unwrap().sum_all().unwrap();
        let plain = loss(attention(&q, &k, &v, Some(&mask)).unwrap())
            .backward()
            .unwrap();
        for budget in [1, 30, 144, 1000] {
            let out = attend(&q, &k, &v, Some(&mask), Mode::Train { budget }).unwrap();
            let ours = loss(out).backward().unwrap();
            for (name, t) in [("q", &q), ("k", &k), ("v", &v)] {
                let d = max_diff(plain.get(t).unwrap(), ours.get(t).unwrap());
                assert!(d < 1e-5, "budget {budget}: d{name} differs by {d}");
            }
        }
        // A backward pass that forgets the mask gives other gradients: the test can fail.
        let out = hand_over(forward(&q, &k, &v, Some(&mask), 30).unwrap()).unwrap();
        let op = Recomputed {
            out,
            mask: None,
            budget: 30,
        };
        let forgot = loss(q.apply_op3(&k, &v, op).unwrap()).backward().unwrap();
        assert!(max_diff(plain.get(&q).unwrap(), forgot.get(&q).unwrap()) > 1e-2);
    }
}
