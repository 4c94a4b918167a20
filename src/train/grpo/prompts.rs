//! The prompts of VT-GRPO's data: each record's inputs, the references of its trajectory (every
//! record on it, as the authors gather them), its route and temperature; and the rollouts, a
//! group of sampled instructions per prompt.

use std::collections::HashMap;
use std::path::Path;

use crate::model_inputs::{Layout, Prepared, prepare};
use crate::record::Record;
use crate::route::Move;
use crate::style::Style;
use crate::train::TrainError;
use crate::train::model::TrainModel;
use crate::vlm::chunked::Mode;
use crate::vlm::generate::{Sampling, rollouts};

/// One prompt of the data: a record's inputs, its trajectory's references and route, and the
/// temperature its rollouts are sampled at.
pub struct Prompt {
    /// The record's id.
    pub id: String,
    /// What the model is shown.
    pub inputs: Prepared,
    /// The references the completions are scored against.
    pub references: Vec<String>,
    /// The record's route (for the faithfulness term).
    pub route: Vec<Move>,
    /// The rollouts' sampling temperature.
    pub temperature: f64,
}

/// The authors' sampling temperature for a style: 0.5 for R2R-style instructions, 1.0 for the
/// longer RxR-style ones.
pub fn temperature_for(style: Style) -> f64 {
    match style {
        Style::R2r => 0.5,
        Style::Rxr => 1.0,
    }
}

/// The trajectory a record follows: its dataset and trajectory id, or the record alone.
fn trajectory(record: &Record) -> String {
    match &record.source {
        Some(s) if s.trajectory_id.is_some() => format!(
            "{:?}/{}",
            s.kind,
            s.trajectory_id
                .as_ref()
                .map(|t| t.to_string())
                .unwrap_or_default()
        ),
        _ => format!("record/{}", record.id),
    }
}

/// Lists of texts.
pub type Texts = Vec<Vec<String>>;

/// The references of each record, and the corpus for CIDEr-D's document frequencies (one list
/// per trajectory). A record's own texts are its `references`, else its `instruction`; the
/// references of a record are the texts of every record on its trajectory (same dataset and
/// trajectory id; a record without one is a trajectory alone), in order, without repeats, as the
/// authors gather every episode's instruction of a trajectory.
pub fn trajectory_references(records: &[Record]) -> Result<(Texts, Texts), TrainError> {
    let mut order: Vec<String> = Vec::new();
    let mut texts: HashMap<String, Vec<String>> = HashMap::new();
    for r in records {
        let own: Vec<String> = match (r.references.is_empty(), &r.instruction) {
            (false, _) => r.references.clone(),
            (true, Some(i)) if !i.trim().is_empty() => vec![i.clone()],
            _ => {
                return Err(TrainError::Data(format!(
                    "{}: has no references or instruction to score rollouts against",
                    r.id
                )));
            }
        };
        let key = trajectory(r);
        let list = texts.entry(key.clone()).or_insert_with(|| {
            order.push(key);
            Vec::new()
        });
        for t in own {
            if !list.contains(&t) {
                list.push(t);
            }
        }
    }
    let per_record = records
        .iter()
        .map(|r| texts[&trajectory(r)].clone())
        .collect();
    let corpus = order.iter().map(|k| texts[k].clone()).collect();
    Ok((per_record, corpus))
}

/// The prompts of `records` (with keyframes from `vti render`) for `model`, under the prompt
/// text of each record's style, with `references` (one list per record), sampled at
/// `temperature` or at their style's.
pub fn prompts(
    model: &TrainModel,
    records: &[Record],
    references: Vec<Vec<String>>,
    layout: Layout,
    prompt: &dyn Fn(Style) -> String,
    work: &Path,
    temperature: Option<f64>,
) -> Result<Vec<Prompt>, TrainError> {
    records
        .iter()
        .zip(references)
        .map(|(r, references)| {
            let style = Style::for_record(r);
            let inputs = prepare(&model.checkpoint, r, &prompt(style), layout, work)
                .map_err(|e| TrainError::Data(e.to_string()))?;
            Ok(Prompt {
                id: r.id.clone(),
                inputs,
                references,
                route: r.route().unwrap_or_default(),
                temperature: temperature.unwrap_or(temperature_for(style)),
            })
        })
        .collect()
}

/// `group` sampled instructions for `inputs` (the prompt read once, the group decoded together),
/// with the number of tokens each took; an empty one becomes ".", as the authors make it.
pub fn rollout(
    model: &mut TrainModel,
    inputs: &Prepared,
    sampling: &Sampling,
    group: usize,
) -> Result<Vec<(String, usize)>, TrainError> {
    let ckpt = &mut model.checkpoint;
    ckpt.model.set_mode(Mode::Generate);
    let stop = ckpt.tokenizer.stop.clone();
    let merge = ckpt.model.config().vision_config.spatial_merge_size;
    let (ids, images) = (&inputs.ids, &inputs.images);
    let out = match &ckpt.vtmod {
        Some(vt) if !inputs.masks.is_empty() => {
            let grids: Vec<_> = images.iter().map(|i| i.grid).collect();
            let f = vt.features(&inputs.masks, &grids, merge)?.detach();
            let hook = &mut vt.hook(&f);
            rollouts(&mut ckpt.model, ids, images, hook, sampling, &stop, group)
        }
        _ => rollouts(
            &mut ckpt.model,
            ids,
            images,
            &mut |_, x| Ok(x),
            sampling,
            &stop,
            group,
        ),
    };
    ckpt.model.text.clear_cache();
    out?.into_iter()
        .map(|g| {
            let text = ckpt.tokenizer.decode(&g.tokens)?;
            let text = if text.trim().is_empty() {
                ".".to_string()
            } else {
                text
            };
            Ok((text, g.tokens.len()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(id: &str, trajectory: Option<u64>, texts: &[&str]) -> Record {
        let mut r = Record::new(id);
        if let Some(t) = trajectory {
            let mut s = crate::record::Source::new(crate::record::SourceKind::R2rCe, None);
            s.trajectory_id = Some(t.into());
            r.source = Some(s);
        }
        r.references = texts.iter().map(|t| t.to_string()).collect();
        r
    }

    #[test]
    fn records_of_one_trajectory_share_its_references() {
        let mut alone = record("c", None, &[]);
        alone.instruction = Some("Stop here.".into());
        let records = [
            record("a", Some(7), &["Go left.", "Turn left."]),
            record("b", Some(7), &["Turn left.", "Walk left."]),
            alone,
            record("d", Some(8), &["Go up."]),
        ];
        let (each, corpus) = trajectory_references(&records).unwrap();
        let seven = ["Go left.", "Turn left.", "Walk left."]
            .map(String::from)
            .to_vec();
        assert_eq!(each[0], seven);
        assert_eq!(each[1], seven);
        assert_eq!(each[2], ["Stop here."]);
        // One document per trajectory, in order of first appearance.
        assert_eq!(
            corpus,
            [seven, vec!["Stop here.".into()], vec!["Go up.".into()]]
        );
        let bare = record("e", None, &[]);
        let e = trajectory_references(&[bare]).unwrap_err().to_string();
        assert!(e.contains("e: has no references or instruction"), "{e}");
    }

    #[test]
    fn rxr_style_rollouts_are_sampled_hotter() {
        assert_eq!(temperature_for(Style::R2r), 0.5);
        assert_eq!(temperature_for(Style::Rxr), 1.0);
    }
}
