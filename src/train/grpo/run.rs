//! A run of VT-GRPO: an optimiser step covers `batch` prompts; the gate's gradient is scaled by
//! 0.1 before clipping (under Adam, whose steps do not depend on the gradient's scale, this only
//! changes the gate's share of the clipped norm); KL early stopping; `current` at the end of
//! every epoch (and every `save_every` steps) with the optimiser's state for resuming, `best`
//! whenever the moving mean reward of the last prompts improves.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::DType;

use super::mean;
use super::prompts::{Prompt, rollout};
use super::state::{GrpoState, GrpoStepLog, Stat};
use super::update::{Group, Reference, answered, backward};
use crate::route::Move;
use crate::stage::Progress;
use crate::train::TrainError;
use crate::train::model::{TrainModel, is_gate};
use crate::train::objective;
use crate::train::optim::{Accumulated, AdamW, Param};
use crate::train::reward::Reward;
use crate::train::sft::{EvalScores, EvalSet, Memory, Schedule, evaluate};
use crate::vlm::generate::Sampling;

/// The held-out set with the route of each prompt (for the reward's extra terms).
pub struct HeldOut {
    /// The prompts and references.
    pub set: EvalSet,
    /// Each prompt's route.
    pub routes: Vec<Vec<Move>>,
}

/// The held-out scores of `model`, with the mean reward of its greedy instructions.
pub fn evaluate_reward(
    model: &mut TrainModel,
    held: &HeldOut,
    reward: &Reward,
) -> Result<EvalScores, TrainError> {
    let (mut scores, texts) = evaluate(model, &held.set)?;
    let rewards: Vec<f64> = texts
        .iter()
        .zip(&held.set.references)
        .zip(&held.routes)
        .map(|((t, refs), route)| reward.rewards(std::slice::from_ref(t), refs, route)[0])
        .collect();
    scores.reward = Some(mean(&rewards));
    Ok(scores)
}

/// The rollouts' seed of the prompt at `index` of the data in `epoch`.
fn rollout_seed(seed: u64, epoch: usize, index: usize) -> u64 {
    let mut rng = crate::rng::Rng::new(seed ^ ((epoch as u64) << 32 | index as u64));
    rng.next_u64()
}

/// The L2 norm of the gates among `params`, if any trains.
fn gate_norm(params: &[Param]) -> Result<Option<f64>, TrainError> {
    let mut total = None;
    for p in params.iter().filter(|p| is_gate(&p.name)) {
        let sq = p
            .var
            .as_tensor()
            .to_dtype(DType::F32)?
            .sqr()?
            .sum_all()?
            .to_dtype(DType::F64)?
            .to_scalar::<f64>()?;
        total = Some(total.unwrap_or(0.0) + sq);
    }
    Ok(total.map(f64::sqrt))
}

/// A run of VT-GRPO writing `current/`, `best/` and nothing else under `out`.
pub struct Run<'a> {
    /// The policy.
    pub policy: &'a mut TrainModel,
    /// The reference.
    pub reference: &'a mut Reference,
    /// The prompts.
    pub prompts: &'a [Prompt],
    /// The reward.
    pub reward: &'a Reward,
    /// Where checkpoints go.
    pub out: PathBuf,
    /// The held-out set, when there is one.
    pub eval: Option<&'a HeldOut>,
}

