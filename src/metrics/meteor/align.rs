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

use std::rc::Rc;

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

/// The ranking weights of the modules (exact, stem, synonym, paraphrase) during the search.
const SEARCH_WEIGHTS: [f64; 4] = [1.0, 0.5, 0.5, 0.5];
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

struct Stage {
    matches: Vec<Vec<Match>>,
    coverage1: Vec<u32>,
    coverage2: Vec<u32>,
}

impl Stage {
    fn add(&mut self, m: Match) {
        self.matches[m.start].push(m);
        for k in 0..m.match_length {
            self.coverage1[m.match_start + k] += 1;
        }
        for k in 0..m.length {
            self.coverage2[m.start + k] += 1;
        }
    }
}

/// Which words a path has used, as bits (the reference's words first, then the candidate's):
/// inline for the usual sentence lengths, on the heap beyond 256 words.
#[derive(Clone)]
enum Bits {
    Inline([u64; 4]),
    Heap(Rc<Vec<u64>>),
}

impl Bits {
    fn new(n: usize) -> Bits {
        if n <= 256 {
            Bits::Inline([0; 4])
        } else {
            Bits::Heap(Rc::new(vec![0; n.div_ceil(64)]))
        }
    }

    fn get(&self, i: usize) -> bool {
        let w = match self {
            Bits::Inline(a) => a[i / 64],
            Bits::Heap(v) => v[i / 64],
        };
        w >> (i % 64) & 1 == 1
    }

    fn set(&mut self, i: usize) {
        match self {
            Bits::Inline(a) => a[i / 64] |= 1 << (i % 64),
            Bits::Heap(v) => Rc::make_mut(v)[i / 64] |= 1 << (i % 64),
        }
    }
}

/// The matches a path opened, newest first, shared with the paths it branched from.
struct Opened {
    m: Match,
    older: Option<Rc<Opened>>,
}

/// A partial alignment. Matches fixed before the search are shared by all paths; the search
/// only reads those (a path reaching a used word takes the match fixed there), so the matches a
/// path opens itself live in a shared list, and copying a path is cheap.
#[derive(Clone)]
struct Path {
    fixed: Rc<Vec<Option<Match>>>,
    opened: Option<Rc<Opened>>,
    matches1: i32,
    matches2: i32,
    chunks: i32,
    idx: usize,
    last_match_end: Option<usize>,
    distance: i32,
    used: Bits,
    n2: usize,
}

impl Path {
    fn new(n1: usize, n2: usize) -> Path {
        Path {
            fixed: Rc::new(vec![None; n2]),
            opened: None,
            matches1: 0,
            matches2: 0,
            chunks: 0,
            idx: 0,
            last_match_end: None,
            distance: 0,
            used: Bits::new(n1 + n2),
            n2,
        }
    }

    fn used2(&self, j: usize) -> bool {
        self.used.get(j)
    }

    fn is_used(&self, m: &Match) -> bool {
        (m.start..m.start + m.length).any(|j| self.used.get(j))
            || (m.match_start..m.match_start + m.match_length).any(|i| self.used.get(self.n2 + i))
    }

    fn set_used(&mut self, m: &Match) {
        for j in m.start..m.start + m.length {
            self.used.set(j);
        }
        for i in m.match_start..m.match_start + m.match_length {
            self.used.set(self.n2 + i);
        }
    }

    /// All matches by reference position.
    fn matches(&self) -> Vec<Option<Match>> {
        let mut all = (*self.fixed).clone();
        let mut node = self.opened.as_deref();
        while let Some(n) = node {
            all[n.m.start] = Some(n.m);
            node = n.older.as_deref();
        }
        all
    }

