//! VT-GRPO's objective for one group of completions of a prompt, as the authors' `train/grpo.py`
//! computes it (Dr.GRPO-style advantages, PPO's clipped ratio, a k3 KL estimate to the frozen
//! reference, and the gate-contrastive term on the best and worst completion).
//!
//! Log-probabilities are (T,) tensors of one completion's tokens: `lp` from the policy being
//! trained (differentiable), `old` from the policy that sampled it, `reference` from the frozen
//! reference model.

use candle_core::{Result, Tensor};

/// The objective's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Objective {
    /// PPO's clip range ε: the ratio is clipped to [1 − ε, 1 + ε].
    pub clip: f64,
    /// The KL term's weight β.
    pub beta: f64,
    /// The gate-contrastive term's weight α.
    pub alpha: f64,
    /// The gate-contrastive temperature τ.
    pub tau: f64,
}

impl Objective {
    /// The authors' training script: α = 0.01.
    pub fn reference() -> Objective {
        Objective {
            clip: 0.2,
            beta: 0.04,
            alpha: 0.01,
            tau: 1.0,
        }
    }

    /// The paper's α = 0.05, otherwise as [`Objective::reference`].
    pub fn paper() -> Objective {
        Objective {
            alpha: 0.05,
            ..Objective::reference()
        }
    }
}

/// The largest advantage either way.
const MAX_ADVANTAGE: f64 = 3.0;
/// A group whose rewards spread less than this (unbiased standard deviation) teaches nothing.
const MIN_SPREAD: f64 = 1e-3;
/// The log-ratio to the reference is clamped to ±this before the KL estimate.
const MAX_LOG_RATIO: f64 = 10.0;
/// A step whose loss is larger than this (or not finite) is skipped.
pub const MAX_LOSS: f64 = 10.0;

/// Group-relative advantages: each reward minus the group's mean, clamped to ±3 (no division by
/// the spread); all zero when the rewards' unbiased standard deviation is at most 1e-3.
pub fn advantages(rewards: &[f64]) -> Vec<f64> {
    let n = rewards.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let mean = rewards.iter().sum::<f64>() / n as f64;
    let var = rewards.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    if var.sqrt() <= MIN_SPREAD {
        return vec![0.0; n];
    }
    rewards
        .iter()
        .map(|r| (r - mean).clamp(-MAX_ADVANTAGE, MAX_ADVANTAGE))
        .collect()
}

/// The k3 estimate of KL(policy ‖ reference) per token: `e^Δ − 1 − Δ` for
/// Δ = clamp(reference − lp, ±10).
pub fn k3(lp: &Tensor, reference: &Tensor) -> Result<Tensor> {
    let delta = (reference - lp)?.clamp(-MAX_LOG_RATIO, MAX_LOG_RATIO)?;
    (delta.exp()? - 1.0)? - delta
}

/// PPO's clipped surrogate per token, negated to be minimised: `−min(ρ·A, clip(ρ)·A)` for
/// ρ = e^(lp − old).
pub fn clipped_surrogate(lp: &Tensor, old: &Tensor, advantage: f64, clip: f64) -> Result<Tensor> {
    let ratio = (lp - old)?.exp()?;
    let unclipped = (&ratio * advantage)?;
    let clipped = (ratio.clamp(1.0 - clip, 1.0 + clip)? * advantage)?;
    unclipped.minimum(&clipped)?.neg()
}

/// One completion's loss: the clipped surrogate plus β times the KL estimate, averaged over its
/// tokens.
pub fn completion_loss(
    lp: &Tensor,
    old: &Tensor,
    reference: &Tensor,
    advantage: f64,
    o: &Objective,
) -> Result<Tensor> {
    let per_token =
        (clipped_surrogate(lp, old, advantage, o.clip)? + (k3(lp, reference)? * o.beta)?)?;
    per_token.mean_all()
}

/// The share of a completion's tokens whose ratio was clipped (for the log).
pub fn clipped_share(lp: &Tensor, old: &Tensor, clip: f64) -> Result<f64> {
    let ratio: Vec<f32> = (lp - old)?.exp()?.to_vec1()?;
    let out = ratio
        .iter()
        .filter(|&&r| (r as f64) < 1.0 - clip || (r as f64) > 1.0 + clip)
        .count();
    Ok(out as f64 / ratio.len().max(1) as f64)
}

/// The best and the worst completion of a group (the first of equals, as argmax and argmin
/// take), or `None` when all rewards are equal.
pub fn best_and_worst(rewards: &[f64]) -> Option<(usize, usize)> {
    let mut best = 0;
    let mut worst = 0;
    for (i, &r) in rewards.iter().enumerate() {
        if r > rewards[best] {
            best = i;
        }
        if r < rewards[worst] {
            worst = i;
        }
    }
    (rewards.get(best)? > rewards.get(worst)?).then_some((best, worst))
}

