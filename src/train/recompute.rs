//! Block-wise activation recompute (gradient checkpointing). The forward pass keeps only the
//! input of every block, detached; the backward pass then runs the blocks again from the last to
//! the first, each on its kept input made a variable, and pulls the gradient of the block's
//! output back through that block alone. So only one block's activations are alive at a time,
//! at the cost of a second forward pass.
//!
//! Pulling a gradient `g` back through `y = f(x)` is `backward()` of the scalar `Σ y ⊙ g`, whose
//! gradient with respect to `x` and to `f`'s weights is exactly the chain rule's. The DeepStack
//! taps cross from the vision tower to the decoder: each decoder layer that adds one also takes
//! it as a variable, and the tap's gradient joins the pull of the vision block it came from.
//! VTMod's features are one variable shared by its modulators; their gradient is summed and
//! pulled through the encoder last.

use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};

use super::TrainError;
use super::data::Sample;
use super::model::TrainModel;
use super::optim::{Accumulated, Param};
use crate::vlm::chunked::{Mode, SCORE_BUDGET};
use crate::vlm::vision::Grid;
use crate::vlm::vtmod::VtMod;

/// The gradients of `Σ y ⊙ g`.
fn pull(y: &Tensor, g: &Tensor) -> Result<GradStore, TrainError> {
    Ok((y * g.to_dtype(y.dtype())?)?.sum_all()?.backward()?)
}

/// The gradient that reached `x`.
fn grad_of(grads: &GradStore, x: &Var) -> Result<Tensor, TrainError> {
    grads
        .get(x.as_tensor())
        .map(Tensor::detach)
        .ok_or_else(|| TrainError::Data("recompute: a block's input got no gradient".into()))
}

fn add(sum: Option<Tensor>, g: &Tensor) -> Result<Option<Tensor>, TrainError> {
    Ok(Some(match sum {
        Some(s) => (s + g)?,
        None => g.detach(),
    }))
}

/// What the vision tower's forward pass keeps.
struct Kept {
    pixels: Tensor,
    grids: Vec<Grid>,
    ctx: crate::vlm::vision::Context,
    /// The input of every block, then the last block's output.
    inputs: Vec<Tensor>,
    /// The DeepStack taps in the order the decoder adds them, with the block they follow.
    taps: Vec<(usize, Tensor)>,
    merged: Tensor,
}

