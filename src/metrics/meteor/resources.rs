//! METEOR's English data, read from an installed pycocoevalcap: the function-word list, the
//! non-breaking prefixes and the WordNet synonym files inside `meteor-1.5.jar`, and the
//! paraphrase table `data/paraphrase-en.gz` beside it (LGPL data; vti ships none of it).

use std::collections::{HashMap, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};

use super::align::{NGRAM_SEED, ngram_step};
use super::normalize::{Prefix, parse_prefixes};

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

/// Where METEOR's data can be found, or why it cannot.
pub fn locate(dir: Option<&Path>) -> Result<PathBuf, String> {
    let dir = match dir
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("VTI_METEOR_DATA").map(PathBuf::from))
    {
        Some(d) => d,
        None => find_pycocoevalcap().ok_or(
            "METEOR needs the data of the pycocoevalcap package (pip install pycocoevalcap), or \
             --meteor-data / VTI_METEOR_DATA naming its meteor/ folder",
        )?,
    };
    for f in ["meteor-1.5.jar", "data/paraphrase-en.gz"] {
        if !dir.join(f).is_file() {
            return Err(format!(
                "METEOR data incomplete: {} is missing",
                dir.join(f).display()
            ));
        }
    }
    Ok(dir)
}

/// The `meteor/` folder of a pycocoevalcap installed for `python3`, if any.
fn find_pycocoevalcap() -> Option<PathBuf> {
    let out = std::process::Command::new("python3")
        .args(["-c", "import importlib.util as u, os; s = u.find_spec('pycocoevalcap'); print(os.path.join(list(s.submodule_search_locations)[0], 'meteor'))"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let p = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    (out.status.success() && p.is_dir()).then_some(p)
}

fn jar_entry(jar: &mut zip::ZipArchive<std::fs::File>, name: &str) -> Result<String, String> {
    let mut f = jar
        .by_name(name)
        .map_err(|e| format!("meteor-1.5.jar has no {name}: {e}"))?;
    let mut s = String::new();
    f.read_to_string(&mut s)
        .map_err(|e| format!("cannot read {name} from meteor-1.5.jar: {e}"))?;
    Ok(s)
}

impl Resources {
    /// Loads everything from the `meteor/` folder of pycocoevalcap.
    pub fn load(dir: &Path) -> Result<Resources, String> {
        let jar_path = dir.join("meteor-1.5.jar");
        let file =
            std::fs::File::open(&jar_path).map_err(|e| format!("{}: {e}", jar_path.display()))?;
        let mut jar = zip::ZipArchive::new(file)
            .map_err(|e| format!("{}: not a jar: {e}", jar_path.display()))?;
        let function_words = jar_entry(&mut jar, "function/english.words")?
            .lines()
            .map(String::from)
            .collect();
        let prefixes = parse_prefixes(&jar_entry(&mut jar, "nonbreaking/english.prefixes")?);
        let synonyms = Synonyms::parse(
            &jar_entry(&mut jar, "synonym/english.exceptions")?,
            &jar_entry(&mut jar, "synonym/english.synsets")?,
        );
        let paraphrases = ParaphraseStore::load(&dir.join("data/paraphrase-en.gz"))?;
        Ok(Resources {
            function_words,
            prefixes,
            synonyms,
            paraphrases,
        })
    }
}

fn tokens(line: &str) -> impl Iterator<Item = &str> {
    line.split([' ', '\t', '\n', '\r', '\x0C'])
        .filter(|t| !t.is_empty())
}

/// WordNet synsets of words and of their base forms.
#[derive(Debug, Default)]
pub struct Synonyms {
    word_to_bases: rustc_hash::FxHashMap<String, Vec<String>>,
    word_to_synsets: rustc_hash::FxHashMap<String, Vec<u32>>,
}

const SUFFIXES: [&str; 20] = [
    "s", "ses", "xes", "zes", "ches", "shes", "men", "ies", "s", "ies", "es", "es", "ed", "ed",
    "ing", "ing", "er", "est", "er", "est",
];
const ENDINGS: [&str; 20] = [
    "", "s", "x", "z", "ch", "sh", "man", "y", "", "y", "e", "", "e", "", "e", "", "", "", "e", "e",
];

impl Synonyms {
    /// Parses the exceptions file (base, then its irregular forms, line by line) and the
    /// synsets file (word, then its synset ids).
    pub fn parse(exceptions: &str, synsets: &str) -> Synonyms {
        let mut s = Synonyms::default();
        let mut lines = exceptions.lines();
        while let (Some(base), Some(forms)) = (lines.next(), lines.next()) {
            for form in tokens(forms) {
                s.word_to_bases
                    .entry(form.to_string())
                    .or_default()
                    .push(base.to_string());
            }
        }
        let mut lines = synsets.lines();
        while let (Some(word), Some(ids)) = (lines.next(), lines.next()) {
            let ids = tokens(ids).filter_map(|t| t.parse().ok()).collect();
            s.word_to_synsets.insert(word.to_string(), ids);
        }
        s
    }

    fn synsets(&self, word: &str) -> &[u32] {
        self.word_to_synsets.get(word).map_or(&[], Vec::as_slice)
    }

    /// The synsets of a word and of its base forms (irregular forms, else WordNet's suffix
    /// rules), sorted and without repeats.
    pub fn all_synsets(&self, word: &str) -> Vec<u32> {
        let mut set = self.synsets(word).to_vec();
        match self.word_to_bases.get(word) {
            Some(bases) => bases
                .iter()
                .for_each(|b| set.extend_from_slice(self.synsets(b))),
            None => set.extend_from_slice(self.synsets(&self.morph(word))),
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
                if self.word_to_synsets.contains_key(&candidate) {
                    return candidate + end;
                }
            }
        }
        String::new()
    }
}

/// The paraphrase table in compact form: its vocabulary and, per entry, the word ids of a phrase
/// and of its paraphrase, in file order. Parsing the 272 MB text takes seconds, so the compact
/// form is cached on disk (in `$XDG_CACHE_HOME/vti`, else `~/.cache/vti`) after the first use.
#[derive(Debug, Default)]
pub struct ParaphraseStore {
    words: Vec<String>,
    vocab: HashMap<String, u32>,
    /// Entries as `[phrase length, paraphrase length, phrase ids…, paraphrase ids…]`, as
    /// little-endian 16-bit numbers from byte `start` on (16 bits suffice for the English table's
    /// 43,139 words). Kept as the bytes read from the cache, so loading is a single read.
    raw: Vec<u8>,
    start: usize,
}

impl ParaphraseStore {
    fn get(&self, i: usize) -> u16 {
        let o = self.start + 2 * i;
        u16::from_le_bytes([self.raw[o], self.raw[o + 1]])
    }

    fn len(&self) -> usize {
        (self.raw.len() - self.start) / 2
    }
}

const CACHE_MAGIC: &[u8; 8] = b"VTIPARA2";

/// The cache file for a table. It is named after the gzip file's size and trailer (the CRC-32
/// and length of the text), so every installed copy of the same table shares one cache.
fn cache_path(source: &Path) -> Option<PathBuf> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::File::open(source).ok()?;
    let len = f.seek(SeekFrom::End(-8)).ok()? + 8;
    let mut trailer = [0u8; 8];
    f.read_exact(&mut trailer).ok()?;
    let trailer: String = trailer.iter().map(|b| format!("{b:02x}")).collect();
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    Some(
        base.join("vti")
            .join(format!("paraphrase-en-v2-{len}-{trailer}.bin")),
    )
}

