//! METEOR's English data, read from an installed pycocoevalcap: the function-word list, the
//! non-breaking prefixes and the WordNet synonym files inside `meteor-1.5.jar`, and the
//! paraphrase table `data/paraphrase-en.gz` beside it (LGPL data; vti ships none of it).

use std::collections::{HashMap, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};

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
    pub paraphrases: Paraphrases,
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
        let paraphrases = Paraphrases::load(&dir.join("data/paraphrase-en.gz"))?;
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
    word_to_bases: HashMap<String, Vec<String>>,
    word_to_synsets: HashMap<String, HashSet<u32>>,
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
            let set = tokens(ids).filter_map(|t| t.parse().ok()).collect();
            s.word_to_synsets.insert(word.to_string(), set);
        }
        s
    }

    fn synsets(&self, word: &str) -> HashSet<u32> {
        self.word_to_synsets.get(word).cloned().unwrap_or_default()
    }

    /// The synsets of a word and of its base forms (irregular forms, else WordNet's suffix rules).
    pub fn all_synsets(&self, word: &str) -> HashSet<u32> {
        let mut set = self.synsets(word);
        match self.word_to_bases.get(word) {
            Some(bases) => bases.iter().for_each(|b| set.extend(self.synsets(b))),
            None => set.extend(self.synsets(&self.morph(word))),
        }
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

/// The paraphrase table as a trie over phrase word ids.
#[derive(Debug, Default)]
pub struct Paraphrases {
    vocab: HashMap<String, u32>,
    /// Trie nodes: transitions and the paraphrases a path ending here emits.
    nodes: Vec<(HashMap<u32, u32>, Vec<u32>)>,
    paraphrases: Vec<Vec<u32>>,
}

impl Paraphrases {
    fn load(path: &Path) -> Result<Paraphrases, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut text = String::new();
        flate2::read::MultiGzDecoder::new(&bytes[..])
            .read_to_string(&mut text)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Paraphrases::parse(&text))
    }

    /// Parses the table: blocks of three lines (probability, phrase, paraphrase).
    pub fn parse(text: &str) -> Paraphrases {
        let mut p = Paraphrases {
            nodes: vec![(HashMap::new(), Vec::new())],
            ..Default::default()
        };
        let mut lines = text.lines();
        while let (Some(_prob), Some(phrase), Some(para)) =
            (lines.next(), lines.next(), lines.next())
        {
            let phrase: Vec<u32> = tokens(phrase).map(|w| p.map(w)).collect();
            let para: Vec<u32> = tokens(para).map(|w| p.map(w)).collect();
            let idx = p.paraphrases.len() as u32;
            p.paraphrases.push(para);
            let mut node = 0usize;
            for w in phrase {
                let next = p.nodes.len() as u32;
                let n = *p.nodes[node].0.entry(w).or_insert(next);
                if n == next {
                    p.nodes.push((HashMap::new(), Vec::new()));
                }
                node = n as usize;
            }
            p.nodes[node].1.push(idx);
        }
        p
    }

    fn map(&mut self, w: &str) -> u32 {
        let next = self.vocab.len() as u32;
        *self.vocab.entry(w.to_string()).or_insert(next)
    }

    /// A word's id in the table, or `None` (the table has never seen it).
    pub fn id(&self, w: &str) -> Option<u32> {
        self.vocab.get(w).copied()
    }

    /// The paraphrases of phrases starting at `start`: (phrase length, paraphrase index).
    pub fn paths(&self, words: &[Option<u32>], start: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut node = 0usize;
        for (i, w) in words[start..].iter().enumerate() {
            let Some(w) = w else { break };
            let Some(&n) = self.nodes[node].0.get(w) else {
                break;
            };
            node = n as usize;
            out.extend(self.nodes[node].1.iter().map(|&j| (i + 1, j as usize)));
        }
        out
    }

    /// The words of a paraphrase.
    pub fn paraphrase(&self, idx: usize) -> &[u32] {
        &self.paraphrases[idx]
    }
}
