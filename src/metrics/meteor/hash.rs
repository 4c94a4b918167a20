//! The n-gram hash shared by the paraphrase table ([`super::resources`], which stores phrases
//! under it) and the aligner ([`super::align`], which looks for paraphrases in a line with it).
//! It lives apart so that both depend on it and neither on the other for it.

/// The hash of the empty word-id sequence; [`ngram_step`] extends it a word at a time.
pub const NGRAM_SEED: u64 = 0x9E37_79B9_7F4A_7C15;

/// Extends an n-gram hash by one word id.
pub fn ngram_step(h: u64, id: u32) -> u64 {
    (h.rotate_left(5) ^ id as u64).wrapping_mul(0x517C_C1B7_2722_0A95)
}