/// The loss of `sample` divided by `divisor`, with the gradients of `params` added to `acc`
/// (none when the loss is not finite): the loss and gradients of the whole graph's backward
/// pass, in the memory of one block.
pub fn backward(
    model: &mut TrainModel,
    sample: &Sample,
    divisor: f64,
    params: &[Param],
    acc: &mut Accumulated,
) -> Result<f64, TrainError> {
    let ckpt = &mut model.checkpoint;
    let m = &mut ckpt.model;
    m.set_mode(Mode::Train {
        budget: SCORE_BUDGET,
    });
    let vt = ckpt.vtmod.as_ref().filter(|_| !sample.masks.is_empty());
    let device = m.device();
    let merge = m.config().vision_config.spatial_merge_size;
    let grids: Vec<Grid> = sample.images.iter().map(|i| i.grid).collect();
    let (positions, _) = m.positions(&sample.ids, &grids)?;

    // Forward, keeping each block's input.
    // VTMod's encoder runs on full-size masks: one at a time, so that only one mask's
    // activations are alive, in this pass and in the backward one.
    let one_by_one = |vt: &VtMod, i: usize| -> Result<Tensor, TrainError> {
        Ok(vt.features(&sample.masks[i..=i], &grids[i..=i], merge)?)
    };
    let features = match vt {
        Some(vt) => {
            let parts = (0..sample.masks.len())
                .map(|i| one_by_one(vt, i).map(|f| f.detach()))
                .collect::<Result<Vec<_>, _>>()?;
            Some(Tensor::cat(&parts, 0)?)
        }
        None => None,
    };
    let modulated = |i: usize, y: Tensor, f: Option<&Tensor>| -> candle_core::Result<Tensor> {
        match (vt, f) {
            (Some(vt), Some(f)) => vt.modulate(i, y, f),
            _ => Ok(y),
        }
    };
    let kept = if sample.images.is_empty() {
        None
    } else {
        let pixels: Vec<&Tensor> = sample.images.iter().map(|i| &i.pixel_values).collect();
        let pixels = Tensor::cat(&pixels, 0)?;
        let (embedded, ctx) = m.vision.embed(&pixels, &grids)?;
        let mut inputs = vec![embedded.detach()];
        let mut taps = Vec::new();
        for i in 0..m.vision.depth() {
            let y = m.vision.block(i, &inputs[i], &ctx)?;
            let y = modulated(i, y, features.as_ref())?;
            if let Some((_, t)) = m.vision.tap(i, &y)? {
                taps.push((i, t.detach()));
            }
            inputs.push(y.detach());
        }
        let merged = m.vision.merge(&inputs[inputs.len() - 1])?.detach();
        Some(Kept {
            pixels,
            grids: grids.clone(),
            ctx,
            inputs,
            taps,
            merged,
        })
    };
    let (embeds, image_at) = m.embed(&sample.ids, kept.as_ref().map(|k| &k.merged))?;
    let tctx = m.text.context(&positions, &device)?;
    let depth = m.text.depth();
    let mut hidden = vec![embeds.detach()];
    for j in 0..depth {
        let tap = kept
            .as_ref()
            .and_then(|k| k.taps.get(j))
            .map(|(_, t)| (&image_at, t));
        let h = m.text.layer(j, &hidden[j], &tctx, tap)?;
        hidden.push(h.detach());
    }

    // The head.
    let last = Var::from_tensor(&hidden[depth])?;
    let loss =
        (super::data::answer_loss(&m.text, &m.text.norm(last.as_tensor())?, sample)? / divisor)?;
    let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
    if !value.is_finite() {
        return Ok(value);
    }
    let grads = loss.backward()?;
    acc.add(params, &grads)?;
    let mut g = grad_of(&grads, &last)?;
    drop((grads, loss));

    // The decoder's layers, last first.
    let mut tap_grads: Vec<Option<Tensor>> = vec![None; kept.as_ref().map_or(0, |k| k.taps.len())];
    for j in (0..depth).rev() {
        let x = Var::from_tensor(&hidden[j])?;
        let tap = match kept.as_ref().and_then(|k| k.taps.get(j)) {
            Some((_, t)) => Some(Var::from_tensor(t)?),
            None => None,
        };
        let y = m.text.layer(
            j,
            x.as_tensor(),
            &tctx,
            tap.as_ref().map(|t| (&image_at, t.as_tensor())),
        )?;
        let grads = pull(&y, &g)?;
        acc.add(params, &grads)?;
        if let Some(t) = &tap {
            tap_grads[j] = grads.get(t.as_tensor()).map(Tensor::detach);
        }
        g = grad_of(&grads, &x)?;
        hidden.truncate(j);
    }

    // The embeddings, and the image tokens put in their place.
    let merged = kept
        .as_ref()
        .map(|k| Var::from_tensor(&k.merged))
        .transpose()?;
    let (embeds, _) = m.embed(&sample.ids, merged.as_ref().map(Var::as_tensor))?;
    let grads = pull(&embeds, &g)?;
    acc.add(params, &grads)?;
    let (Some(kept), Some(merged)) = (kept, merged) else {
        return Ok(value);
    };
    let mut g = grad_of(&grads, &merged)?;
    drop(grads);

    // The merger, then the tower's blocks, last first.
    let top = Var::from_tensor(&kept.inputs[kept.inputs.len() - 1])?;
    let grads = pull(&m.vision.merge(top.as_tensor())?, &g)?;
    acc.add(params, &grads)?;
    g = grad_of(&grads, &top)?;
    let mut feature_grad: Option<Tensor> = None;
    for i in (0..m.vision.depth()).rev() {
        let x = Var::from_tensor(&kept.inputs[i])?;
        let f = match (vt, &features) {
            (Some(vt), Some(f)) if vt.modulates(i) => Some(Var::from_tensor(f)?),
            _ => None,
        };
        let y = m.vision.block(i, x.as_tensor(), &kept.ctx)?;
        let y = modulated(i, y, f.as_ref().map(Var::as_tensor))?;
        let mut s = (&y * g.to_dtype(y.dtype())?)?.sum_all()?;
        if let Some(n) = kept.taps.iter().position(|(b, _)| *b == i)
            && let Some(gt) = &tap_grads[n]
            && let Some((_, t)) = m.vision.tap(i, &y)?
        {
            s = (s + (&t * gt.to_dtype(t.dtype())?)?.sum_all()?)?;
        }
        let grads = s.backward()?;
        acc.add(params, &grads)?;
        if let Some(f) = &f
            && let Some(gf) = grads.get(f.as_tensor())
        {
            feature_grad = add(feature_grad, gf)?;
        }
        g = grad_of(&grads, &x)?;
    }

    // The patch embedding, and VTMod's encoder.
    let (embedded, _) = m.vision.embed(&kept.pixels, &kept.grids)?;
    acc.add(params, &pull(&embedded, &g)?)?;
    if let (Some(vt), Some(gf)) = (vt, feature_grad) {
        let mut start = 0;
        for i in 0..sample.masks.len() {
            let f = one_by_one(vt, i)?;
            let n = f.dim(0)?;
            acc.add(params, &pull(&f, &gf.narrow(0, start, n)?)?)?;
            start += n;
        }
    }
    Ok(value)
}
