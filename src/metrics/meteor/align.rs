//! METEOR's aligner: candidate matches from four modules (exact, stem, synonym, paraphrase),
//! then a beam search for the alignment with the most weighted matches, fewest chunks and
//! smallest distance.
//!
//! Faithful to METEOR 1.5 in the details that change scores:
//! - Words are compared by Java's `String.hashCode`, so (rare) hash collisions count as matches.
//! - The search weights a match by 1 (exact) or 0.5 (other modules) and accumulates into integers
//!   with Java's truncating `int += double`, so single-word non-exact matches add nothing to the
//!   ranking score.
//! - A quirk of the original adds the distance of a newly opened match to the path it branched
//!   from, not to the new path.

use super::hash::{NGRAM_SEED, ngram_step};
use super::resources::{Paraphrases, Resources};

use rust_stemmers::{Algorithm, Stemmer};

/// One match: `length` words of the reference from `start`, `match_length` words of the
/// candidate from `match_start`, found by `module`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Match {
    start: usize,
    length: usize,
    match_start: usize,
    match_length: usize,
    module: usize,
}

impl Match {
    fn single(start: usize, match_start: usize, module: usize) -> Match {
        Match {
            start,
            length: 1,
            match_start,
            match_length: 1,
            module,
        }
    }

    /// How far the match moves words (the search's tie-breaker).
    fn shift(&self) -> i32 {
        (self.start as i32 - self.match_start as i32).abs()
    }
}

/// What `words` words matched by `module` add to the search's running total: METEOR weighs
/// exact matches 1 and the others 0.5, adding into an `int` (Java's `int += double`
/// truncates, which on a non-negative integer total is halving with integer division).
fn gain(words: usize, module: usize) -> i32 {
    if module == 0 {
        words as i32
    } else {
        (words / 2) as i32
    }
}

/// Paths kept at each step.
const BEAM: usize = 40;

/// Java's `String.hashCode` over UTF-16 code units.
pub fn java_hash(s: &str) -> i32 {
    s.encode_utf16()
        .fold(0i32, |h, c| h.wrapping_mul(31).wrapping_add(c as i32))
}

/// The result of aligning a candidate (line 1) with a reference (line 2).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Alignment {
    /// Candidate words.
    pub len1: usize,
    /// Reference words.
    pub len2: usize,
    /// Function words in the candidate.
    pub function1: usize,
    /// Function words in the reference.
    pub function2: usize,
    /// Per module: matched candidate content words, reference content words, candidate
    /// function words, reference function words.
    pub content1: [usize; 4],
    /// See `content1`.
    pub content2: [usize; 4],
    /// See `content1`.
    pub functional1: [usize; 4],
    /// See `content1`.
    pub functional2: [usize; 4],
    /// Number of chunks.
    pub chunks: usize,
}

/// The candidate matches of a pair of lines, by reference position, in the order METEOR finds
/// them (module by module), with how many matches cover each word.
struct Stage {
    /// All matches, grouped by `start`; `from[j]..from[j + 1]` are those starting at `j`.
    matches: Vec<Match>,
    from: Vec<usize>,
    coverage1: Vec<u32>,
    coverage2: Vec<u32>,
}

impl Stage {
    fn new(mut found: Vec<Match>, n1: usize, n2: usize) -> Stage {
        // A stable sort keeps METEOR's order among the matches of one position.
        found.sort_by_key(|m| m.start);
        let mut s = Stage {
            matches: found,
            from: vec![0; n2 + 1],
            coverage1: vec![0; n1],
            coverage2: vec![0; n2],
        };
        for m in &s.matches {
            s.from[m.start + 1] += 1;
            for k in 0..m.match_length {
                s.coverage1[m.match_start + k] += 1;
            }
            for k in 0..m.length {
                s.coverage2[m.start + k] += 1;
            }
        }
        for j in 0..n2 {
            s.from[j + 1] += s.from[j];
        }
        s
    }

    fn at(&self, j: usize) -> &[Match] {
        &self.matches[self.from[j]..self.from[j + 1]]
    }
}