    /// Takes `m` into the running totals (everything but the distance).
    fn take(&mut self, m: &Match) {
        let w = SEARCH_WEIGHTS[m.module];
        // Java's `int += double` truncates.
        self.matches1 = (self.matches1 as f64 + m.match_length as f64 * w) as i32;
        self.matches2 = (self.matches2 as f64 + m.length as f64 * w) as i32;
        if self.last_match_end.is_some_and(|e| e != m.match_start) {
            self.chunks += 1;
        }
        self.idx = m.start + m.length;
        self.last_match_end = Some(m.match_start + m.match_length);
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
    /// Opens match `m` at the current position (the branch keeps its parent's distance so far).
    Branch(Match, i32),
    /// Leaves the current word unmatched, after branching (with its final distance).
    Skip(i32),
}

/// The ranking key of a path: more weighted matches, then fewer chunks, then less distance.
fn key(p: &Path) -> (i32, i32, i32) {
    (-(p.matches1 + p.matches2), p.chunks, p.distance)
}

fn apply(mut p: Path, op: Op) -> Path {
    match op {
        Op::Keep => {}
        Op::Advance => {
            if let Some(m) = p.fixed[p.idx] {
                p.take(&m);
                p.distance += (m.start as i32 - m.match_start as i32).abs();
            }
        }
        Op::Close => {
            if p.last_match_end.is_some() {
                p.chunks += 1;
            }
        }
        Op::Branch(m, distance) => {
            p.set_used(&m);
            p.opened = Some(Rc::new(Opened {
                m,
                older: p.opened.take(),
            }));
            p.take(&m);
            p.distance = distance;
        }
        Op::Skip(distance) => {
            if p.last_match_end.is_some() {
                p.chunks += 1;
                p.last_match_end = None;
            }
            p.idx += 1;
            p.distance = distance;
        }
    }
    p
}

/// The key `apply` would give, without building the path.
fn key_after(p: &Path, op: Op) -> (i32, i32, i32) {
    match op {
        Op::Keep => key(p),
        Op::Advance => key(&apply(p.clone(), op)),
        Op::Close => (
            -(p.matches1 + p.matches2),
            p.chunks + p.last_match_end.is_some() as i32,
            p.distance,
        ),
        Op::Branch(m, distance) => {
            let w = SEARCH_WEIGHTS[m.module];
            let m1 = (p.matches1 as f64 + m.match_length as f64 * w) as i32;
            let m2 = (p.matches2 as f64 + m.length as f64 * w) as i32;
            let chunks = p.chunks + p.last_match_end.is_some_and(|e| e != m.match_start) as i32;
            (-(m1 + m2), chunks, distance)
        }
        Op::Skip(distance) => (
            -(p.matches1 + p.matches2),
            p.chunks + p.last_match_end.is_some() as i32,
            distance,
        ),
    }
}

/// The beam search. Each step ranks the paths (a stable sort, as Java's), extends the best
/// `BEAM` of them, and builds only the extensions that can survive the next ranking.
/// A candidate path of the next step: (key, order of creation, parent, how). Ties keep the
/// order of creation, as Java's stable sort does.
type Extension = ((i32, i32, i32), u32, u32, Op);

fn resolve(stage: &Stage, start: Path) -> Path {
    let n = stage.matches.len();
    // The paths of a step, best first: the extensions are built in rank order from a ranking
    // that is already sorted, so Java's per-step re-sort changes nothing and is skipped.
    let mut paths = vec![start];
    let mut fresh: Vec<Path> = Vec::with_capacity(BEAM);
    let mut next: Vec<Extension> = Vec::new();
    for current in 0..=n {
        next.clear();
        for (k, path) in paths.iter().enumerate() {
            let mut push =
                |op: Op| next.push((key_after(path, op), next.len() as u32, k as u32, op));
            if current == n {
                push(Op::Close);
                continue;
            }
            if path.used2(current) {
                if current < path.idx {
                    push(Op::Keep);
                } else if path.fixed[path.idx].is_some() {
                    push(Op::Advance);
                }
                continue;
            }
            let mut distance = path.distance;
            for m in &stage.matches[current] {
                if path.is_used(m) {
                    continue;
                }
                push(Op::Branch(*m, distance));
                distance += (m.start as i32 - m.match_start as i32).abs();
            }
            push(Op::Skip(distance));
        }
        if next.is_empty() {
            // METEOR warns and carries on with the best path of the step.
            paths.truncate(1);
            continue;
        }
        let keep = if current == n { 1 } else { BEAM };
        if next.len() > keep {
            next.select_nth_unstable_by_key(keep - 1, |e| (e.0, e.1));
            next.truncate(keep);
        }
        next.sort_unstable_by_key(|e| (e.0, e.1));
        fresh.clear();
        fresh.extend(
            next.iter()
                .map(|&(_, _, k, op)| apply(paths[k as usize].clone(), op)),
        );
        std::mem::swap(&mut paths, &mut fresh);
    }
    paths.swap_remove(0)
}

/// What the matchers need to know about one word, computed once per distinct word.
#[derive(Debug, Clone)]
pub struct Word {
    hash: i32,
    stem: i32,
    synsets: Vec<u32>,
    /// One bit per synset id modulo 64: two words can share a synset only if these overlap.
    synset_bits: u64,
    paraphrase_id: Option<u32>,
    function: bool,
}

impl Word {
    /// Looks a word up in every resource.
    pub fn new(w: &str, res: &Resources, paraphrases: &Paraphrases, stemmer: &Stemmer) -> Word {
        let synsets = res.synonyms.all_synsets(w);
        Word {
            hash: java_hash(w),
            stem: java_hash(&stemmer.stem(w)),
            synset_bits: synsets.iter().fold(0, |b, s| b | 1 << (s % 64)),
            synsets,
            paraphrase_id: paraphrases.id(w),
            function: res.function_words.contains(&w.to_lowercase()),
        }
    }
}

fn share_a_synset(x: &Word, y: &Word) -> bool {
    if x.synset_bits & y.synset_bits == 0 {
        return false;
    }
    let (a, b) = (&x.synsets, &y.synsets);
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => return true,
        }
    }
    false
}

