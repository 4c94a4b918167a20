//! Speakers: whatever turns a compressed trajectory into an instruction.
//!
//! The built-in speaker ([`builtin`]), which needs no model weights, and the instruction model
//! ([`vlm`]).

pub mod builtin;
pub mod vlm;
pub mod words;

pub use builtin::{BuiltinSpeaker, Style};

use crate::edtc;
use crate::error::{Error, Result};
use crate::record::{Record, SpeakerInfo};

/// Fills `instruction` and `speaker` of a record with the built-in speaker's output. A record
/// that has not been through `vti keyframes` is compressed first with the default preset.
pub fn describe_record(
    record: &mut Record,
    speaker: &BuiltinSpeaker,
    workdir: &std::path::Path,
) -> Result<()> {
    if record.events.is_none() {
        edtc::compress_record(
            record,
            edtc::Preset::default(),
            &edtc::Preset::default().params(),
            workdir,
        )?;
    }
    let space = record.action_space.ok_or_else(|| Error::Unusable {
        id: record.id.clone(),
        message: "has events but no action_space (step sizes are needed to describe them)".into(),
    })?;
    let events = record.events.as_deref().unwrap_or_default();
    record.instruction = Some(speaker.describe(events, space));
    record.speaker = Some(SpeakerInfo {
        kind: "builtin".into(),
        version: builtin::VERSION.into(),
        style: Some(speaker.style.name().into()),
        extra: Default::default(),
    });
    Ok(())
}
