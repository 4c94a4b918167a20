//! METEOR's English data: the function-word list, the non-breaking prefixes and the WordNet
//! synonym files inside `meteor-1.5.jar`, and the paraphrase table `data/paraphrase-en.gz`
//! beside it (LGPL data from pycocoevalcap's `meteor/` folder; vti ships none of it).
//!
//! The caller says where the data are, and where their compact forms may be cached: the library
//! looks nowhere by itself (the command line does, see `vti eval --help`).

use std::collections::{HashMap, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::hash::{NGRAM_SEED, ngram_step};
use super::normalize::{Prefix, parse_prefixes};
use crate::metrics::error::{MetricsError, TableError};

/// The files a METEOR data folder holds, relative to it.
pub const FILES: [&str; 2] = ["meteor-1.5.jar", "data/paraphrase-en.gz"];

/// The English resources the matcher and scorer need.
pub struct Resources {
    /// Function words (`function/english.words`).
    pub function_words: HashSet<String>,
    /// Non-breaking prefixes for normalisation (`nonbreaking/english.prefixes`).
    pub prefixes: HashMap<String, Prefix>,
    /// WordNet synonyms.
    pub synonyms: Synonyms,
    /// The paraphrase table.
    pub paraphrases: ParaphraseStore,
}

/// Checks that `dir` holds METEOR's data ([`FILES`]); the error names the first file missing.
pub fn check(dir: &Path) -> Result<(), MetricsError> {
    match FILES.iter().map(|f| dir.join(f)).find(|p| !p.is_file()) {
        Some(missing) => Err(MetricsError::MeteorDataIncomplete(missing)),
        None => Ok(()),
    }
}

fn jar_entry(
    jar: &mut zip::ZipArchive<std::fs::File>,
    jar_path: &Path,
    entry: &'static str,
) -> Result<String, MetricsError> {
    let damaged = |source: zip::result::ZipError| MetricsError::JarEntry {
        path: jar_path.to_path_buf(),
        entry,
        source: Arc::new(source),
    };
    let mut f = jar.by_name(entry).map_err(damaged)?;
    let mut s = String::new();
    f.read_to_string(&mut s).map_err(|e| damaged(e.into()))?;
    Ok(s)
}

impl Resources {
    /// Loads everything from METEOR's data folder `dir` (pycocoevalcap's `meteor/`), building
    /// the compact tables in memory (seconds: see [`Resources::load_with_cache`]).
    pub fn load(dir: &Path) -> Result<Resources, MetricsError> {
        Resources::load_with_cache(dir, None)
    }

    /// Loads everything from METEOR's data folder `dir`, keeping the compact forms of its
    /// tables in the folder `cache` (created if need be) and memory-mapping them on later
    /// loads. With `None`, or when the cache cannot be written, they are built in memory.
    pub fn load_with_cache(dir: &Path, cache: Option<&Path>) -> Result<Resources, MetricsError> {
        let jar_path = dir.join(FILES[0]);
        let file = std::fs::File::open(&jar_path).map_err(|e| MetricsError::read(&jar_path, e))?;
        let mut jar = zip::ZipArchive::new(file).map_err(|e| MetricsError::NotAJar {
            path: jar_path.clone(),
            source: Arc::new(e),
        })?;
        let function_words = jar_entry(&mut jar, &jar_path, "function/english.words")?
            .lines()
            .map(String::from)
            .collect();
        let prefixes = parse_prefixes(&jar_entry(
            &mut jar,
            &jar_path,
            "nonbreaking/english.prefixes",
        )?);
        let synonyms = Synonyms::load(&mut jar, &jar_path, cache)?;
        let paraphrases = ParaphraseStore::load(&dir.join(FILES[1]), cache)?;
        Ok(Resources {
            function_words,
            prefixes,
            synonyms,
            paraphrases,
        })
    }
}

impl Synonyms {
    /// Loads the synonyms from the jar, the synsets through the cache folder when one is given.
    fn load(
        jar: &mut zip::ZipArchive<std::fs::File>,
        jar_path: &Path,
        cache: Option<&Path>,
    ) -> Result<Synonyms, MetricsError> {
        const SYNSETS: &str = "synonym/english.synsets";
        let exceptions = jar_entry(jar, jar_path, "synonym/english.exceptions")?;
        // Named after the synsets file's size and CRC-32, as the jar lists them.
        let cache_file = cache.and_then(|c| {
            let f = jar.by_name(SYNSETS).ok()?;
            Some(c.join(format!("synonyms-en-v1-{}-{:08x}.bin", f.size(), f.crc32())))
        });
        let build = |jar: &mut zip::ZipArchive<std::fs::File>| {
            Synonyms::build(&jar_entry(jar, jar_path, SYNSETS)?)
                .map_err(|e| MetricsError::table(jar_path, e))
        };
        let data = cached(cache_file.as_deref(), || build(jar))?;
        match Synonyms::new(&exceptions, data) {
            Ok(s) => Ok(s),
            // A damaged cache: build the table again, in memory.
            Err(_) => Synonyms::new(&exceptions, Data::Owned(build(jar)?))
                .map_err(|e| MetricsError::table(jar_path, e)),
        }
    }
}

fn tokens(line: &str) -> impl Iterator<Item = &str> {
    line.split([' ', '\t', '\n', '\r', '\x0C'])
        .filter(|t| !t.is_empty())
}

/// WordNet synsets of words and of their base forms.
///
/// The synsets file (a line with a word, a line with its synset ids; 150,000 words) is turned
/// once into a sorted table, cached beside the paraphrase table and memory-mapped: a corpus looks
/// up only a few thousand words. The table: the number of words, then the offset of each entry
/// (and of the end), then the entries, each a word's length (16 bits), its bytes, the number of
/// its synsets (16 bits) and their ids (32 bits), all little-endian, words in byte order.
pub struct Synonyms {
    word_to_bases: rustc_hash::FxHashMap<String, Vec<String>>,
    data: Data,
    words: usize,
}

const SYNONYMS_MAGIC: &[u8; 8] = b"VTISYN01";

impl Synonyms {
    /// Reads the exceptions file (base, then its irregular forms, line by line) and the
    /// synsets table (see [`Synonyms::build`]).
    fn new(exceptions: &str, data: Data) -> Result<Synonyms, TableError> {
        let mut word_to_bases: rustc_hash::FxHashMap<String, Vec<String>> = Default::default();
        let mut lines = exceptions.lines();
        while let (Some(base), Some(forms)) = (lines.next(), lines.next()) {
            for form in tokens(forms) {
                word_to_bases
                    .entry(form.to_string())
                    .or_default()
                    .push(base.to_string());
            }
        }
        let bad = || TableError::Corrupt("synonym cache");
        if data.get(..8) != Some(&SYNONYMS_MAGIC[..]) || data.len() < 12 {
            return Err(bad());
        }
        let s = Synonyms {
            word_to_bases,
            words: u32::from_le_bytes([data[8], data[9], data[10], data[11]]) as usize,
            data,
        };
        let head = s.words.checked_mul(4).and_then(|x| x.checked_add(16));
        if head.is_none_or(|h| h > s.data.len()) || s.offset(s.words) != s.data.len() {
            return Err(bad());
        }
        // Every entry must lie inside the data, in order, and hold what it says it holds.
        let mut last = 12 + 4 * (s.words + 1);
        for i in 0..s.words {
            let (at, next) = (s.offset(i), s.offset(i + 1));
            if at < last || next < at + 4 || s.data.len() < next {
                return Err(bad());
            }
            let wl = s.u16_at(at);
            if at + 4 + wl > next || at + 4 + wl + 4 * s.u16_at(at + 2 + wl) != next {
                return Err(bad());
            }
            last = next;
        }
        Ok(s)
    }

    /// Parses the exceptions and synsets files.
    pub fn parse(exceptions: &str, synsets: &str) -> Result<Synonyms, TableError> {
        Synonyms::new(exceptions, Data::Owned(Synonyms::build(synsets)?))
    }

    /// The synsets table of a synsets file (a word listed twice keeps its last entry).
    pub fn build(synsets: &str) -> Result<Vec<u8>, TableError> {
        let mut table: std::collections::BTreeMap<&str, Vec<u32>> = Default::default();
        let mut lines = synsets.lines();
        while let (Some(word), Some(ids)) = (lines.next(), lines.next()) {
            table.insert(word, tokens(ids).filter_map(|t| t.parse().ok()).collect());
        }
        let head = 12 + 4 * (table.len() + 1);
        let mut entries = Vec::new();
        let mut offsets = Vec::with_capacity(table.len() + 1);
        let offset = |len: usize| {
            u32::try_from(head + len)
                .map_err(|_| TableError::TooLarge("synonym table too large".into()))
        };
        for (word, ids) in &table {
            let too_long = || TableError::TooLarge(format!("synonym entry too long: {word}"));
            offsets.push(offset(entries.len())?);
            let wl = u16::try_from(word.len()).map_err(|_| too_long())?;
            let n = u16::try_from(ids.len()).map_err(|_| too_long())?;
            entries.extend_from_slice(&wl.to_le_bytes());
            entries.extend_from_slice(word.as_bytes());
            entries.extend_from_slice(&n.to_le_bytes());
            for id in ids {
                entries.extend_from_slice(&id.to_le_bytes());
            }
        }
        offsets.push(offset(entries.len())?);
        let mut out = Vec::with_capacity(head + entries.len());
        out.extend_from_slice(SYNONYMS_MAGIC);
        out.extend_from_slice(&(table.len() as u32).to_le_bytes());
        for o in offsets {
            out.extend_from_slice(&o.to_le_bytes());
        }
        out.extend_from_slice(&entries);
        Ok(out)
    }

    fn u16_at(&self, at: usize) -> usize {
        u16::from_le_bytes([self.data[at], self.data[at + 1]]) as usize
    }

    fn u32_at(&self, at: usize) -> u32 {
        let d = &self.data;
        u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
    }

    fn offset(&self, i: usize) -> usize {
        self.u32_at(12 + 4 * i) as usize
    }

    fn word(&self, i: usize) -> &[u8] {
        let at = self.offset(i);
        &self.data[at + 2..at + 2 + self.u16_at(at)]
    }

    /// The entry of `word`, if it has one.
    fn find(&self, word: &str) -> Option<usize> {
        let (mut lo, mut hi) = (0, self.words);
        while lo < hi {
            let mid = (lo + hi) / 2;
            match self.word(mid).cmp(word.as_bytes()) {
                std::cmp::Ordering::Less => lo = mid + 1,
                std::cmp::Ordering::Greater => hi = mid,
                std::cmp::Ordering::Equal => return Some(mid),
            }
        }
        None
    }

    fn synsets(&self, word: &str) -> Vec<u32> {
        let Some(i) = self.find(word) else {
            return Vec::new();
        };
        let at = self.offset(i) + 2 + self.word(i).len();
        (0..self.u16_at(at))
            .map(|k| self.u32_at(at + 2 + 4 * k))
            .collect()
    }
}

const SUFFIXES: [&str; 20] = [
    "s", "ses", "xes", "zes", "ches", "shes", "men", "ies", "s", "ies", "es", "es", "ed", "ed",
    "ing", "ing", "er", "est", "er", "est",
];
const ENDINGS: [&str; 20] = [
    "", "s", "x", "z", "ch", "sh", "man", "y", "", "y", "e", "", "e", "", "e", "", "", "", "e", "e",
];

impl Synonyms {
    /// The synsets of a word and of its base forms (irregular forms, else WordNet's suffix
    /// rules), sorted and without repeats.
    pub fn all_synsets(&self, word: &str) -> Vec<u32> {
        let mut set = self.synsets(word);
        match self.word_to_bases.get(word) {
            Some(bases) => bases.iter().for_each(|b| set.extend(self.synsets(b))),
            None => set.extend(self.synsets(&self.morph(word))),
        }
        set.sort_unstable();
        set.dedup();
        set
    }

    /// WordNet's detachment rules, as METEOR applies them: the first suffix rule whose result is
    /// a known word wins. (A word ending in "ful" gets "ful" appended to its base, as in METEOR.)
    fn morph(&self, word: &str) -> String {
        let end = if word.ends_with("ful") { "ful" } else { "" };
        if word.ends_with("ss") || word.chars().count() <= 2 {
            return word.to_string();
        }
        for (suffix, ending) in SUFFIXES.iter().zip(ENDINGS) {
            if let Some(stem) = word.strip_suffix(suffix) {
                let candidate = format!("{stem}{ending}");
                if self.find(&candidate).is_some() {
                    return candidate + end;
                }
            }
        }
        String::new()
    }
}

/// The paraphrase table in compact form, as cached on disk (parsing the 272 MB text takes
/// seconds, so it is done once, into the cache folder the caller gives; `vti` uses
/// `$XDG_CACHE_HOME/vti`, else `~/.cache/vti`) and memory-mapped: a corpus reads only the parts
/// its phrases lead to, and nothing has to be built per corpus.
///
/// After a header (the counts below, the longest phrase and paraphrase) and the vocabulary come
/// three parts, all little-endian:
/// - slots, an open-addressing hash table: per slot the n-gram hash ([`ngram_step`]) of a
///   phrase or of a proper prefix of one, and where its run starts (`u32::MAX`: empty);
/// - runs of 32-bit numbers: per hash, the number of entries with that phrase (bit 31 set when
///   a longer phrase starts with it), then where each entry starts, in file order;
/// - entries of 16-bit numbers: the lengths of a phrase and its paraphrase, then their word ids
///   (16 bits suffice for the English table's 43,139 words).
pub struct ParaphraseStore {
    vocab: HashMap<String, u32>,
    data: Data,
    max_phrase: usize,
    max_paraphrase: usize,
    slots: usize,
    /// Byte positions of the three parts.
    slots_at: usize,
    runs_at: usize,
    entries_at: usize,
}

/// The store's bytes: mapped from the cache, or built in memory when it cannot be written.
enum Data {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl std::ops::Deref for Data {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Data::Mapped(m) => m,
            Data::Owned(v) => v,
        }
    }
}