/// A partial alignment during the search. The matches fixed before the search are shared by
/// all paths and only read; the matches a path opened itself are a chain in an arena, and the
/// words it used are bits kept beside it, so a path is a small copyable value.
#[derive(Clone, Copy)]
struct Path {
    /// Weighted matches in both lines (METEOR keeps a total per line; only the sum ranks).
    matched: i32,
    chunks: i32,
    distance: i32,
    idx: usize,
    last_match_end: Option<u32>,
    /// 1 + the arena index of the newest match the path opened; 0 for none.
    opened: u32,
}

impl Path {
    /// Takes `m` into the running totals (everything but the distance).
    fn take(&mut self, m: &Match) {
        self.matched += gain(m.match_length, m.module) + gain(m.length, m.module);
        if self
            .last_match_end
            .is_some_and(|e| e as usize != m.match_start)
        {
            self.chunks += 1;
        }
        self.idx = m.start + m.length;
        self.last_match_end = Some((m.match_start + m.match_length) as u32);
    }

    /// The ranking key: more weighted matches, then fewer chunks, then less distance.
    fn key(&self) -> (i32, i32, i32) {
        (-self.matched, self.chunks, self.distance)
    }
}

/// How a path of the next step derives from a path of this one.
#[derive(Clone, Copy)]
enum Op {
    /// Unchanged.
    Keep,
    /// Takes the match already fixed at its position (`Path::idx`).
    Advance,
    /// End of the reference: closes the open chunk.
    Close,
    /// Opens a match (its index in the stage) at the current position; the branch keeps its
    /// parent's distance so far.
    Branch(u32, i32),
    /// Leaves the current word unmatched, after branching (with its final distance).
    Skip(i32),
}

/// The paths of one search step, best first, with the words each has used: `stride` words of
/// bits per path (the reference's words first, then the candidate's), room for `BEAM` paths.
struct Step {
    paths: Vec<Path>,
    used: Vec<u64>,
    stride: usize,
}

impl Step {
    fn new(stride: usize) -> Step {
        Step {
            paths: Vec::with_capacity(BEAM),
            used: vec![0; BEAM * stride],
            stride,
        }
    }

    fn used(&self, k: usize, i: usize) -> bool {
        self.used[k * self.stride + i / 64] >> (i % 64) & 1 == 1
    }
}

/// The search over one pair of lines.
struct Search<'a> {
    stage: &'a Stage,
    fixed: &'a [Option<Match>],
    n2: usize,
    /// Matches opened by any path: (match, 1 + index of the path's previous one, or 0).
    opened: Vec<(Match, u32)>,
}

impl Search<'_> {
    fn overlaps(&self, step: &Step, k: usize, m: &Match) -> bool {
        (m.start..m.start + m.length).any(|j| step.used(k, j))
            || (m.match_start..m.match_start + m.match_length).any(|i| step.used(k, self.n2 + i))
    }

    /// The path `op` makes of `p`, but for the words it uses and the matches it opened.
    fn extended(&self, p: &Path, op: Op) -> Path {
        let mut q = *p;
        match op {
            Op::Keep => {}
            Op::Advance => {
                if let Some(m) = self.fixed[p.idx] {
                    q.take(&m);
                    q.distance += m.shift();
                }
            }
            Op::Close => q.chunks += p.last_match_end.is_some() as i32,
            Op::Branch(m, distance) => {
                q.take(&self.stage.matches[m as usize]);
                q.distance = distance;
            }
            Op::Skip(distance) => {
                if p.last_match_end.is_some() {
                    q.chunks += 1;
                    q.last_match_end = None;
                }
                q.idx += 1;
                q.distance = distance;
            }
        }
        q
    }

    /// Builds the path `op` makes of path `k` of `from`, appending it to `to`.
    fn apply(&mut self, from: &Step, k: usize, op: Op, to: &mut Step) {
        let mut p = self.extended(&from.paths[k], op);
        let s = from.stride;
        let slot = to.paths.len();
        let row = &mut to.used[slot * s..(slot + 1) * s];
        row.copy_from_slice(&from.used[k * s..(k + 1) * s]);
        if let Op::Branch(m, _) = op {
            let m = self.stage.matches[m as usize];
            let words1 = (m.match_start..m.match_start + m.match_length).map(|i| self.n2 + i);
            for j in (m.start..m.start + m.length).chain(words1) {
                row[j / 64] |= 1 << (j % 64);
            }
            self.opened.push((m, p.opened));
            p.opened = self.opened.len() as u32;
        }
        to.paths.push(p);
    }

    /// All matches of a path, by reference position.
    fn matches(&self, p: &Path) -> Vec<Option<Match>> {
        let mut all = self.fixed.to_vec();
        let mut node = p.opened;
        while node != 0 {
            let (m, older) = self.opened[node as usize - 1];
            all[m.start] = Some(m);
            node = older;
        }
        all
    }
}

