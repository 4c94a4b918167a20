//! Dataset formats: public navigation datasets to pipe records ([`vlnce`]), the authors'
//! rendered layout both ways ([`authors`]), and the files of candidates and references that
//! `vti eval` scores ([`predictions`]).

pub mod authors;
pub mod predictions;
pub mod vlnce;
