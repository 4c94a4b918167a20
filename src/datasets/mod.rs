//! Dataset formats: public navigation datasets to pipe records ([`vlnce`]), and the files of
//! candidates and references that `vti eval` scores ([`predictions`]).

pub mod predictions;
pub mod vlnce;