/// The beam search: each step ranks the paths (a stable sort, as Java's), extends the best
/// `BEAM` of them, and builds only the extensions that can survive the next ranking. Returns
/// the best alignment's matches by reference position.
///
/// A candidate path of the next step is ranked by its key, then by its order of creation (ties
/// keep that order, as Java's stable sort does). Both are packed into one number, whose
/// comparisons are much cheaper than a tuple's: into 64 bits when the lines are short enough
/// for every field to fit, else into 128.
fn resolve(stage: &Stage, fixed: &[Option<Match>], n1: usize) -> Vec<Option<Match>> {
    let n2 = fixed.len();
    let bits = |max: usize| usize::BITS - max.leading_zeros();
    // Upper bounds of the fields: each match's shift enters a path's distance at most once.
    let most_at_a_position = (0..n2).map(|j| stage.at(j).len()).max().unwrap_or(0);
    let widths = [
        bits(n1 + n2),
        bits(2 * n2 + 2),
        bits(stage.matches.iter().map(|m| m.shift() as usize).sum()),
        bits(BEAM * (most_at_a_position + 1) + 1),
    ];
    if widths.iter().sum::<u32>() <= 64 {
        let [_, c, d, o] = widths;
        search(stage, fixed, n1, |(score, chunks, distance), order| {
            let score = (score + (n1 + n2) as i32) as u64;
            score << (c + d + o)
                | (chunks as u64) << (d + o)
                | (distance as u64) << o
                | order as u64
        })
    } else {
        search(stage, fixed, n1, |(score, chunks, distance), order| {
            let field = |x: i32| ((x as u32) ^ 0x8000_0000) as u128;
            field(score) << 96 | field(chunks) << 64 | field(distance) << 32 | order as u128
        })
    }
}

fn search<R: Ord + Copy>(
    stage: &Stage,
    fixed: &[Option<Match>],
    n1: usize,
    rank: impl Fn((i32, i32, i32), usize) -> R,
) -> Vec<Option<Match>> {
    let n = fixed.len();
    let stride = (n + n1).div_ceil(64).max(1);
    let mut search = Search {
        stage,
        fixed,
        n2: n,
        opened: Vec::new(),
    };
    let mut step = Step::new(stride);
    step.paths.push(Path {
        matched: 0,
        chunks: 0,
        distance: 0,
        idx: 0,
        last_match_end: None,
        opened: 0,
    });
    for m in fixed.iter().flatten() {
        for j in m.start..m.start + m.length {
            step.used[j / 64] |= 1 << (j % 64);
        }
        for i in m.match_start..m.match_start + m.match_length {
            step.used[(n + i) / 64] |= 1 << ((n + i) % 64);
        }
    }
    let mut fresh = Step::new(stride);
    // The candidate paths of the next step: (rank, parent, how).
    let mut next: Vec<(R, u32, Op)> = Vec::new();
    for current in 0..=n {
        next.clear();
        for (k, path) in step.paths.iter().enumerate() {
            let mut push = |op: Op| {
                next.push((
                    rank(search.extended(path, op).key(), next.len()),
                    k as u32,
                    op,
                ))
            };
            if current == n {
                push(Op::Close);
                continue;
            }
            if step.used(k, current) {
                if current < path.idx {
                    push(Op::Keep);
                } else if fixed[path.idx].is_some() {
                    push(Op::Advance);
                }
                continue;
            }
            let mut distance = path.distance;
            for (at, m) in stage.at(current).iter().enumerate() {
                if search.overlaps(&step, k, m) {
                    continue;
                }
                push(Op::Branch((stage.from[current] + at) as u32, distance));
                distance += m.shift();
            }
            push(Op::Skip(distance));
        }
        if next.is_empty() {
            // METEOR warns and carries on with the best path of the step.
            step.paths.truncate(1);
            continue;
        }
        // A step where every path only passes over the word, with its key unchanged, keeps
        // the ranking as it is: the paths just move on.
        let unchanged = |&(_, k, op): &(R, u32, Op)| {
            let p = &step.paths[k as usize];
            match op {
                Op::Keep => true,
                Op::Skip(d) => d == p.distance && p.last_match_end.is_none(),
                _ => false,
            }
        };
        if current < n && next.len() == step.paths.len() && next.iter().all(unchanged) {
            for (p, (_, _, op)) in step.paths.iter_mut().zip(&next) {
                if let Op::Skip(_) = op {
                    p.idx += 1;
                }
            }
            continue;
        }
        // The extensions are made in rank order from a ranking that is already sorted, so
        // Java's per-step re-sort of the survivors changes nothing and is skipped.
        let keep = if current == n { 1 } else { BEAM };
        if next.len() > keep {
            next.select_nth_unstable_by_key(keep - 1, |e| e.0);
            next.truncate(keep);
        }
        next.sort_unstable_by_key(|e| e.0);
        fresh.paths.clear();
        for &(_, k, op) in &next {
            search.apply(&step, k as usize, op, &mut fresh);
        }
        std::mem::swap(&mut step, &mut fresh);
    }
    search.matches(&step.paths[0])
}

