//! VT-GRPO, the paper's stage 2, as the authors' `train/grpo.py` runs it: for every prompt, a
//! group of sampled instructions (the rollouts), their rewards against the trajectory's
//! references, and the objective of [`super::objective`] on the policy, against a frozen
//! reference model.
//!
//! - [`update`]: one group's update, completion by completion, against the reference model;
//! - [`prompts`]: the prompts of the data, their trajectories' references, and the rollouts;
//! - [`state`]: the recipe, its optimiser, the logged step and the run's state;
//! - [`run`]: the run: optimiser steps, the held-out set, KL early stop, `current` and `best`.

pub mod prompts;
pub mod run;
pub mod state;
pub mod update;

pub use prompts::{Prompt, rollout, temperature_for, trajectory_references};
pub use run::{HeldOut, Run, evaluate_reward};
pub use state::{GrpoOptions, GrpoState, GrpoStepLog, Stat, grpo_freeze, optimiser};
pub use update::{Group, GroupLoss, Reference, answered, backward};

/// The mean of `v` (0 when empty).
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}
