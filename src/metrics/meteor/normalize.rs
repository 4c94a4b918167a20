//! METEOR 1.5's `-norm` text normalisation for English (punctuation kept), as its `Normalizer`
//! does it: a fixed sequence of regular-expression rewrites, then dots split off words unless
//! the word is a known non-breaking prefix.
//!
//! Java's `\s`, `\p{Digit}` and `\p{Lower}` are ASCII-only; the classes below say so explicitly.

use std::collections::HashMap;
use std::sync::OnceLock;

use regex::Regex;

const ALPHA: &str = "A-Za-z\u{160}\u{17D}\u{161}\u{17E}\u{178}\u{C0}-\u{D6}\u{D8}-\u{F6}\u{F8}-\u{17E}\u{400}-\u{4FF}\u{500}-\u{527}\u{A640}-\u{A66E}\u{A67E}-\u{A697}\u{1D00}-\u{1D7F}";
const JAVA_SPACE: &str = r" \t\n\x0B\x0C\r";

/// How a non-breaking prefix may keep its dot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prefix {
    /// Always.
    Any,
    /// Only before a number.
    NumericOnly,
}

/// Parses a `nonbreaking/<language>.prefixes` file.
pub fn parse_prefixes(text: &str) -> HashMap<String, Prefix> {
    let mut out = HashMap::new();
    for line in text.lines() {
        let mut tok = line
            .split([' ', '\t', '\n', '\r', '\x0C'])
            .filter(|t| !t.is_empty());
        let Some(pre) = tok.next() else { continue };
        if pre.starts_with('#') {
            continue;
        }
        let kind = if tok.next() == Some("#NUMERIC_ONLY#") {
            Prefix::NumericOnly
        } else {
            Prefix::Any
        };
        out.insert(pre.to_string(), kind);
    }
    out
}

struct Patterns {
    sep_other: Regex,
    multi_dot: Regex,
    multi_dot2: Regex,
    comma: Regex,
    comma2: Regex,
    comma3: Regex,
    quote: Regex,
    quote2: Regex,
    rm_dash: Regex,
    cont: [Regex; 5],
    has_alpha: Regex,
    white: Regex,
}

fn patterns() -> &'static Patterns {
    static P: OnceLock<Patterns> = OnceLock::new();
    P.get_or_init(|| {
        let re = |s: String| {
            Regex::new(&s).unwrap_or_else(|e| unreachable!("fixed METEOR pattern: {e}"))
        };
        let alnum = format!("0-9{ALPHA}");
        Patterns {
            sep_other: re(format!("([^{alnum}{JAVA_SPACE}.'`,\\-\u{2018}\u{2019}])")),
            multi_dot: re(r"\.([.]+)".into()),
            multi_dot2: re(r"DOTMULTI\.([^.])".into()),
            comma: re(r"([^0-9])[,]([^0-9])".into()),
            comma2: re(r"([0-9])[,]([^0-9])".into()),
            comma3: re(r"([^0-9])[,]([0-9])".into()),
            quote: re("([`\u{2018}\u{2019}])".into()),
            quote2: re("([\u{201C}\u{201D}]|'')".into()),
            rm_dash: re(format!(r"([{alnum}.])[\-]([{alnum}])")),
            cont: [
                re(format!("([^{ALPHA}])[']([^{ALPHA}])")),
                re(format!("([^{ALPHA}0-9])[']([{ALPHA}])")),
                re(format!("([{ALPHA}])[']([^{ALPHA}])")),
                re(format!("([{ALPHA}])[']([{ALPHA}])")),
                re(r"([0-9])[']([s])".into()),
            ],
            has_alpha: re(format!("[{ALPHA}]")),
            white: re("[ \u{A0}\u{2000}-\u{200A}\u{202F}\u{3000}\u{205F}]+".into()),
        }
    })
}

/// Java's `String.trim()`: strips characters up to U+0020 from both ends.
fn java_trim(s: &str) -> &str {
    s.trim_matches(|c: char| c <= ' ')
}