/// What the matchers need to know about one word, computed once per distinct word.
#[derive(Debug, Clone)]
pub struct Word {
    hash: i32,
    stem: i32,
    synsets: Vec<u32>,
    /// Its number among the words of a [`SynonymPairs`].
    index: u32,
    paraphrase_id: Option<u32>,
    function: bool,
}

impl Word {
    /// Looks a word up in every resource.
    pub fn new(w: &str, res: &Resources, paraphrases: &Paraphrases, stemmer: &Stemmer) -> Word {
        Word {
            hash: java_hash(w),
            stem: java_hash(&stemmer.stem(w)),
            synsets: res.synonyms.all_synsets(w),
            index: 0,
            paraphrase_id: paraphrases.id(w),
            function: res.function_words.contains(&w.to_lowercase()),
        }
    }
}

/// The pairs of words, among those of a corpus, that share a WordNet synset. Common words have
/// dozens of synsets, so comparing synset lists for every pair of words the aligner meets
/// costs far more than listing the pairs once.
#[derive(Debug, Default)]
pub struct SynonymPairs {
    /// Per word (by [`Word::index`]): the words it shares a synset with, sorted.
    partners: Vec<Vec<u32>>,
}

impl SynonymPairs {
    /// Numbers the words and finds the pairs that share a synset.
    pub fn new<'a>(words: impl Iterator<Item = &'a mut Word>) -> SynonymPairs {
        let mut by_synset: rustc_hash::FxHashMap<u32, Vec<u32>> = Default::default();
        let mut n = 0;
        for (i, w) in words.enumerate() {
            w.index = i as u32;
            n = i + 1;
            for s in &w.synsets {
                by_synset.entry(*s).or_default().push(i as u32);
            }
        }
        let mut partners = vec![Vec::new(); n];
        for words in by_synset.values().filter(|w| w.len() > 1) {
            for &a in words {
                partners[a as usize].extend(words.iter().copied().filter(|&b| b != a));
            }
        }
        for p in &mut partners {
            p.sort_unstable();
            p.dedup();
        }
        SynonymPairs { partners }
    }

    fn contains(&self, a: &Word, b: &Word) -> bool {
        self.partners
            .get(a.index as usize)
            .is_some_and(|p| !p.is_empty() && p.binary_search(&b.index).is_ok())
    }
}

/// A phrase of a line that the paraphrase table has: where it is, and its paraphrase (its
/// words in the line's list, and their n-gram hash).
struct Phrase {
    start: usize,
    len: usize,
    paraphrase: std::ops::Range<usize>,
    hash: u64,
}

