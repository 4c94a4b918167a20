//! Dataset import: public navigation datasets to pipe records.

pub mod vlnce;
