//! Instruction metrics, computed exactly as the coco-caption toolkit (`pycocoevalcap` 1.2) does.
//!
//! Texts are whitespace-normalised and tokenised with [`ptb`] (the toolkit's PTB tokenizer,
//! punctuation dropped), then scored. BLEU, ROUGE-L and CIDEr-D reproduce the toolkit's
//! floating-point operations in the same order, so their values are equal, not merely close;
//! [`meteor`] is a port of the METEOR 1.5 jar; [`spice`] drives the SPICE jar when it is set up.
//! [`corpus::evaluate`] puts them together. [`faithfulness`] is vti's own: whether the turns an
//! instruction names are the trajectory's.
//!
//! The library looks for nothing: METEOR's data folder, the cache folder for its compact tables,
//! the SPICE jar and Java are paths the caller gives (the command line finds them, see
//! `cli::locate`). What goes wrong is a [`MetricsError`].

pub mod bleu;
pub mod cider;
pub mod heading;
pub mod corpus;
pub mod error;
pub mod faithfulness;
pub mod meteor;
pub mod ngrams;
pub mod numpy;
pub mod ptb;
pub mod rouge;
pub mod spice;
pub mod trajectory;

pub use error::{MetricsError, TableError};