/// The gate-contrastive loss `−log(σ((m_best − m_worst)/τ) + 1e-8)` of the mean token
/// log-probabilities (scalars) of the best and the worst completion: it pushes the policy,
/// gate included, to make the better completion the likelier.
pub fn gate_contrastive(best: &Tensor, worst: &Tensor, tau: f64) -> Result<Tensor> {
    let margin = ((best - worst)? / tau)?;
    let sigmoid = candle_nn::ops::sigmoid(&margin)?;
    (sigmoid + 1e-8)?.log()?.neg()
}

/// Whether a step's loss may be applied: finite and at most [`MAX_LOSS`] in size.
pub fn usable(loss: f64) -> bool {
    loss.is_finite() && loss.abs() <= MAX_LOSS
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn t(v: &[f32]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    fn values(x: &Tensor) -> Vec<f32> {
        x.flatten_all().unwrap().to_vec1().unwrap()
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
    }

    #[test]
    fn advantages_are_centred_clamped_and_zero_for_a_flat_group() {
        assert_eq!(advantages(&[1.0, 2.0, 3.0]), [-1.0, 0.0, 1.0]);
        assert_eq!(advantages(&[0.0, 10.0]), [-3.0, 3.0]);
        // Unbiased spread 7e-4: below the threshold.
        assert_eq!(advantages(&[0.5, 0.5, 0.501]), [0.0, 0.0, 0.0]);
        assert_eq!(advantages(&[0.7]), [0.0]);
    }

    #[test]
    fn k3_and_the_clipped_ratio_match_hand_computed_values() {
        // Δ = −1: e⁻¹ − 1 + 1; Δ = 1: e − 2; Δ = 20 clamps to 10.
        let got = values(&k3(&t(&[-1.0, -2.0, -30.0]), &t(&[-2.0, -1.0, -10.0])).unwrap());
        let e = std::f32::consts::E;
        assert!(
            close(&got, &[1.0 / e, e - 2.0, 10f32.exp() - 11.0]),
            "{got:?}"
        );
        // ρ = 1.5 and 0.5 against ε = 0.2, for A = 1 and A = −1.
        let (lp, old) = (t(&[1.5f32.ln(), 0.5f32.ln()]), t(&[0.0, 0.0]));
        let up = values(&clipped_surrogate(&lp, &old, 1.0, 0.2).unwrap());
        let down = values(&clipped_surrogate(&lp, &old, -1.0, 0.2).unwrap());
        assert!(close(&up, &[-1.2, -0.5]), "{up:?}");
        assert!(close(&down, &[1.5, 0.8]), "{down:?}");
        assert_eq!(clipped_share(&lp, &old, 0.2).unwrap(), 1.0);
        assert_eq!(clipped_share(&old, &old, 0.2).unwrap(), 0.0);
    }

    /// At the single update old = current, so ρ = 1 and the surrogate's gradient is −A per
    /// token, averaged over the tokens; the KL term adds β·(1 − e^Δ) per token.
    #[test]
    fn the_completion_loss_and_its_gradient() {
        let lp = Var::from_tensor(&t(&[-1.0, -2.0])).unwrap();
        let old = lp.as_tensor().detach();
        let reference = t(&[-1.5, -1.5]);
        let o = Objective::reference();
        let loss = completion_loss(lp.as_tensor(), &old, &reference, 2.0, &o).unwrap();
        let kl = |d: f32| d.exp() - 1.0 - d;
        let want = (-2.0 + 0.04 * kl(-0.5) + -2.0 + 0.04 * kl(0.5)) / 2.0;
        assert!((loss.to_scalar::<f32>().unwrap() - want).abs() < 1e-6);
        let grads = loss.backward().unwrap();
        let g = values(grads.get(lp.as_tensor()).unwrap());
        let dk = |d: f32| 1.0 - d.exp();
        assert!(
            close(
                &g,
                &[
                    (-2.0 + 0.04 * dk(-0.5)) / 2.0,
                    (-2.0 + 0.04 * dk(0.5)) / 2.0
                ]
            ),
            "{g:?}"
        );
    }

    #[test]
    fn the_gate_contrastive_loss_and_the_guard() {
        let best = Var::from_tensor(&Tensor::new(-1.0f32, &Device::Cpu).unwrap()).unwrap();
        let worst = Tensor::new(-1.0f32, &Device::Cpu).unwrap();
        let loss = gate_contrastive(best.as_tensor(), &worst, 1.0).unwrap();
        assert!((loss.to_scalar::<f32>().unwrap() - 2f32.ln()).abs() < 1e-6);
        // d/dm_best = −(1 − σ(0))/τ = −0.5.
        let g = loss.backward().unwrap();
        assert!((g.get(best.as_tensor()).unwrap().to_scalar::<f32>().unwrap() + 0.5).abs() < 1e-6);
        assert_eq!(best_and_worst(&[0.2, 0.9, 0.1, 0.9]), Some((1, 2)));
        assert_eq!(best_and_worst(&[0.3, 0.3]), None);
        assert!(usable(9.9) && !usable(-10.5) && !usable(f64::NAN));
    }
}