/// Aligns normalised candidate words with normalised reference words.
#[allow(clippy::needless_range_loop)] // the matchers walk both lines by position, as METEOR does
pub fn align(words1: &[&Word], words2: &[&Word], paraphrases: &Paraphrases) -> Alignment {
    let h1: Vec<i32> = words1.iter().map(|w| w.hash).collect();
    let h2: Vec<i32> = words2.iter().map(|w| w.hash).collect();
    let (n1, n2) = (words1.len(), words2.len());
    let mut stage = Stage {
        matches: vec![Vec::new(); n2],
        coverage1: vec![0; n1],
        coverage2: vec![0; n2],
    };
    let single = |j: usize, i: usize, module: usize| Match {
        start: j,
        length: 1,
        match_start: i,
        match_length: 1,
        module,
    };
    let modules = if n1 == n2 && h1 == h2 { 1 } else { 4 };
    for module in 0..modules {
        match module {
            0 => {
                for j in 0..n2 {
                    for i in 0..n1 {
                        if h1[i] == h2[j] {
                            stage.add(single(j, i, 0));
                        }
                    }
                }
            }
            1 => {
                for j in 0..n2 {
                    for i in 0..n1 {
                        if words1[i].stem == words2[j].stem && h1[i] != h2[j] {
                            stage.add(single(j, i, 1));
                        }
                    }
                }
            }
            2 => {
                for j in 0..n2 {
                    for i in 0..n1 {
                        if h1[i] != h2[j] && share_a_synset(words1[i], words2[j]) {
                            stage.add(single(j, i, 2));
                        }
                    }
                }
            }
            _ => {
                let p = paraphrases;
                let l1: Vec<Option<u32>> = words1.iter().map(|w| w.paraphrase_id).collect();
                let l2: Vec<Option<u32>> = words2.iter().map(|w| w.paraphrase_id).collect();
                // Where a paraphrase occurs in a line, positions ascending (METEOR's order).
                let occurrences = |line: &[Option<u32>], words: &[u32]| -> Vec<usize> {
                    (0..line.len())
                        .filter(|&s| {
                            words
                                .iter()
                                .enumerate()
                                .all(|(k, w)| line.get(s + k).copied().flatten() == Some(*w))
                        })
                        .collect()
                };
                for j in 0..n2 {
                    for (len, idx) in p.paths(&l2, j) {
                        let words = p.paraphrase(idx);
                        for i in occurrences(&l1, words) {
                            stage.add(Match {
                                start: j,
                                length: len,
                                match_start: i,
                                match_length: words.len(),
                                module: 3,
                            });
                        }
                    }
                }
                for i in 0..n1 {
                    for (len, idx) in p.paths(&l1, i) {
                        let words = p.paraphrase(idx);
                        for j in occurrences(&l2, words) {
                            stage.add(Match {
                                start: j,
                                length: words.len(),
                                match_start: i,
                                match_length: len,
                                module: 3,
                            });
                        }
                    }
                }
            }
        }
    }

    // Matches that are the only option for every word they cover are fixed from the start.
    let mut initial = Path::new(n1, n2);
    for i in 0..n2 {
        if let [m] = stage.matches[i][..] {
            let overlap = (0..m.length).any(|j| stage.coverage2[i + j] != 1)
                || (0..m.match_length).any(|j| stage.coverage1[m.match_start + j] != 1);
            if !overlap {
                Rc::make_mut(&mut initial.fixed)[i] = Some(m);
                initial.set_used(&m);
            }
        }
    }
    let best = resolve(&stage, initial);

    let is_function1: Vec<bool> = words1.iter().map(|w| w.function).collect();
    let is_function2: Vec<bool> = words2.iter().map(|w| w.function).collect();
    let mut a = Alignment {
        len1: n1,
        len2: n2,
        function1: is_function1.iter().filter(|f| **f).count(),
        function2: is_function2.iter().filter(|f| **f).count(),
        ..Alignment::default()
    };
    let matches = best.matches();
    for m in matches.iter().flatten() {
        for j in 0..m.match_length {
            if is_function1[m.match_start + j] {
                a.functional1[m.module] += 1;
            } else {
                a.content1[m.module] += 1;
            }
        }
        for j in 0..m.length {
            if is_function2[m.start + j] {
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
    fn java_string_hash() {
        assert_eq!(java_hash(""), 0);
        assert_eq!(java_hash("walk"), 3641801);
        assert_eq!(java_hash("Aa"), java_hash("BB"));
        assert_eq!(java_hash("polygenelubricants"), i32::MIN);
    }
}
