//! The two readings of the method, one vocabulary for every stage.
//!
//! The paper and the authors' code disagree on several constants and choices (see
//! `reference/VTINSTRUCTOR_REFERENCE.md`). Each stage implements both with explicit parameters,
//! and `paper` and `reference` mean the same thing everywhere:
//!
//! | stage | `paper` | `reference` (what the released checkpoint expects) |
//! |---|---|---|
//! | EDTC ([`crate::edtc`]) | split walks above 4 m, combos of 6, DPC to 32 frames | split above 6 m, combos of 5, keep the first 32 frames |
//! | prompts ([`crate::vtp`]) | Chaikin corner cutting, two Gaussian passes, occlusion test again | 2 px densification, rounded corners |
//! | VTMod ([`crate::vlm::vtmod`]) | each vision token gets its own patch's mask feature | the j-th raster feature on the j-th token |
//!
//! `reference` is the default everywhere: it is what VTInstructor-8b was trained with.

/// Which reading of the method a stage follows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// As the paper describes the method.
    Paper,
    /// As the authors' code does it, which the released checkpoint expects.
    #[default]
    #[value(alias = "authors")]
    Reference,
}

impl Preset {
    /// The preset's name as written on the command line and in records.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Reference => "reference",
        }
    }
}