impl ParaphraseStore {
    /// Loads the table from `paraphrase-en.gz`, through the on-disk cache when possible.
    pub fn load(path: &Path) -> Result<ParaphraseStore, String> {
        let cache = cache_path(path);
        if let Some(store) = cache
            .as_deref()
            .and_then(|c| ParaphraseStore::read_cache(c).ok())
        {
            return Ok(store);
        }
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut text = Vec::new();
        flate2::read::MultiGzDecoder::new(&bytes[..])
            .read_to_end(&mut text)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let text =
            String::from_utf8(text).map_err(|_| format!("{}: not UTF-8 text", path.display()))?;
        let store =
            ParaphraseStore::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        if let Some(c) = cache {
            // A cache that cannot be written only costs time on the next run.
            let _ = store.write_cache(&c);
        }
        Ok(store)
    }

    /// Parses the table's text: blocks of three lines (probability, phrase, paraphrase).
    pub fn parse(text: &str) -> Result<ParaphraseStore, String> {
        let mut s = ParaphraseStore::default();
        let mut lines = text.lines();
        let id = |w: &str, s: &mut ParaphraseStore| -> Result<u16, String> {
            if let Some(&i) = s.vocab.get(w) {
                return Ok(i as u16);
            }
            let i = u16::try_from(s.words.len())
                .map_err(|_| "more than 65,536 distinct words in the paraphrase table")?;
            s.words.push(w.to_string());
            s.vocab.insert(w.to_string(), i as u32);
            Ok(i)
        };
        let mut data: Vec<u16> = Vec::new();
        while let (Some(_prob), Some(phrase), Some(para)) =
            (lines.next(), lines.next(), lines.next())
        {
            let p = tokens(phrase)
                .map(|w| id(w, &mut s))
                .collect::<Result<Vec<u16>, _>>()?;
            let q = tokens(para)
                .map(|w| id(w, &mut s))
                .collect::<Result<Vec<u16>, _>>()?;
            let too_long = || "a paraphrase of more than 65,535 words".to_string();
            data.push(u16::try_from(p.len()).map_err(|_| too_long())?);
            data.push(u16::try_from(q.len()).map_err(|_| too_long())?);
            data.extend(p);
            data.extend(q);
        }
        s.raw = data.iter().flat_map(|x| x.to_le_bytes()).collect();
        Ok(s)
    }