/// A run's first number: bit 31 says a longer phrase continues this one.
const LONGER: u32 = 1 << 31;

fn slot_of(hash: u64, slots: usize) -> usize {
    (hash ^ (hash >> 29)) as usize & (slots - 1)
}

impl ParaphraseStore {
    fn u16_at(&self, i: usize) -> Option<u16> {
        let o = self.entries_at + 2 * i;
        self.data
            .get(o..o + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32_at(&self, pos: usize) -> Option<u32> {
        self.data
            .get(pos..pos + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// Where the run of `hash` starts (as an index of 32-bit numbers), if the table has it.
    fn run(&self, hash: u64) -> Option<usize> {
        let mut i = slot_of(hash, self.slots);
        for _ in 0..self.slots {
            let at = self.slots_at + 12 * i;
            let b = self.data.get(at..at + 12)?;
            let run = u32::from_le_bytes([b[8], b[9], b[10], b[11]]);
            if run == u32::MAX {
                return None;
            }
            if u64::from_le_bytes(b[..8].try_into().ok()?) == hash {
                return Some(run as usize);
            }
            i = (i + 1) & (self.slots - 1);
        }
        None
    }
}

const CACHE_MAGIC: &[u8; 8] = b"VTIPARA4";

/// The cache file for a table, in the folder `cache`. It is named after the gzip file's size
/// and trailer (the CRC-32 and length of the text), so every installed copy of the same table
/// shares one cache.
fn cache_path(source: &Path, cache: &Path) -> Option<PathBuf> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::File::open(source).ok()?;
    let len = f.seek(SeekFrom::End(-8)).ok()? + 8;
    let mut trailer = [0u8; 8];
    f.read_exact(&mut trailer).ok()?;
    let trailer: String = trailer.iter().map(|b| format!("{b:02x}")).collect();
    Some(cache.join(format!("paraphrase-en-v4-{len}-{trailer}.bin")))
}

/// Maps the cache at `path`, or builds its bytes with `build` and caches them (in memory only,
/// when there is no cache or it cannot be written).
fn cached(
    path: Option<&Path>,
    build: impl FnOnce() -> Result<Vec<u8>, MetricsError>,
) -> Result<Data, MetricsError> {
    let map = |p: &Path| -> Option<Data> {
        let file = std::fs::File::open(p).ok()?;
        // SAFETY: caches are only ever replaced by renaming a new file over them, never
        // written in place, so the mapped bytes do not change under us.
        unsafe { memmap2::Mmap::map(&file) }.ok().map(Data::Mapped)
    };
    if let Some(data) = path.and_then(map) {
        return Ok(data);
    }
    let image = build()?;
    // A cache that cannot be written only costs time on the next run.
    if let Some(p) = path
        && write_cache(p, &image).is_ok()
        && let Some(data) = map(p)
    {
        return Ok(data);
    }
    Ok(Data::Owned(image))
}

impl ParaphraseStore {
    /// Loads the table from `paraphrase-en.gz`, through a cache in the folder `cache` when one
    /// is given (see [`Resources::load_with_cache`]).
    pub fn load(path: &Path, cache: Option<&Path>) -> Result<ParaphraseStore, MetricsError> {
        let build = || {
            let bytes = std::fs::read(path).map_err(|e| MetricsError::read(path, e))?;
            let mut text = Vec::new();
            flate2::read::MultiGzDecoder::new(&bytes[..])
                .read_to_end(&mut text)
                .map_err(|e| MetricsError::read(path, e))?;
            let text = String::from_utf8(text)
                .map_err(|_| MetricsError::table(path, TableError::NotUtf8))?;
            ParaphraseStore::build(&text).map_err(|e| MetricsError::table(path, e))
        };
        let cache_file = cache.and_then(|c| cache_path(path, c));
        match ParaphraseStore::from_data(cached(cache_file.as_deref(), build)?) {
            Ok(store) => Ok(store),
            // A damaged cache: build the table again, in memory.
            Err(_) => ParaphraseStore::from_data(Data::Owned(build()?))
                .map_err(|e| MetricsError::table(path, e)),
        }
    }

    /// Builds the store's bytes from the table's text: blocks of three lines (probability,
    /// phrase, paraphrase).
    pub fn build<'a>(text: &'a str) -> Result<Vec<u8>, TableError> {
        let mut words: Vec<&str> = Vec::new();
        let mut vocab: HashMap<&str, u16> = HashMap::new();
        let mut numbers: Vec<u16> = Vec::new();
        // Per entry with a phrase (entries without one never match): where it starts, and the
        // hash of its phrase.
        let mut entries: Vec<(u32, u64)> = Vec::new();
        let (mut max_phrase, mut max_paraphrase) = (0, 0);
        let too_large = || TableError::TooLarge("paraphrase table too large".into());
        let mut lines = text.lines();
        while let (Some(_prob), Some(phrase), Some(para)) =
            (lines.next(), lines.next(), lines.next())
        {
            let mut ids = |line: &'a str| -> Result<Vec<u16>, TableError> {
                tokens(line)
                    .map(|w| match vocab.get(w) {
                        Some(&i) => Ok(i),
                        None => {
                            let i = u16::try_from(words.len()).map_err(|_| {
                                TableError::TooLarge(
                                    "more than 65,536 distinct words in the paraphrase table"
                                        .into(),
                                )
                            })?;
                            words.push(w);
                            vocab.insert(w, i);
                            Ok(i)
                        }
                    })
                    .collect()
            };
            let (p, q) = (ids(phrase)?, ids(para)?);
            let (pl, ql) = match (u16::try_from(p.len()), u16::try_from(q.len())) {
                (Ok(pl), Ok(ql)) => (pl, ql),
                _ => {
                    return Err(TableError::TooLarge(
                        "a phrase of more than 65,535 words".into(),
                    ));
                }
            };
            if p.is_empty() {
                continue;
            }
            let start = u32::try_from(numbers.len()).map_err(|_| too_large())?;
            let hash = p.iter().fold(NGRAM_SEED, |h, &w| ngram_step(h, w as u32));
            entries.push((start, hash));
            numbers.extend([pl, ql]);
            numbers.extend(p.iter().chain(&q));
            max_phrase = max_phrase.max(p.len());
            max_paraphrase = max_paraphrase.max(q.len());
        }
        // Per hash of a phrase or prefix: (entries, whether longer phrases continue it).
        let mut keys: rustc_hash::FxHashMap<u64, (u32, bool)> = Default::default();
        for &(start, hash) in &entries {
            keys.entry(hash).or_default().0 += 1;
            let p =
                &numbers[start as usize + 2..start as usize + 2 + numbers[start as usize] as usize];
            let mut prefix = NGRAM_SEED;
            for &w in &p[..p.len() - 1] {
                prefix = ngram_step(prefix, w as u32);
                keys.entry(prefix).or_default().1 = true;
            }
        }
        // Runs in hash order, so that the same table always gives the same bytes.
        let mut order: Vec<u64> = keys.keys().copied().collect();
        order.sort_unstable();
        let mut runs: Vec<u32> = Vec::with_capacity(order.len() + entries.len());
        let mut run_of: rustc_hash::FxHashMap<u64, (u32, u32)> = Default::default();
        for h in &order {
            let (count, longer) = keys[h];
            let at = u32::try_from(runs.len()).map_err(|_| too_large())?;
            run_of.insert(*h, (at, 0));
            runs.push(count | if longer { LONGER } else { 0 });
            runs.extend(std::iter::repeat_n(0, count as usize));
        }
        for &(start, hash) in &entries {
            if let Some((at, filled)) = run_of.get_mut(&hash) {
                *filled += 1;
                runs[(*at + *filled) as usize] = start;
            }
        }
        let slots = (order.len() * 10 / 7 + 1).next_power_of_two();
        let mut table = vec![(0u64, u32::MAX); slots];
        for h in &order {
            let mut i = slot_of(*h, slots);
            while table[i].1 != u32::MAX {
                i = (i + 1) & (slots - 1);
            }
            table[i] = (*h, run_of[h].0);
        }
        let mut out = Vec::new();
        out.extend_from_slice(CACHE_MAGIC);
        for n in [
            words.len(),
            max_phrase,
            max_paraphrase,
            slots,
            runs.len(),
            numbers.len(),
        ] {
            out.extend_from_slice(&(n as u64).to_le_bytes());
        }
        for w in &words {
            out.extend_from_slice(&(w.len() as u32).to_le_bytes());
            out.extend_from_slice(w.as_bytes());
        }
        for (h, run) in table {
            out.extend_from_slice(&h.to_le_bytes());
            out.extend_from_slice(&run.to_le_bytes());
        }
        for r in runs {
            out.extend_from_slice(&r.to_le_bytes());
        }
        for n in numbers {
            out.extend_from_slice(&n.to_le_bytes());
        }
        Ok(out)
    }

    fn from_data(data: Data) -> Result<ParaphraseStore, TableError> {
        let bad = || TableError::Corrupt("paraphrase cache");
        let bytes = |pos: usize, n: usize| data.get(pos..pos + n).ok_or_else(bad);
        let u64_at = |pos: usize| -> Result<usize, TableError> {
            let b = bytes(pos, 8)?;
            usize::try_from(u64::from_le_bytes(b.try_into().map_err(|_| bad())?)).map_err(|_| bad())
        };
        if bytes(0, 8)? != CACHE_MAGIC {
            return Err(bad());
        }
        let [n, max_phrase, max_paraphrase, slots, runs, numbers] =
            [8, 16, 24, 32, 40, 48].map(u64_at);
        let (n, slots, runs, numbers) = (n?, slots?, runs?, numbers?);
        if !slots.is_power_of_two() {
            return Err(bad());
        }
        let mut pos = 56;
        let mut vocab = HashMap::with_capacity(n);
        for i in 0..n {
            let len = u32::from_le_bytes(bytes(pos, 4)?.try_into().map_err(|_| bad())?) as usize;
            let w = std::str::from_utf8(bytes(pos + 4, len)?).map_err(|_| bad())?;
            vocab.insert(w.to_string(), i as u32);
            pos += 4 + len;
        }
        let slots_at = pos;
        let runs_at = slots
            .checked_mul(12)
            .and_then(|s| s.checked_add(slots_at))
            .ok_or_else(bad)?;
        let entries_at = runs
            .checked_mul(4)
            .and_then(|r| r.checked_add(runs_at))
            .ok_or_else(bad)?;
        if numbers
            .checked_mul(2)
            .and_then(|e| e.checked_add(entries_at))
            != Some(data.len())
        {
            return Err(bad());
        }
        Ok(ParaphraseStore {
            vocab,
            data,
            max_phrase: max_phrase?,
            max_paraphrase: max_paraphrase?,
            slots,
            slots_at,
            runs_at,
            entries_at,
        })
    }

    /// The table as a corpus sees it: only entries all of whose words are in `corpus` (no
    /// other entry can match in it), or all entries.
    pub fn table<'s>(&'s self, corpus: Option<&[&str]>) -> Paraphrases<'s> {
        let wanted = corpus.map(|words| {
            let mut w = vec![false; self.vocab.len()];
            for id in words.iter().filter_map(|x| self.vocab.get(*x)) {
                w[*id as usize] = true;
            }
            w
        });
        let mut t = Paraphrases {
            store: self,
            wanted,
            singles: Default::default(),
            single_words: Vec::new(),
        };
        // Single words are looked up once here rather than at each of their occurrences.
        let ids: Vec<u32> = match &t.wanted {
            Some(w) => (0..w.len() as u32).filter(|&i| w[i as usize]).collect(),
            None => (0..self.vocab.len() as u32).collect(),
        };
        let mut buf = Vec::new();
        for id in ids {
            let first = t.single_words.len();
            let (mut lens, mut words) = (Vec::new(), Vec::new());
            let longer = t.look_up(&[id], ngram_step(NGRAM_SEED, id), &mut buf, |p| {
                lens.push(p.len() as u32);
                words.extend_from_slice(p);
            });
            if let Some(longer) = longer {
                t.single_words.extend(words);
                t.singles.insert(id, (first, lens, longer));
            }
        }
        t
    }
}

