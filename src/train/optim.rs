//! AdamW with parameter groups (PyTorch's decoupled weight decay), Hugging Face's cosine
//! schedule with linear warm-up, and clipping by the global gradient norm.

use candle_core::backprop::GradStore;
use candle_core::{DType, Result, Tensor, Var};
use serde::{Deserialize, Serialize};

/// Learning rate and weight decay of a group of parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Group {
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

/// One trained tensor and its Adam moments.
pub struct Param {
    /// Its checkpoint name.
    pub name: String,
    /// The variable.
    pub var: Var,
    /// Index into the optimiser's groups.
    pub group: usize,
    /// Whether weight decay applies.
    pub decay: bool,
    m: Tensor,
    v: Tensor,
    /// An f32 copy of a lower-precision weight, updated in its place (mixed precision).
    master: Option<Tensor>,
}

/// Whether `name` is exempt from weight decay, as the authors' trainer decides: its lower-cased
/// name contains `bias` or `norm` (`layer_norm` and `layernorm` included). VTMod's gate and the
/// encoder's GroupNorm weights (`features.1.weight`, …) therefore decay.
pub fn no_decay(name: &str) -> bool {
    let n = name.to_lowercase();
    n.contains("bias") || n.contains("norm")
}

/// AdamW over groups of parameters.
pub struct AdamW {
    /// The parameters, in a fixed order.
    pub params: Vec<Param>,
    /// The groups.
    pub groups: Vec<Group>,
    /// β₁, β₂.
    pub betas: (f64, f64),
    /// ε.
    pub eps: f64,
    /// Updates made.
    pub steps: usize,
}

impl AdamW {
    /// An optimiser for `params` (name, variable, group), with zero moments in each
    /// parameter's dtype (the authors' pure-bf16 numerics on a GPU).
    pub fn new(params: Vec<(String, Var, usize)>, groups: Vec<Group>) -> Result<AdamW> {
        Self::build(params, groups, false)
    }

    /// [`AdamW::new`] with an f32 master copy and f32 moments for every parameter of lower
    /// precision: the update is applied to the copy and the weight is its rounding. VT-GRPO needs
    /// it in bf16, where an update of 1e-6 is lost against most weights (bf16 keeps 8 bits).
    pub fn mixed(params: Vec<(String, Var, usize)>, groups: Vec<Group>) -> Result<AdamW> {
        Self::build(params, groups, true)
    }

    fn build(params: Vec<(String, Var, usize)>, groups: Vec<Group>, mixed: bool) -> Result<AdamW> {
        let params = params
            .into_iter()
            .map(|(name, var, group)| {
                let w = var.as_tensor();
                let master = match mixed && w.dtype() != DType::F32 {
                    true => Some(w.to_dtype(DType::F32)?.detach()),
                    false => None,
                };
                let zeros = master.as_ref().unwrap_or(w).zeros_like()?;
                Ok(Param {
                    decay: !no_decay(&name),
                    name,
                    var,
                    group,
                    m: zeros.clone(),
                    v: zeros,
                    master,
                })
            })
            .collect::<Result<_>>()?;
        Ok(AdamW {
            params,
            groups,
            betas: (0.9, 0.999),
            eps: 1e-8,
            steps: 0,
        })
    }