impl Run<'_> {
    /// Trains from step `state.step` (0 for a new run, with fresh optimiser `opt`), calling
    /// `on_step` after every step; returns the final state.
    pub fn train(
        self,
        mut opt: AdamW,
        mut state: GrpoState,
        progress: &dyn Progress,
        on_step: &mut dyn FnMut(&GrpoStepLog) -> Result<(), TrainError>,
    ) -> Result<GrpoState, TrainError> {
        let Run {
            policy,
            reference,
            prompts,
            reward,
            out,
            eval,
        } = self;
        let o = state.options.clone();
        let n = prompts.len();
        if n == 0 {
            return Err(TrainError::Data("there are no prompts to train on".into()));
        }
        if o.group < 2 {
            return Err(TrainError::Options(
                "a group needs at least 2 completions".into(),
            ));
        }
        let schedule = Schedule::new(n, o.batch, o.epochs, o.warmup_ratio, o.stop_after, o.seed);
        let (total, stop) = (schedule.total, schedule.stop);
        let window = o.best_window.clamp(1, n);
        let mut recent: VecDeque<f64> = state.recent.iter().copied().collect();
        let begin = state.step;
        if begin == 0 {
            state.gate_norm_before = gate_norm(&opt.params)?;
        }
        if let (Some(held), 0, Some(_)) = (eval, begin, o.eval_every) {
            progress.note("decoding the held-out set with the starting model");
            state.before = Some(evaluate_reward(policy, held, reward)?);
        }
        state.stopped = None;
        state.kl_streak = state.kl_streak.min(o.kl_patience.saturating_sub(1));
        progress.start("VT-GRPO", stop.saturating_sub(begin) as u64);
        while state.step < stop {
            let started = Instant::now();
            let (epoch, batch) = schedule.batch(state.step);
            let mut acc = Accumulated::new(opt.params.len());
            let mut all_rewards = Vec::new();
            let mut metrics: BTreeMap<String, Vec<f64>> = BTreeMap::new();
            let (mut loss, mut kl, mut clipped) = (0.0, 0.0, 0.0);
            let (mut flat, mut skipped, mut tokens, mut rollout_s) = (0, 0, 0, 0.0);
            for &i in &batch {
                let p = &prompts[i];
                let sampling = Sampling {
                    temperature: p.temperature,
                    top_p: o.top_p,
                    seed: rollout_seed(o.seed, epoch, i),
                    max_new_tokens: o.max_new_tokens,
                    min_new_tokens: 0,
                };
                let t0 = Instant::now();
                let out = rollout(policy, &p.inputs, &sampling, o.group)?;
                rollout_s += t0.elapsed().as_secs_f64();
                let texts: Vec<String> = out.iter().map(|(t, _)| t.clone()).collect();
                tokens += out.iter().map(|(_, n)| n).sum::<usize>();
                let scores = reward.scores(&texts, &p.references);
                let rewards = reward.rewards(&texts, &p.references, &p.route);
                for (s, t) in scores.iter().zip(&texts) {
                    for (name, v) in [
                        ("bleu1", s.bleu1),
                        ("bleu4", s.bleu4),
                        ("meteor", s.meteor),
                        ("rouge_l", s.rouge_l),
                        ("cider", s.cider),
                    ] {
                        metrics.entry(name.into()).or_default().push(v);
                    }
                    if o.extras.any() {
                        metrics
                            .entry("extra".into())
                            .or_default()
                            .push(reward.extra(t, &p.route));
                    }
                }
                if objective::advantages(&rewards).iter().all(|&a| a == 0.0) {
                    flat += 1;
                }
                let samples = answered(policy, &p.inputs, &texts)?;
                let group = Group {
                    samples: &samples,
                    rewards: &rewards,
                };
                let g = backward(
                    policy,
                    reference,
                    group,
                    &o.objective,
                    batch.len() as f64,
                    &opt.params,
                    &mut acc,
                )?;
                if !g.applied {
                    skipped += 1;
                }
                let share = 1.0 / batch.len() as f64;
                loss += g.loss * share;
                kl += g.kl * share;
                clipped += g.clipped * share;
                recent.push_back(mean(&rewards));
                while recent.len() > window {
                    recent.pop_front();
                }
                all_rewards.extend(rewards);
            }
            acc.scale(&opt.params, |p| is_gate(&p.name), o.gate_grad_scale)?;
            let grad_norm = acc.clip(o.max_grad_norm)?;
            let factor = schedule.factor(state.step);
            opt.step(&acc.grads, factor)?;
            state.step += 1;
            state.kl_streak = if kl.abs() > o.kl_limit {
                state.kl_streak + 1
            } else {
                0
            };
            let kl_stop = state.kl_streak >= o.kl_patience;
            let last = state.step == stop || kl_stop;
            let scores = match (eval, o.eval_every) {
                (Some(held), Some(e)) if last || (e > 0 && state.step % e == 0) => {
                    progress.note("decoding the held-out set");
                    Some(evaluate_reward(policy, held, reward)?)
                }
                _ => None,
            };
            let moving = mean(recent.make_contiguous());
            let seconds = started.elapsed().as_secs_f64();
            let log = GrpoStepLog {
                step: state.step,
                total_steps: total,
                epoch,
                prompts: batch.len(),
                reward: Stat::of(&all_rewards),
                metrics: metrics
                    .iter()
                    .map(|(k, v)| (k.clone(), Stat::of(v)))
                    .collect(),
                moving_reward: moving,
                loss,
                kl,
                clipped,
                flat,
                skipped,
                grad_norm,
                gate_norm: gate_norm(&opt.params)?,
                lr: o.lr * factor,
                completion_tokens: tokens as f64 / all_rewards.len().max(1) as f64,
                tokens_per_s: tokens as f64 / rollout_s.max(1e-9),
                rollout_s,
                seconds,
                memory: Memory::now(),
                eval: scores,
            };
            on_step(&log)?;
            progress.set((state.step - begin) as u64);
            progress.note(&format!(
                "reward {:.4} (moving {:.4}) kl {:+.4} {:.0} tok/s",
                log.reward.mean, moving, log.kl, log.tokens_per_s
            ));
            state.log.push(log);
            state.recent = recent.iter().copied().collect();
            if kl_stop {
                state.stopped = Some(format!(
                    "the mean log-ratio to the reference was beyond ±{} in each of the last {} steps",
                    o.kl_limit, o.kl_patience
                ));
            }
            if recent.len() >= window && state.best.is_none_or(|b| moving > b) {
                state.best = Some(moving);
                save(policy, None, &state, &out.join("best"))?;
            }
            let epoch_end = schedule.ends_epoch(state.step);
            let due = o.save_every.is_some_and(|e| e > 0 && state.step % e == 0);
            if epoch_end || last || due {
                save(policy, Some(&opt), &state, &out.join("current"))?;
            }
            if kl_stop {
                break;
            }
        }
        progress.finish();
        Ok(state)
    }
}