fn write_cache(path: &Path, image: &[u8]) -> std::io::Result<()> {
    crate::workdir::write_file(path, |tmp| std::fs::write(tmp, image))?;
    // Caches of other versions of the same data (or of older formats) are stale now: they
    // share the name up to the format version.
    let kind = |n: &std::ffi::OsStr| {
        let n = n.to_string_lossy();
        n.find("-v").map(|i| n[..i].to_string())
    };
    if let (Some(dir), Some(name)) = (path.parent(), path.file_name()) {
        for e in std::fs::read_dir(dir)?.flatten() {
            let other = e.file_name();
            if other != name && kind(&other).is_some() && kind(&other) == kind(name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// A paraphrase table ready for matching: phrase → paraphrases, in file order.
pub struct Paraphrases<'a> {
    store: &'a ParaphraseStore,
    /// The table's words that the corpus has (all of them when `None`).
    wanted: Option<Vec<bool>>,
    /// Per word that is a phrase or starts one: where its paraphrases' words start in
    /// `single_words`, their lengths, and whether longer phrases start with the word.
    singles: rustc_hash::FxHashMap<u32, (usize, Vec<u32>, bool)>,
    single_words: Vec<u32>,
}

impl Paraphrases<'_> {
    /// A word's id in the table, or `None` (the table has never seen it).
    pub fn id(&self, w: &str) -> Option<u32> {
        self.store.vocab.get(w).copied()
    }

    /// Calls `found(start, phrase length, paraphrase)` for the paraphrases of the line's
    /// phrases: starts ascending, shorter phrases first, each phrase's in file order.
    pub fn phrases(&self, words: &[Option<u32>], mut found: impl FnMut(usize, usize, &[u32])) {
        let (mut phrase, mut paraphrase) = (Vec::new(), Vec::new());
        for start in 0..words.len() {
            let Some(first) = words[start] else {
                continue;
            };
            let Some((at, lens, longer)) = self.singles.get(&first) else {
                continue;
            };
            let mut at = *at;
            for &len in lens {
                found(start, 1, &self.single_words[at..at + len as usize]);
                at += len as usize;
            }
            if !longer {
                continue;
            }
            let mut h = ngram_step(NGRAM_SEED, first);
            phrase.clear();
            phrase.push(first);
            for len in 2..=self.store.max_phrase {
                let Some(Some(w)) = words.get(start + len - 1) else {
                    break;
                };
                h = ngram_step(h, *w);
                phrase.push(*w);
                let more = self.look_up(&phrase, h, &mut paraphrase, |p| found(start, len, p));
                if more != Some(true) {
                    break;
                }
            }
        }
    }

    /// Calls `found(paraphrase)` for the usable paraphrases of `phrase` (whose n-gram hash is
    /// `h`), in file order, building each in `paraphrase`; whether longer phrases continue it,
    /// or `None` when the table has neither the phrase nor a longer one that starts with it.
    fn look_up(
        &self,
        phrase: &[u32],
        h: u64,
        paraphrase: &mut Vec<u32>,
        mut found: impl FnMut(&[u32]),
    ) -> Option<bool> {
        let s = self.store;
        let wanted = |w: u16| {
            self.wanted
                .as_ref()
                .is_none_or(|v| v.get(w as usize) == Some(&true))
        };
        let run = s.run(h)?;
        let head = s.u32_at(s.runs_at + 4 * run).unwrap_or(0);
        for k in 1..=(head & !LONGER) as usize {
            let Some(at) = s.u32_at(s.runs_at + 4 * (run + k)) else {
                break;
            };
            let at = at as usize;
            let (Some(pl), Some(ql)) = (s.u16_at(at), s.u16_at(at + 1)) else {
                break;
            };
            let (pl, ql) = (pl as usize, ql as usize);
            let same = pl == phrase.len()
                && (0..pl).all(|i| s.u16_at(at + 2 + i).map(u32::from) == Some(phrase[i]));
            if !same {
                continue;
            }
            paraphrase.clear();
            let mut usable = true;
            for i in 0..ql {
                match s.u16_at(at + 2 + pl + i) {
                    Some(w) if wanted(w) => paraphrase.push(w as u32),
                    _ => usable = false,
                }
            }
            if usable {
                found(paraphrase);
            }
        }
        Some(head & LONGER != 0)
    }

    /// The length of the longest paraphrase.
    pub fn max_paraphrase_len(&self) -> usize {
        self.store.max_paraphrase
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "0.5\nthe door\nthe doorway\n\
                         0.4\nwalk\ngo\n\
                         0.3\nthe door\nthe exit\n\
                         0.2\nwalk\nstroll\n\
                         0.1\nthe door\nthe gate\n";

    fn store() -> ParaphraseStore {
        ParaphraseStore::from_data(Data::Owned(ParaphraseStore::build(TABLE).unwrap())).unwrap()
    }

    /// The paraphrases of the phrases at the start of `line`, as text.
    fn found(t: &Paraphrases, line: &str) -> Vec<String> {
        let ids: Vec<Option<u32>> = line.split(' ').map(|w| t.id(w)).collect();
        let mut out = Vec::new();
        t.phrases(&ids, |start, len, words| {
            if start > 0 {
                return;
            }
            let text: Vec<&str> = words
                .iter()
                .map(|&i| {
                    t.store
                        .vocab
                        .iter()
                        .find(|(_, v)| **v == i)
                        .unwrap()
                        .0
                        .as_str()
                })
                .collect();
            out.push(format!("{len}:{}", text.join(" ")));
        });
        out
    }

    #[test]
    fn a_corpus_table_keeps_file_order_and_only_entries_of_its_words() {
        let s = store();
        let all = s.table(None);
        assert_eq!(
            found(&all, "the door"),
            ["2:the doorway", "2:the exit", "2:the gate"]
        );
        assert_eq!(found(&all, "walk"), ["1:go", "1:stroll"]);
        // "doorway" and "stroll" are not in this corpus: their entries cannot match.
        let corpus = ["the", "door", "exit", "gate", "walk", "go"];
        let t = s.table(Some(&corpus));
        assert_eq!(found(&t, "the door"), ["2:the exit", "2:the gate"]);
        assert_eq!(found(&t, "walk"), ["1:go"]);
        assert!(found(&t, "door").is_empty());
    }

    #[test]
    fn synsets_come_from_the_word_its_irregular_base_or_a_suffix_rule() {
        let exceptions = "go\nwent gone\n";
        let synsets = "go\n3 1\nwalk\n2 7\nstair\n9\nwalk\n2 5\n";
        let s = Synonyms::parse(exceptions, synsets).unwrap();
        assert_eq!(s.all_synsets("go"), [1, 3]);
        assert_eq!(s.all_synsets("went"), [1, 3]);
        // Listed twice: the last entry counts. "walked" and "stairs" reach their bases by rule.
        assert_eq!(s.all_synsets("walk"), [2, 5]);
        assert_eq!(s.all_synsets("walked"), [2, 5]);
        assert_eq!(s.all_synsets("stairs"), [9]);
        assert!(s.all_synsets("door").is_empty());
    }

    #[test]
    fn a_damaged_synonym_table_is_refused() {
        let image = Synonyms::build("go\n3 1\nwalk\n2 7\n").unwrap();
        assert!(Synonyms::new("", Data::Owned(image.clone())).is_ok());
        for cut in [4, 11, 16, image.len() - 1] {
            let e = Synonyms::new("", Data::Owned(image[..cut].to_vec()));
            assert!(e.is_err(), "cut at {cut}");
        }
        let mut bad = image.clone();
        bad[12 + 4] = 0xff; // the second entry's offset
        assert!(Synonyms::new("", Data::Owned(bad)).is_err());
    }

    #[test]
    fn a_damaged_cache_is_refused() {
        let image = ParaphraseStore::build(TABLE).unwrap();
        for cut in [4, 20, image.len() - 1] {
            let e = ParaphraseStore::from_data(Data::Owned(image[..cut].to_vec()));
            assert!(e.is_err(), "cut at {cut}");
        }
        let mut other = image.clone();
        other[..8].copy_from_slice(b"VTIPARA3");
        assert!(ParaphraseStore::from_data(Data::Owned(other)).is_err());
    }
}
