//! A checkpoint folder of `vti train`, as both trainers write and read it: what it holds and how
//! that is probed, its `trainer_state.json`, writing one (the model, the optimiser's moments for
//! resuming, the state and a curve of the run), reading the moments back, and the run's step
//! log `OUT/log.jsonl`.
//!
//! The weights themselves are written by [`super::save`] in the layout vti, transformers and
//! the authors' scripts read; this module knows what a training run adds to them.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::TrainError;
use super::model::TrainModel;
use super::optim::AdamW;
use crate::vlm::vtmod::VtMod;

/// Where a run stands, in every checkpoint it writes.
pub const TRAINER_STATE: &str = "trainer_state.json";
/// The optimiser's moments, in checkpoints a run can go on from.
pub const MOMENTS: &str = "training_state/optimizer.safetensors";
/// LoRA adapters and PEFT's configuration, in checkpoints of a LoRA run.
pub const ADAPTER_CONFIG: &str = "adapter/adapter_config.json";
/// The run's log, a JSON line per optimiser step, in its output folder.
pub const STEP_LOG: &str = "log.jsonl";

fn io(path: &Path, message: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.into(),
        message: message.to_string(),
    }
}

/// What a checkpoint folder holds, as far as a trainer must know before loading it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Probe {
    /// VTMod's two files ([`VtMod::in_folder`]).
    pub vtmod: bool,
    /// LoRA adapters beside the merged weights: a LoRA run's checkpoint.
    pub lora: bool,
    /// The optimiser's moments: a checkpoint a run can go on from.
    pub moments: bool,
    /// `trainer_state.json`: a checkpoint `vti train` wrote.
    pub state: bool,
}

impl Probe {
    /// Probes the checkpoint folder `dir`, which must at least have a `config.json`.
    pub fn of(dir: &Path) -> Result<Probe, TrainError> {
        if !dir.join("config.json").is_file() {
            return Err(io(
                dir,
                "is not a checkpoint folder (it has no config.json)",
            ));
        }
        Ok(Probe {
            vtmod: VtMod::in_folder(dir)?,
            lora: dir.join(ADAPTER_CONFIG).is_file(),
            moments: dir.join(MOMENTS).is_file(),
            state: dir.join(TRAINER_STATE).is_file(),
        })
    }
}

/// The `trainer_state.json` of checkpoint `dir`, which `trainer` (`vti train sft`, …) wrote.
pub fn read_state<T: DeserializeOwned>(dir: &Path, trainer: &str) -> Result<T, TrainError> {
    let path = dir.join(TRAINER_STATE);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| io(&path, format!("not a checkpoint of {trainer}: {e}")))?;
    serde_json::from_str(&text)
        .map_err(|e| io(&path, format!("not a checkpoint of {trainer}: {e}")))
}

/// A run's curve of one number per step, drawn beside its checkpoints (`loss.png`, …).
pub struct Curve {
    /// The picture's file name in the checkpoint.
    pub file: &'static str,
    /// What is plotted.
    pub label: &'static str,
    /// (step, value) for every step so far.
    pub points: Vec<(usize, f64)>,
}

/// Writes `model` to the checkpoint folder `dest` with `state` as `trainer_state.json`, the
/// optimiser's moments when given (a checkpoint to resume from) and the run's `curve`.
pub fn write(
    model: &TrainModel,
    dest: &Path,
    opt: Option<&AdamW>,
    state: &impl Serialize,
    curve: &Curve,
) -> Result<(), TrainError> {
    let json = serde_json::to_string_pretty(state)
        .map(|j| j + "\n")
        .map_err(|e| io(&dest.join(TRAINER_STATE), e))?;
    let moments = opt.map(AdamW::state).unwrap_or_default();
    model.save(dest, moments, vec![(TRAINER_STATE.into(), json)])?;
    let picture = dest.join(curve.file);
    super::curve::write(&picture, &curve.points, curve.label).map_err(|e| io(&picture, e))
}

/// Restores into `opt` (built for the same model) the optimiser's moments saved in checkpoint
/// `dir`, `step` updates in.
pub fn load_moments(dir: &Path, opt: &mut AdamW, step: usize) -> Result<(), TrainError> {
    let path = dir.join(MOMENTS);
    if !path.is_file() {
        return Err(io(
            dir,
            "has no optimiser state (a best/ checkpoint?): resume from current/ or a checkpoint-STEP/",
        ));
    }
    let device = opt.params[0].var.device().clone();
    let tensors = candle_core::safetensors::load(&path, &device)
        .map_err(|e| io(&path, crate::vlm::plain(&e)))?;
    opt.restore(&tensors, step).map_err(|m| io(&path, m))
}

/// `OUT/log.jsonl`: the steps of a resumed run first, then a line per step as it ends.
pub struct StepLogFile {
    file: std::fs::File,
    path: PathBuf,
}

impl StepLogFile {
    /// Creates the log of a run writing to `out`, starting with the `earlier` steps.
    pub fn create<T: Serialize>(out: &Path, earlier: &[T]) -> Result<StepLogFile, TrainError> {
        std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
        let path = out.join(STEP_LOG);
        let file = std::fs::File::create(&path).map_err(|e| io(&path, e))?;
        let mut log = StepLogFile { file, path };
        for step in earlier {
            log.append(step)?;
        }
        Ok(log)
    }

    /// Adds `step`'s line, flushed at once (a run killed later keeps it).
    pub fn append(&mut self, step: &impl Serialize) -> Result<(), TrainError> {
        let line = serde_json::to_string(step).map_err(|e| io(&self.path, e))?;
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .map_err(|e| io(&self.path, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_probed_for_what_it_holds() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let e = Probe::of(d).unwrap_err().to_string();
        assert!(e.contains("no config.json"), "{e}");
        std::fs::write(d.join("config.json"), "{}").unwrap();
        let bare = Probe::of(d).unwrap();
        assert_eq!(
            bare,
            Probe {
                vtmod: false,
                lora: false,
                moments: false,
                state: false
            }
        );
        std::fs::write(d.join("vp_encoder.pt"), "").unwrap();
        let e = Probe::of(d).unwrap_err().to_string();
        assert!(
            e.contains("has vp_encoder.pt but not vp_adapters.pt"),
            "{e}"
        );
        std::fs::write(d.join("vp_adapters.pt"), "").unwrap();
        std::fs::create_dir_all(d.join("adapter")).unwrap();
        std::fs::write(d.join(ADAPTER_CONFIG), "{}").unwrap();
        let p = Probe::of(d).unwrap();
        assert!(p.vtmod && p.lora && !p.moments && !p.state, "{p:?}");
    }

    #[test]
    fn the_state_names_the_trainer_when_it_is_not_one_of_its_own() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_state::<serde_json::Value>(dir.path(), "vti train grpo").unwrap_err();
        assert!(
            e.to_string().contains("not a checkpoint of vti train grpo"),
            "{e}"
        );
        std::fs::write(dir.path().join(TRAINER_STATE), "{\"step\": 3}").unwrap();
        let v: serde_json::Value = read_state(dir.path(), "vti train sft").unwrap();
        assert_eq!(v["step"], 3);
    }

    #[test]
    fn the_step_log_starts_with_the_earlier_steps() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = StepLogFile::create(dir.path(), &[1, 2]).unwrap();
        log.append(&3).unwrap();
        let text = std::fs::read_to_string(dir.path().join(STEP_LOG)).unwrap();
        assert_eq!(text, "1\n2\n3\n");
    }
}