/// Writes the policy to `dest` with `trainer_state.json` and the reward curve, and the
/// optimiser's state when given (for resuming).
fn save(
    model: &TrainModel,
    opt: Option<&AdamW>,
    state: &GrpoState,
    dest: &Path,
) -> Result<(), TrainError> {
    let curve = crate::train::checkpoint::Curve {
        file: "reward.png",
        label: "reward",
        points: state.log.iter().map(|l| (l.step, l.reward.mean)).collect(),
    };
    crate::train::checkpoint::write(model, dest, opt, state, &curve)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor, Var};

    #[test]
    fn rollout_seeds_differ_by_prompt_and_epoch_and_repeat() {
        let seeds = [(0, 0), (0, 1), (1, 0), (1, 1)].map(|(e, i)| rollout_seed(42, e, i));
        for (i, a) in seeds.iter().enumerate() {
            assert!(seeds[i + 1..].iter().all(|b| b != a), "{seeds:?}");
        }
        assert_eq!(rollout_seed(42, 1, 0), seeds[2]);
    }

    #[test]
    fn the_gate_norm_is_over_the_gates_alone() {
        let param = |name: &str, value: f32| {
            let var = Var::from_tensor(&Tensor::new(&[value], &Device::Cpu).unwrap()).unwrap();
            (name.to_string(), var, 0)
        };
        let group = crate::train::optim::Group {
            lr: 1.0,
            weight_decay: 0.0,
        };
        let opt = AdamW::new(
            vec![
                param("vp_adapters.7.gate", 3.0),
                param("vp_adapters.9.gate", 4.0),
                param("vp_adapters.7.vp_proj.weight", 100.0),
            ],
            vec![group],
        )
        .unwrap();
        let params = &opt.params;
        assert_eq!(gate_norm(params).unwrap(), Some(5.0));
        assert_eq!(gate_norm(&params[2..]).unwrap(), None);
    }
}