    /// One update with the gradients `grads` (one per parameter, in order; `None` where a
    /// parameter got none), each group's learning rate multiplied by `scale`.
    pub fn step(&mut self, grads: &[Option<Tensor>], scale: f64) -> Result<()> {
        self.steps += 1;
        let (b1, b2) = self.betas;
        let t = self.steps as i32;
        let (c1, c2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        for (p, g) in self.params.iter_mut().zip(grads) {
            let Some(g) = g else { continue };
            let group = self.groups[p.group];
            let lr = group.lr * scale;
            let g = g.detach().to_dtype(p.m.dtype())?;
            p.m = ((&p.m * b1)? + (&g * (1.0 - b1))?)?.detach();
            p.v = ((&p.v * b2)? + (g.sqr()? * (1.0 - b2))?)?.detach();
            let mut w = match &p.master {
                Some(m) => m.clone(),
                None => p.var.as_tensor().detach(),
            };
            if p.decay && group.weight_decay > 0.0 {
                w = (w * (1.0 - lr * group.weight_decay))?;
            }
            let update = ((&p.m / c1)? / ((&p.v / c2)?.sqrt()? + self.eps)?)?;
            let w = (w - (update * lr)?)?;
            match &mut p.master {
                Some(m) => {
                    p.var.set(&w.to_dtype(p.var.dtype())?)?;
                    *m = w;
                }
                None => p.var.set(&w)?,
            }
        }
        Ok(())
    }

    /// The moments, for a resumable checkpoint: `m.NAME` and `v.NAME`, and `master.NAME` for
    /// the master copies of [`AdamW::mixed`].
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.params
            .iter()
            .flat_map(|p| {
                let master = p.master.clone().map(|t| (format!("master.{}", p.name), t));
                [
                    (format!("m.{}", p.name), p.m.clone()),
                    (format!("v.{}", p.name), p.v.clone()),
                ]
                .into_iter()
                .chain(master)
            })
            .collect()
    }

    /// Restores moments saved by [`AdamW::state`]; every parameter must have both.
    pub fn restore(
        &mut self,
        state: &std::collections::HashMap<String, Tensor>,
        steps: usize,
    ) -> std::result::Result<(), String> {
        for p in &mut self.params {
            let mut slots = vec![("m", &mut p.m), ("v", &mut p.v)];
            if let Some(m) = &mut p.master {
                slots.push(("master", m));
            }
            for (key, slot) in slots {
                let t = state
                    .get(&format!("{key}.{}", p.name))
                    .ok_or_else(|| format!("has no optimiser state for {}", p.name))?;
                if t.dims() != slot.dims() {
                    return Err(format!(
                        "optimiser state for {} has shape {:?}",
                        p.name,
                        t.dims()
                    ));
                }
                *slot = t.to_dtype(slot.dtype()).map_err(|e| e.to_string())?;
            }
        }
        self.steps = steps;
        Ok(())
    }
}

/// The learning-rate factor at optimiser step `step` (0-based) of `total` with `warmup` steps of
/// linear warm-up, then a half cosine to 0 (`get_cosine_schedule_with_warmup`; as there, the
/// first update of a warm-up has factor 0).
pub fn cosine_factor(step: usize, total: usize, warmup: usize) -> f64 {
    if step < warmup {
        return step as f64 / warmup.max(1) as f64;
    }
    let progress = (step - warmup) as f64 / (total.saturating_sub(warmup)).max(1) as f64;
    (0.5 * (1.0 + (std::f64::consts::PI * progress).cos())).max(0.0)
}

/// Warm-up steps for a ratio of `total` (rounded up, as Hugging Face's trainer does).
pub fn warmup_steps(total: usize, ratio: f64) -> usize {
    (total as f64 * ratio).ceil() as usize
}

/// Gradients summed over the micro-batches of one optimiser step.
pub struct Accumulated {
    /// One per parameter.
    pub grads: Vec<Option<Tensor>>,
}

impl Accumulated {
    /// Nothing yet, for `n` parameters.
    pub fn new(n: usize) -> Accumulated {
        Accumulated {
            grads: vec![None; n],
        }
    }

    /// Adds the gradients in `store` of `params`.
    pub fn add(&mut self, params: &[Param], store: &GradStore) -> Result<()> {
        for (slot, p) in self.grads.iter_mut().zip(params) {
            if let Some(g) = store.get(p.var.as_tensor()) {
                // A gradient is computed from the step's activations; detached, it does not
                // keep the step's whole graph alive in the optimiser's moments. It is summed in
                // the parameter's dtype, as the authors' pure-bf16 trainer sums `.grad`.
                let g = g.detach();
                *slot = Some(match slot.take() {
                    Some(s) => (s + g)?,
                    None => g,
                });
            }
        }
        Ok(())
    }