/// A normalised line ready for alignment: its words, and what the paraphrase matcher needs
/// (computed once per line, though a candidate is aligned with each of its references).
pub struct Line<'w> {
    words: Vec<&'w Word>,
    /// Table entries whose phrase starts in the line, positions ascending, shortest phrases
    /// first.
    phrases: Vec<Phrase>,
    /// The words of their paraphrases.
    paraphrases: Vec<u32>,
    /// A Bloom filter of the hashes of the line's word-id n-grams: most paraphrases cannot
    /// occur in the line, and one bit says so (a set bit only means "look").
    ngrams: Box<[u64; NGRAM_FILTER_WORDS]>,
    ids: Vec<Option<u32>>,
}

impl<'w> Line<'w> {
    /// Prepares a line of words.
    pub fn new(words: Vec<&'w Word>, table: &Paraphrases) -> Line<'w> {
        let ids: Vec<Option<u32>> = words.iter().map(|w| w.paraphrase_id).collect();
        let mut phrases = Vec::new();
        let mut paraphrases = Vec::new();
        let mut ngrams = Box::new([0u64; NGRAM_FILTER_WORDS]);
        table.phrases(&ids, |start, len, words| {
            phrases.push(Phrase {
                start,
                len,
                paraphrase: paraphrases.len()..paraphrases.len() + words.len(),
                hash: words.iter().fold(NGRAM_SEED, |h, &w| ngram_step(h, w)),
            });
            paraphrases.extend_from_slice(words);
        });
        for start in 0..ids.len() {
            let mut h = NGRAM_SEED;
            for id in ids[start..].iter().take(table.max_paraphrase_len()) {
                let Some(id) = id else { break };
                h = ngram_step(h, *id);
                let bit = (h >> 32) as usize % (64 * NGRAM_FILTER_WORDS);
                ngrams[bit / 64] |= 1 << (bit % 64);
            }
        }
        Line {
            words,
            phrases,
            paraphrases,
            ngrams,
            ids,
        }
    }

    fn len(&self) -> usize {
        self.words.len()
    }

    /// Where `words` occur in the line, positions ascending (METEOR's order).
    fn occurrences<'a>(&'a self, words: &'a [u32], hash: u64) -> impl Iterator<Item = usize> + 'a {
        // Every position "holds" the empty phrase, as in METEOR's scan.
        let bit = (hash >> 32) as usize % (64 * NGRAM_FILTER_WORDS);
        let possible = words.is_empty() || self.ngrams[bit / 64] >> (bit % 64) & 1 == 1;
        let n = if possible { self.len() } else { 0 };
        (0..n).filter(move |&s| {
            words
                .iter()
                .enumerate()
                .all(|(k, w)| self.ids.get(s + k).copied().flatten() == Some(*w))
        })
    }
}

/// Size of a line's n-gram filter, in 64-bit words.
const NGRAM_FILTER_WORDS: usize = 32;

/// Aligns a normalised candidate (line 1) with a normalised reference (line 2).
pub fn align(line1: &Line, line2: &Line, synonyms: &SynonymPairs) -> Alignment {
    let (words1, words2) = (&line1.words, &line2.words);
    let (n1, n2) = (words1.len(), words2.len());
    let mut found = Vec::new();
    let identical = n1 == n2
        && words1
            .iter()
            .zip(words2.iter())
            .all(|(a, b)| a.hash == b.hash);
    for (j, b) in words2.iter().enumerate() {
        for (i, a) in words1.iter().enumerate() {
            if a.hash == b.hash {
                found.push(Match::single(j, i, 0));
            }
        }
    }
    if !identical {
        for (j, b) in words2.iter().enumerate() {
            for (i, a) in words1.iter().enumerate() {
                if a.stem == b.stem && a.hash != b.hash {
                    found.push(Match::single(j, i, 1));
                }
            }
        }
        for (j, b) in words2.iter().enumerate() {
            for (i, a) in words1.iter().enumerate() {
                if a.hash != b.hash && synonyms.contains(a, b) {
                    found.push(Match::single(j, i, 2));
                }
            }
        }
        for p in &line2.phrases {
            let words = &line2.paraphrases[p.paraphrase.clone()];
            for i in line1.occurrences(words, p.hash) {
                found.push(Match {
                    start: p.start,
                    length: p.len,
                    match_start: i,
                    match_length: words.len(),
                    module: 3,
                });
            }
        }
        for p in &line1.phrases {
            let words = &line1.paraphrases[p.paraphrase.clone()];
            for j in line2.occurrences(words, p.hash) {
                found.push(Match {
                    start: j,
                    length: words.len(),
                    match_start: p.start,
                    match_length: p.len,
                    module: 3,
                });
            }
        }
    }
    let stage = Stage::new(found, n1, n2);

    // Matches that are the only option for every word they cover are fixed from the start.
    let fixed: Vec<Option<Match>> = (0..n2)
        .map(|j| match stage.at(j) {
            &[m] => {
                let alone = (0..m.length).all(|k| stage.coverage2[j + k] == 1)
                    && (0..m.match_length).all(|k| stage.coverage1[m.match_start + k] == 1);
                alone.then_some(m)
            }
            _ => None,
        })
        .collect();
    let matches = resolve(&stage, &fixed, n1);

    let mut a = Alignment {
        len1: n1,
        len2: n2,
        function1: words1.iter().filter(|w| w.function).count(),
        function2: words2.iter().filter(|w| w.function).count(),
        ..Alignment::default()
    };
    for m in matches.iter().flatten() {
        for w in &words1[m.match_start..m.match_start + m.match_length] {
            if w.function {
                a.functional1[m.module] += 1;
            } else {
                a.content1[m.module] += 1;
            }
        }
        for w in &words2[m.start..m.start + m.length] {
            if w.function {
                a.functional2[m.module] += 1;
            } else {
                a.content2[m.module] += 1;
            }
        }
    }
    a.chunks = count_chunks(&matches);
    a
}

fn count_chunks(matches: &[Option<Match>]) -> usize {
    let (mut chunks, mut idx, mut last_end) = (0, 0, None);
    while idx < matches.len() {
        match matches[idx] {
            None => {
                if last_end.take().is_some() {
                    chunks += 1;
                }
                idx += 1;
            }
            Some(m) => {
                if last_end.is_some_and(|e| e != m.match_start) {
                    chunks += 1;
                }
                idx = m.start + m.length;
                last_end = Some(m.match_start + m.match_length);
            }
        }
    }
    if last_end.is_some() {
        chunks += 1;
    }
    chunks
}

/// The Snowball English stemmer METEOR uses.
pub fn stemmer() -> Stemmer {
    Stemmer::create(Algorithm::English)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_ranks_order_paths_as_key_and_creation_order_do() {
        // Two lines over a small vocabulary: many exact matches per position, so ranks tie
        // often and the beam is full.
        let line = |seed: usize, n: usize, v: usize| -> Vec<usize> {
            (0..n)
                .map(|i| (i * 7 + seed * 3 + i * i * seed) % v)
                .collect()
        };
        let sizes = [(12, 15), (30, 25), (3, 40), (8, 8)];
        for ((n1, n2), (seed, v)) in sizes
            .into_iter()
            .flat_map(|s| (0..8).map(move |k| (s, (k, 2 + k % 3))))
        {
            let (a, b) = (line(seed, n1, v), line(seed + 1, n2, v));
            let mut found = Vec::new();
            for (j, x) in b.iter().enumerate() {
                for (i, y) in a.iter().enumerate() {
                    if x == y {
                        found.push(Match::single(j, i, 0));
                    }
                }
            }
            let stage = Stage::new(found, n1, n2);
            let fixed = vec![None; n2];
            let plain = search(&stage, &fixed, n1, |key, order| (key, order));
            assert_eq!(resolve(&stage, &fixed, n1), plain);
            let wide = search(&stage, &fixed, n1, |(s, c, d), o| {
                let field = |x: i32| ((x as u32) ^ 0x8000_0000) as u128;
                field(s) << 96 | field(c) << 64 | field(d) << 32 | o as u128
            });
            assert_eq!(wide, plain);
        }
    }

    #[test]
    fn java_string_hash() {
        assert_eq!(java_hash(""), 0);
        assert_eq!(java_hash("walk"), 3641801);
        assert_eq!(java_hash("Aa"), java_hash("BB"));
        assert_eq!(java_hash("polygenelubricants"), i32::MIN);
    }
}
