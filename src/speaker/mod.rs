//! Speakers: whatever turns a compressed trajectory into an instruction.
//!
//! Every speaker implements [`Speaker`]: the built-in one ([`builtin`]), which writes from the
//! events alone and needs no model weights, the instruction model ([`vlm`]), which reads the
//! keyframes `vti render` prepared, and any model behind an OpenAI-compatible API ([`api`]),
//! shown the same keyframes. The [`Describe`] stage applies any of them to records.

pub mod api;
pub mod builtin;
pub mod vlm;
pub mod words;

pub use crate::style::Style;
pub use builtin::BuiltinSpeaker;

use crate::edtc;
use crate::error::{Error, Result};
use crate::record::{Record, SpeakerInfo};
use crate::stage::{Context, Stage};
use serde_json::{Map, Value};

/// What a speaker said for one record.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Said {
    /// The instruction.
    pub text: String,
    /// Facts about this answer alone (an API's token usage), added to [`Speaker::info`]'s in
    /// the record's `speaker` field.
    pub details: Map<String, Value>,
}

impl From<String> for Said {
    fn from(text: String) -> Said {
        Said {
            text,
            details: Map::new(),
        }
    }
}

/// Something that writes an instruction for a trajectory.
pub trait Speaker {
    /// The instruction for `record` in `style`. The record has been through EDTC (it has
    /// `events` and `keyframes`); artefacts it names are resolved against the work directory.
    fn describe(&mut self, record: &Record, style: Style, cx: &Context) -> Result<Said>;

    /// Instructions for several records at once, one result each, in order (the instruction
    /// model decodes them together). By default, one after another.
    fn describe_batch(
        &mut self,
        records: &[&Record],
        styles: &[Style],
        cx: &Context,
    ) -> Vec<Result<Said>> {
        records
            .iter()
            .zip(styles)
            .map(|(r, &s)| self.describe(r, s, cx))
            .collect()
    }

    /// Who wrote it, for the record's `speaker` field.
    fn info(&self, style: Style) -> SpeakerInfo;
}

/// The stage that fills `instruction` and `speaker` of each record.
pub struct Describe {
    /// Who writes.
    pub speaker: Box<dyn Speaker>,
    /// The style; `None` picks it per record ([`Style::for_record`]).
    pub style: Option<Style>,
    /// Records without events are compressed with this first, whatever the speaker; `None`
    /// refuses them.
    pub compress: Option<edtc::Compress>,
}

impl Stage for Describe {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        self.compressed(record, cx)?;
        let style = self.style.unwrap_or_else(|| Style::for_record(record));
        let said = self.speaker.describe(record, style, cx)?;
        self.fill(record, style, said);
        Ok(())
    }

    fn apply_batch(&mut self, records: &mut [&mut Record], cx: &Context) -> Vec<Result<()>> {
        let mut results: Vec<Result<()>> =
            records.iter_mut().map(|r| self.compressed(r, cx)).collect();
        let ready: Vec<usize> = (0..records.len()).filter(|&i| results[i].is_ok()).collect();
        let styles: Vec<Style> = ready
            .iter()
            .map(|&i| self.style.unwrap_or_else(|| Style::for_record(records[i])))
            .collect();
        let texts = {
            let shown: Vec<&Record> = ready.iter().map(|&i| &*records[i]).collect();
            self.speaker.describe_batch(&shown, &styles, cx)
        };
        for ((&i, style), text) in ready.iter().zip(styles).zip(texts) {
            results[i] = text.map(|said| self.fill(records[i], style, said));
        }
        results
    }
}

impl Describe {
    /// Writes what was said into `record`.
    fn fill(&self, record: &mut Record, style: Style, said: Said) {
        let mut info = self.speaker.info(style);
        info.extra.extend(said.details);
        record.instruction = Some(said.text);
        record.speaker = Some(info);
    }

    /// Gives `record` events and keyframes with EDTC when it has none (or refuses it).
    fn compressed(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        if record.events.is_none() {
            match &mut self.compress {
                Some(c) => c.apply(record, cx)?,
                None => {
                    return Err(Error::Unusable {
                        id: record.id.clone(),
                        message: "has no events; run vti keyframes first".into(),
                    });
                }
            }
        }
        Ok(())
    }
}