    /// Multiplies the gradients of the parameters `pick` chooses by `factor` (the authors
    /// scale VTMod's gate gradient by 0.1 in VT-GRPO).
    pub fn scale(
        &mut self,
        params: &[Param],
        pick: impl Fn(&Param) -> bool,
        factor: f64,
    ) -> Result<()> {
        for (g, p) in self.grads.iter_mut().zip(params) {
            if let Some(g) = g.as_mut().filter(|_| pick(p)) {
                *g = (&*g * factor)?;
            }
        }
        Ok(())
    }

    /// The global L2 norm.
    pub fn norm(&self) -> Result<f64> {
        let mut total = 0f64;
        for g in self.grads.iter().flatten() {
            // Summed in f32 at least: a bf16 sum keeps 8 bits.
            total += g
                .to_dtype(DType::F32)?
                .sqr()?
                .sum_all()?
                .to_dtype(DType::F64)?
                .to_scalar::<f64>()?;
        }
        Ok(total.sqrt())
    }

    /// Scales the gradients so that their global norm is at most `max` (PyTorch's
    /// `clip_grad_norm_`); returns the norm before clipping.
    pub fn clip(&mut self, max: f64) -> Result<f64> {
        let norm = self.norm()?;
        let coef = max / (norm + 1e-6);
        if max > 0.0 && coef < 1.0 {
            for g in self.grads.iter_mut().flatten() {
                *g = (&*g * coef)?;
            }
        }
        Ok(norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_schedule_warms_up_then_falls_to_zero() {
        let total = 20;
        let w = warmup_steps(total, 0.1);
        assert_eq!(w, 2);
        assert_eq!(cosine_factor(0, total, w), 0.0);
        assert_eq!(cosine_factor(1, total, w), 0.5);
        assert_eq!(cosine_factor(2, total, w), 1.0);
        assert!((cosine_factor(11, total, w) - 0.5).abs() < 1e-12);
        assert!(cosine_factor(20, total, w).abs() < 1e-12);
        assert_eq!(warmup_steps(465, 0.1), 47);
    }

    #[test]
    fn decay_exemptions_follow_the_authors() {
        for n in [
            "model.visual.blocks.0.norm1.weight",
            "x.bias",
            "model.language_model.layers.0.input_layernorm.weight",
            "7.norm_vp.weight",
        ] {
            assert!(no_decay(n), "{n}");
        }
        for n in [
            "7.gate",
            "features.1.weight",
            "lm_head.weight",
            "7.vp_proj.weight",
        ] {
            assert!(!no_decay(n), "{n}");
        }
    }

    /// Two AdamW steps on hand-checked numbers (PyTorch's `torch.optim.AdamW` gives the same:
    /// p = 1.0, g = 0.5 then -0.25, lr 0.1, decay 0.01).
    #[test]
    fn adamw_matches_pytorch_on_a_scalar() {
        let var = Var::new(&[1.0f32], &Device::Cpu).unwrap();
        let mut opt = AdamW::new(
            vec![("w".into(), var.clone(), 0)],
            vec![Group {
                lr: 0.1,
                weight_decay: 0.01,
            }],
        )
        .unwrap();
        let g = |x: f32| vec![Some(Tensor::new(&[x], &Device::Cpu).unwrap())];
        opt.step(&g(0.5), 1.0).unwrap();
        let p1 = var.as_tensor().to_vec1::<f32>().unwrap()[0];
        // (1 - 0.1·0.01)·1 - 0.1 · 1 (the first step's normalised moment is the gradient's sign).
        assert!((p1 - 0.899).abs() < 1e-6, "{p1}");
        opt.step(&g(-0.25), 1.0).unwrap();
        let p2 = var.as_tensor().to_vec1::<f32>().unwrap()[0] as f64;
        let m = (0.9 * 0.05 + 0.1 * -0.25) / (1.0 - 0.81);
        let v: f64 = (0.999 * 0.001 * 0.25 + 0.001 * 0.0625) / (1.0 - 0.998001);
        let want = 0.899 * (1.0 - 0.001) - 0.1 * m / (v.sqrt() + 1e-8);
        assert!((p2 - want).abs() < 1e-6, "{p2} {want}");
    }

    /// In bf16 an update of 1e-3 to a weight of 1 is lost (bf16 steps by 2^-7 there); with f32
    /// master weights it accumulates, and the weight is the master's rounding.
    #[test]
    fn mixed_precision_keeps_the_updates_bf16_loses() {
        let run = |mixed: bool| {
            let var = Var::from_tensor(
                &Tensor::new(&[1.0f32], &Device::Cpu)
                    .unwrap()
                    .to_dtype(DType::BF16)
                    .unwrap(),
            )
            .unwrap();
            let params = vec![("w".to_string(), var.clone(), 0)];
            let groups = vec![Group {
                lr: 1e-3,
                weight_decay: 0.0,
            }];
            let mut opt = if mixed {
                AdamW::mixed(params, groups)
            } else {
                AdamW::new(params, groups)
            }
            .unwrap();
            let g = vec![Some(
                Tensor::new(&[1.0f32], &Device::Cpu)
                    .unwrap()
                    .to_dtype(DType::BF16)
                    .unwrap(),
            )];
            for _ in 0..10 {
                opt.step(&g, 1.0).unwrap();
            }
            let w = var
                .as_tensor()
                .to_dtype(DType::F32)
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0];
            (w, opt.state().len())
        };
        assert_eq!(run(false), (1.0, 2));
        let (w, state) = run(true);
        // 1 − 10 · 1e-3 = 0.99, to bf16's nearest (0.98828125 or 0.9921875).
        assert!((w - 0.99).abs() < 0.004 && w < 1.0, "{w}");
        assert_eq!(state, 3);
    }

    #[test]
    fn clipping_scales_to_the_limit() {
        let mut acc = Accumulated {
            grads: vec![
                Some(Tensor::new(&[3.0f32, 4.0], &Device::Cpu).unwrap()),
                None,
            ],
        };
        let before = acc.clip(1.0).unwrap();
        assert!((before - 5.0).abs() < 1e-9);
        assert!((acc.norm().unwrap() - 1.0).abs() < 1e-5);
        let before = acc.clip(10.0).unwrap();
        assert!((before - 1.0).abs() < 1e-5);
    }

    /// VT-GRPO's gate scale: only the chosen parameters' gradients are multiplied.
    #[test]
    fn a_gradient_scale_touches_only_the_chosen_parameters() {
        let var = |name: &str| {
            (
                name.to_string(),
                Var::new(&[1.0f32], &Device::Cpu).unwrap(),
                0,
            )
        };
        let opt = AdamW::new(
            vec![var("7.gate"), var("lm_head.weight")],
            vec![Group {
                lr: 0.1,
                weight_decay: 0.0,
            }],
        )
        .unwrap();
        let mut acc = Accumulated {
            grads: vec![
                Some(Tensor::new(&[2.0f32, -1.0], &Device::Cpu).unwrap()),
                Some(Tensor::new(&[3.0f32], &Device::Cpu).unwrap()),
            ],
        };
        acc.scale(&opt.params, |p| p.name.ends_with("gate"), 0.1)
            .unwrap();
        let got: Vec<Vec<f32>> = acc
            .grads
            .iter()
            .map(|g| g.as_ref().unwrap().to_vec1().unwrap())
            .collect();
        assert!((got[0][0] - 0.2).abs() < 1e-7 && (got[0][1] + 0.1).abs() < 1e-7);
        assert_eq!(got[1], [3.0]);
    }
}
