//! The instruction style a record calls for: R2R's concise instructions or RxR's step-by-step
//! narrations. Speakers write in it, the model's prompt text and VT-GRPO's sampling temperature
//! follow it.

use crate::record::{Record, SourceKind};

/// Instruction style.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Style {
    /// R2R: concise, 15–45 words.
    R2r,
    /// RxR: step by step, 50–120 words.
    Rxr,
}

impl Style {
    /// The style's name in records.
    pub fn name(self) -> &'static str {
        match self {
            Style::R2r => "r2r",
            Style::Rxr => "rxr",
        }
    }

    /// The style a record's dataset calls for: rxr for RxR-CE, r2r for everything else.
    pub fn for_record(record: &Record) -> Style {
        match record.source.as_ref().map(|s| &s.kind) {
            Some(SourceKind::RxrCe) => Style::Rxr,
            _ => Style::R2r,
        }
    }
}