    fn write_cache(&self, path: &Path) -> std::io::Result<()> {
        let mut out = Vec::with_capacity(16 + self.raw.len() - self.start);
        out.extend_from_slice(CACHE_MAGIC);
        out.extend_from_slice(&(self.words.len() as u32).to_le_bytes());
        for w in &self.words {
            out.extend_from_slice(&(w.len() as u32).to_le_bytes());
            out.extend_from_slice(w.as_bytes());
        }
        out.extend_from_slice(&(self.len() as u64).to_le_bytes());
        out.extend_from_slice(&self.raw[self.start..]);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, out)?;
        std::fs::rename(&tmp, path)?;
        // Caches of other versions of the table (or of this format) are stale now.
        if let (Some(dir), Some(name)) = (path.parent(), path.file_name()) {
            for e in std::fs::read_dir(dir)?.flatten() {
                let other = e.file_name();
                if other != name && other.to_string_lossy().starts_with("paraphrase-en-") {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        Ok(())
    }

    fn read_cache(path: &Path) -> Result<ParaphraseStore, String> {
        let raw = std::fs::read(path).map_err(|e| e.to_string())?;
        let bad = || "corrupt paraphrase cache".to_string();
        let bytes = |pos: usize, n: usize| raw.get(pos..pos + n).ok_or_else(bad);
        let u32_at =
            |pos: usize| bytes(pos, 4).map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]));
        if bytes(0, 8)? != CACHE_MAGIC {
            return Err(bad());
        }
        let n = u32_at(8)? as usize;
        let mut pos = 12;
        let mut s = ParaphraseStore::default();
        for i in 0..n {
            let len = u32_at(pos)? as usize;
            let w = std::str::from_utf8(bytes(pos + 4, len)?)
                .map_err(|_| bad())?
                .to_string();
            pos += 4 + len;
            s.vocab.insert(w.clone(), i as u32);
            s.words.push(w);
        }
        let count = u64::from_le_bytes(bytes(pos, 8)?.try_into().map_err(|_| bad())?) as usize;
        let start = pos + 8;
        if raw.len() != start + count.checked_mul(2).ok_or_else(bad)? {
            return Err(bad());
        }
        s.raw = raw;
        s.start = start;
        Ok(s)
    }

    /// The matching table, keeping only entries whose words all satisfy `keep` (for a corpus,
    /// the words that occur in it: no other entry can match), or all entries.
    pub fn table(&self, keep: Option<&dyn Fn(&str) -> bool>) -> Paraphrases<'_> {
        let wanted: Option<Vec<bool>> = keep.map(|k| self.words.iter().map(|w| k(w)).collect());
        let mut t = Paraphrases {
            vocab: &self.vocab,
            phrases: Default::default(),
            paraphrases: Vec::new(),
            max_len: 0,
            max_paraphrase_len: 0,
            prefixes: Default::default(),
        };
        let (mut i, n) = (0, self.len());
        while i + 1 < n {
            let (pl, ql) = (self.get(i) as usize, self.get(i + 1) as usize);
            let (p, q) = (i + 2..i + 2 + pl, i + 2 + pl..i + 2 + pl + ql);
            i += 2 + pl + ql;
            if i > n {
                break;
            }
            if wanted
                .as_ref()
                .is_some_and(|w| !p.clone().chain(q.clone()).all(|x| w[self.get(x) as usize]))
            {
                continue;
            }
            let idx = t.paraphrases.len() as u32;
            let words: Box<[u32]> = q.map(|x| self.get(x) as u32).collect();
            let hash = words.iter().fold(NGRAM_SEED, |h, &w| ngram_step(h, w));
            t.max_paraphrase_len = t.max_paraphrase_len.max(words.len());
            t.paraphrases.push((words, hash));
            t.max_len = t.max_len.max(pl);
            let phrase: Box<[u32]> = p.map(|x| self.get(x) as u32).collect();
            for k in 1..phrase.len() {
                if !t.prefixes.contains(&phrase[..k]) {
                    t.prefixes.insert(phrase[..k].into());
                }
            }
            t.phrases.entry(phrase).or_default().push(idx);
        }
        t
    }
}