/// Normalises one line as `Normalizer.normalizeLine(line, LANG_EN, keepPunctuation = true)`.
pub fn normalize(line: &str, prefixes: &HashMap<String, Prefix>) -> String {
    // Lower-case letters, digits and spaces are left alone by every rewrite below (and cannot
    // spell the DOTMULTI placeholder): only the spacing changes. Tokenised text is mostly that.
    if line
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b' ')
    {
        return line
            .split(' ')
            .filter(|t| !t.is_empty())
            .collect::<Vec<_>>()
            .join(" ");
    }
    let p = patterns();
    let mut w = format!(" {line} ");
    // Each rewrite runs only where it can match: a rule needs its literal character, and the
    // first one a character outside letters, digits, spaces and . ' ` , -.
    let rewrite = |w: &mut String, re: &Regex, with: &str| {
        if let std::borrow::Cow::Owned(s) = re.replace_all(w, with) {
            *w = s;
        }
    };
    let plain = |c: char| c.is_ascii_alphanumeric() || " .'`,-".contains(c);
    if !w.chars().all(plain) {
        rewrite(&mut w, &p.sep_other, " $1 ");
    }
    if w.contains("..") {
        rewrite(&mut w, &p.multi_dot, " DOTMULTI$1");
    }
    while w.contains("DOTMULTI.") {
        rewrite(&mut w, &p.multi_dot2, "DOTDOTMULTI $1");
        w = w.replace("DOTMULTI.", "DOTDOTMULTI");
    }
    if w.contains(',') {
        rewrite(&mut w, &p.comma, "$1 , $2");
        rewrite(&mut w, &p.comma2, "$1 , $2");
        rewrite(&mut w, &p.comma3, "$1 , $2");
    }
    if w.contains(['`', '\u{2018}', '\u{2019}']) {
        rewrite(&mut w, &p.quote, "'");
    }
    if w.contains(['\u{201C}', '\u{201D}']) || w.contains("''") {
        rewrite(&mut w, &p.quote2, " \" ");
    }
    w = w.replace('\u{2013}', "-").replace("--", "-");
    if w.contains('-') {
        rewrite(&mut w, &p.rm_dash, "$1 $2");
    }
    if w.contains('\'') {
        rewrite(&mut w, &p.cont[0], "$1 ' $2");
        rewrite(&mut w, &p.cont[1], "$1 ' $2");
        rewrite(&mut w, &p.cont[2], "$1 ' $2");
        rewrite(&mut w, &p.cont[3], "$1 '$2");
    }
    if w.contains("'s") {
        rewrite(&mut w, &p.cont[4], "$1 '$2");
    }

    let words: Vec<&str> = w
        .split([' ', '\t', '\n', '\r', '\x0C'])
        .filter(|t| !t.is_empty())
        .collect();
    let mut sb = String::new();
    for (i, word) in words.iter().enumerate() {
        let next = words.get(i + 1);
        if word.chars().count() > 1 && word.ends_with('.') {
            let pre = &word[..word.len() - 1];
            let kind = prefixes.get(pre);
            if pre.contains('.') && p.has_alpha.is_match(pre) {
                sb.push_str(&word.replace('.', ""));
            } else if kind == Some(&Prefix::Any)
                || next.is_some_and(|n| n.starts_with(|c: char| c.is_ascii_lowercase()))
                || (kind == Some(&Prefix::NumericOnly)
                    && next.is_some_and(|n| n.starts_with(|c: char| c.is_ascii_digit())))
            {
                // A non-breaking prefix (or one followed by lower case): the dot stays.
                sb.push_str(word);
            } else {
                sb.push_str(pre);
                sb.push_str(" .");
            }
        } else {
            sb.push_str(word);
        }
        sb.push(' ');
    }
    let mut w = sb;
    while w.contains("DOTDOTMULTI") {
        w = w.replace("DOTDOTMULTI", "DOTMULTI.");
    }
    w = w.replace("DOTMULTI", ".");
    let w = p.white.replace_all(&w, " ");
    java_trim(&w).to_string()
}