/// A paraphrase table ready for matching: phrase → paraphrases, in file order.
#[derive(Debug)]
pub struct Paraphrases<'a> {
    vocab: &'a HashMap<String, u32>,
    phrases: rustc_hash::FxHashMap<Box<[u32]>, Vec<u32>>,
    /// Paraphrases with their n-gram hashes ([`ngram_step`]).
    paraphrases: Vec<(Box<[u32]>, u64)>,
    max_len: usize,
    max_paraphrase_len: usize,
    /// Proper prefixes of the phrases: a walk along a line stops where none continues, as
    /// METEOR's trie walk does.
    prefixes: rustc_hash::FxHashSet<Box<[u32]>>,
}

impl Paraphrases<'_> {
    /// A word's id in the table, or `None` (the table has never seen it).
    pub fn id(&self, w: &str) -> Option<u32> {
        self.vocab.get(w).copied()
    }

    /// Calls `found(phrase length, paraphrase index)` for the paraphrases of the phrases that
    /// start at `start`, shortest phrases first.
    pub fn phrases_at(
        &self,
        words: &[Option<u32>],
        start: usize,
        mut found: impl FnMut(usize, usize),
    ) {
        let mut phrase = Vec::with_capacity(self.max_len);
        for w in words[start..].iter().take(self.max_len) {
            let Some(w) = w else { break };
            phrase.push(*w);
            if let Some(list) = self.phrases.get(phrase.as_slice()) {
                list.iter().for_each(|&j| found(phrase.len(), j as usize));
            }
            if !self.prefixes.contains(phrase.as_slice()) {
                break;
            }
        }
    }

    /// The words of a paraphrase, and their n-gram hash.
    pub fn paraphrase(&self, idx: usize) -> (&[u32], u64) {
        let (words, hash) = &self.paraphrases[idx];
        (words, *hash)
    }

    /// The length of the longest paraphrase.
    pub fn max_paraphrase_len(&self) -> usize {
        self.max_paraphrase_len
    }
}
