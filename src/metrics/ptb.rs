//! The PTB tokenizer of the coco-caption toolkit, natively.
//!
//! The toolkit runs Stanford CoreNLP 3.4.1's `PTBTokenizer -preserveLines -lowerCase` over all
//! captions joined by newlines, then drops punctuation tokens. CoreNLP's tokenizer is a JFlex
//! lexer; this module re-expresses its token grammar (default options of that version: PTB3
//! escaping, no americanisation, assimilations split) as regular expressions and applies JFlex's
//! rule: at each point the rule with the longest match wins, counting trailing context, and the
//! earliest rule breaks ties. The lexer is `%caseless`, which in JFlex makes literal text match
//! either case but leaves character classes exact; the patterns below follow that with `(?i:…)`
//! around literals only.
//!
//! All rules are matched at once by one lazy multi-pattern DFA that reports every pattern's
//! matches (`MatchKind::All`) in a single pass over the text ahead.

use std::borrow::Cow;
use std::sync::OnceLock;

use regex_automata::hybrid::LazyStateID;
use regex_automata::hybrid::dfa::{Cache, DFA};
use regex_automata::util::syntax;
use regex_automata::{Anchored, Input, MatchKind};

/// Tokens that the toolkit removes after tokenising.
pub const PUNCTUATION: [&str; 17] = [
    "''", "'", "``", "`", "-LRB-", "-RRB-", "-LCB-", "-RCB-", ".", "?", "!", ",", ":", "-", "--",
    "...", ";",
];

/// What a rule does with the text it matched.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Action {
    /// The text is the token.
    Keep,
    /// The token is the text without its last n characters, which are scanned again.
    PushBack(usize),
    /// The token is the text, and its final character is also scanned again (an abbreviation
    /// that ends a sentence yields its own period as well).
    AlsoRescanLast,
    /// Acronym before a sentence-initial word: two-character ones ("I.") lose their period.
    Acronym,
    /// Replaced by a fixed string.
    Fixed(&'static str),
    /// Soft hyphens removed.
    Word,
    /// `&amp;` becomes `&`.
    Amp,
    /// LaTeX-style quotes; the flag says whether an ASCII quote is probably opening.
    Quote(bool),
    /// Spaces inside the token become no-break spaces.
    NoBreak,
    /// Parentheses inside the token become -LRB- / -RRB- (and spaces no-break spaces).
    Parens,
    /// Cent, pound and other currency signs.
    Currency,
    /// Vulgar fraction characters become "1/2" etc.
    Fraction,
    /// Three or four hyphens make a dash.
    Hyphens,
    /// Skipped (spaces, control characters, untokenizable characters).
    Skip,
    /// A line break.
    Newline,
}

/// One lexer rule: a pattern, an optional trailing context, an action.
struct Rule {
    pattern: String,
    context: Option<String>,
    action: Action,
}

struct Lexer {
    dfa: DFA,
    /// For each DFA pattern id: (rule index, whether it is the rule's pattern with its context).
    ids: Vec<(usize, bool)>,
    /// Anchored whole-string matchers of each rule's trailing context.
    contexts: Vec<Option<regex::Regex>>,
    actions: Vec<Action>,
    /// Scanners of earlier calls, to reuse.
    scanners: std::sync::Mutex<Vec<Scanner>>,
}

const LETTER_EXTRA: &str = r"\x{AD}\x{237}-\x{24F}\x{2C2}-\x{2C5}\x{2D2}-\x{2DF}\x{2E5}-\x{2FF}\x{300}-\x{36F}\x{370}-\x{37D}\x{384}\x{385}\x{3CF}\x{3F6}\x{3FC}-\x{3FF}\x{483}-\x{487}\x{4CF}\x{4F6}-\x{4FF}\x{510}-\x{525}\x{55A}-\x{55F}\x{591}-\x{5BD}\x{5BF}\x{5C1}\x{5C2}\x{5C4}\x{5C5}\x{5C7}\x{615}-\x{61A}\x{63B}-\x{63F}\x{64B}-\x{65E}\x{670}\x{6D6}-\x{6EF}\x{6FA}-\x{6FF}\x{70F}\x{711}\x{730}-\x{74F}\x{750}-\x{77F}\x{7A6}-\x{7B1}\x{7CA}-\x{7F5}\x{7FA}\x{900}-\x{903}\x{93C}\x{93E}-\x{94E}\x{951}-\x{955}\x{962}-\x{963}\x{981}-\x{983}\x{9BC}-\x{9C4}\x{9C7}\x{9C8}\x{9CB}-\x{9CD}\x{9D7}\x{9E2}\x{9E3}\x{A01}-\x{A03}\x{A3C}\x{A3E}-\x{A4F}\x{A81}-\x{A83}\x{ABC}-\x{ACF}\x{B82}\x{BBE}-\x{BC2}\x{BC6}-\x{BC8}\x{BCA}-\x{BCD}\x{C01}-\x{C03}\x{C3E}-\x{C56}\x{D3E}-\x{D44}\x{D46}-\x{D48}\x{E30}-\x{E3A}\x{E47}-\x{E4E}\x{EB1}-\x{EBC}\x{EC8}-\x{ECD}";
const MISC_SYMBOL: &str = r"+%&~\^|\\¦\x{A7}¨\x{A9}\x{AC}\x{AE}¯\x{B0}-\x{B3}\x{B4}-\x{BA}\x{D7}\x{F7}\x{387}\x{5BE}\x{5C0}\x{5C3}\x{5C6}\x{5F3}\x{5F4}\x{600}-\x{603}\x{606}-\x{60A}\x{60C}\x{614}\x{61B}\x{61E}\x{66A}\x{66D}\x{703}-\x{70D}\x{7F6}\x{7F7}\x{7F8}\x{964}\x{965}\x{E4F}\x{1FBD}\x{2016}\x{2017}\x{2020}-\x{2023}\x{2030}-\x{2038}\x{203B}\x{203E}-\x{2042}\x{2044}\x{207A}-\x{207F}\x{208A}-\x{208E}\x{2100}-\x{214F}\x{2190}-\x{21FF}\x{2200}-\x{2BFF}\x{3012}\x{30FB}\x{FF01}-\x{FF0F}\x{FF1A}-\x{FF20}\x{FF3B}-\x{FF40}\x{FF5B}-\x{FF65}\x{FF65}";

/// The grammar's named sub-expressions, expanded in order (later ones may use earlier ones).
fn macros() -> Vec<(&'static str, String)> {
    let defs: Vec<(&str, &str)> = vec![
        ("SPLET", r"&[aeiouAEIOU](?i:acute|grave|uml);"),
        ("LETTER", r"(?:\p{L}|{SPLET}|[{LETTER_EXTRA}])"),
        ("SPACE", r"[ \t\x{A0}\x{2000}-\x{200A}\x{3000}]"),
        (
            "NEWLINE",
            r"(?:\r|\r?\n|\x{2028}|\x{2029}|\x{0B}|\x{0C}|\x{85})",
        ),
        ("SPACENL", r"(?:{SPACE}|{NEWLINE})"),
        ("SPACENLS", r"{SPACENL}+"),
        (
            "SGML",
            r#"<(?:[!?][A-Za-z\-][^>\r\n]*|[A-Za-z][A-Za-z0-9_:.\-]*(?:[ ]+(?:[A-Za-z][A-Za-z0-9_:.\-]*|[A-Za-z][A-Za-z0-9_:.\-]*[ ]*=[ ]*(?:'[^']*'|"[^"]*")))*[ ]*/?|/[A-Za-z][A-Za-z0-9_:.\-]*)[ ]*>"#,
        ),
        ("SENTEND", r"{SPACENL}(?:{SPACENL}|\p{Lu}|{SGML})"),
        ("DIGIT", r"(?:\p{Nd}|[\x{7C0}-\x{7C9}])"),
        ("DATE", r"{DIGIT}{1,2}[\-/]{DIGIT}{1,2}[\-/]{DIGIT}{2,4}"),
        (
            "NUM",
            r"(?:{DIGIT}+|{DIGIT}*(?:[.:,\x{AD}\x{66B}\x{66C}]{DIGIT}+)+)",
        ),
        ("NUMBER", r"[\-+]?{NUM}"),
        (
            "SUBSUPNUM",
            r"[\x{207A}\x{207B}\x{208A}\x{208B}]?(?:[\x{2070}\x{B9}\x{B2}\x{B3}\x{2074}-\x{2079}]+|[\x{2080}-\x{2089}]+)",
        ),
        (
            "FRAC",
            r"(?:{DIGIT}{1,4}[\- \x{A0}])?{DIGIT}{1,4}(?:\\?/|\x{2044}){DIGIT}{1,4}",
        ),
        ("FRAC2", r"[\x{BC}\x{BD}\x{BE}\x{2153}-\x{215E}]"),
        ("DOLSIGN", r"(?:[A-Z]*\$|#)"),
        (
            "DOLSIGN2",
            r"[\x{A2}\x{A3}\x{A4}\x{A5}\x{80}\x{20A0}\x{20AC}\x{60B}\x{E3F}\x{20A4}\x{FFE0}\x{FFE1}\x{FFE5}\x{FFE6}]",
        ),
        (
            "WORD",
            r"{LETTER}(?:{LETTER}|{DIGIT})*(?:[.!?]{LETTER}(?:{LETTER}|{DIGIT})*)*",
        ),
        (
            "FILENAME_EXT",
            r"(?i:bat|bmp|c|class|cgi|cpp|dll|doc|docx|exe|gif|gz|h|htm|html|jar|java|jpeg|jpg|mov|mp3|pdf|php|pl|png|ppt|ps|py|sql|tar|txt|wav|x|xml|zip)",
        ),
        (
            "FILENAME",
            r"(?:{LETTER}|{DIGIT})+(?:[.](?:{LETTER}|{DIGIT})+)*(?:[.]{FILENAME_EXT})",
        ),
        ("APOS", r"(?:['\x{92}\x{2019}]|&(?i:apos);)"),
        ("APOSETCETERA", r"(?:{APOS}|[`\x{91}\x{2018}\x{201B}])"),
        ("HYPHEN", r"[\-_\x{58A}\x{2010}\x{2011}]"),
        (
            "THING",
            r"(?:[dDoOlL]{APOSETCETERA}(?:\p{L}|\p{Nd}))?(?:\p{L}|\p{Nd})+(?:{HYPHEN}(?:[dDoOlL]{APOSETCETERA}(?:\p{L}|\p{Nd}))?(?:\p{L}|\p{Nd})+)*",
        ),
        ("SPAMP", r"&(?i:amp);"),
        ("THINGA", r"[A-Z]+(?:(?:[+&]|{SPAMP})[A-Z]+)+"),
        (
            "THING3",
            r"[A-Za-z0-9]+(?:-[A-Za-z]+){0,2}(?:\\?/[A-Za-z0-9]+(?:-[A-Za-z]+){0,2}){1,2}",
        ),
        (
            "ACRO2",
            r"(?:[A-Za-z](?:\.[A-Za-z])+|(?i:(?:canada|sino|korean|eu|japan|non)-u\.s|u\.s\.-(?:u\.k|u\.s\.s\.r)))",
        ),
        (
            "HTHING",
            r"[A-Za-z0-9][A-Za-z0-9.,\x{AD}]*(?:-(?:[A-Za-z0-9\x{AD}]+|{ACRO2}\.))+",
        ),
        ("REDAUX", r"{APOS}(?:[msdMSD]|(?i:re|ve|ll))"),
        ("SWORD", r"[A-Za-z\x{AD}]*[A-MO-Za-mo-z]\x{AD}*"),
        ("SREDAUX", r"(?i:n){APOSETCETERA}(?i:t)"),
        (
            "APOWORD",
            r"(?:{APOS}(?i:n){APOS}?|[lLdDjJ]{APOS}|(?i:dunkin){APOS}|(?i:somethin){APOS}|(?i:ol){APOS}|{APOS}(?i:em)|[A-HJ-XZn]{APOSETCETERA}\p{L}{2}\p{L}*|{APOS}[2-9](?i:0s)|{APOS}(?i:till?)|\p{L}\p{L}*[aeiouyAEIOUY]{APOSETCETERA}[aeiouA-Z]\p{L}*|{APOS}(?i:cause)|(?i:cont'd)\.?|(?i:'twas)|(?i:nor'easter)|(?i:c'mon)|(?i:e'er)|(?i:s'mores)|(?i:ev'ry)|(?i:li'l)|(?i:nat'l)|(?i:o){APOSETCETERA}(?i:o))",
        ),
        ("APOWORD2", r"(?i:y){APOS}"),
        (
            "FULLURL",
            r#"(?i:https?)://[^ \t\n\f\r"<>|(){}]+[^ \t\n\f\r"<>|.!?(){},\-]"#,
        ),
        // The class `,-_` of the original is a range (',' to '_'), kept as such.
        (
            "LIKELYURL",
            r#"(?:(?:(?i:www)\.(?:[^ \t\n\f\r"<>|.!?(){},]+\.)+[a-zA-Z]{2,4})|(?:(?:[^ \t\n\f\r"`'<>|.!?(){}\x{2C}-\x{5F}$]+\.)+(?i:com|net|org|edu)))(?:/[^ \t\n\f\r"<>|()]+[^ \t\n\f\r"<>|.!?(){},\-])?"#,
        ),
        (
            "EMAIL",
            r#"(?:&(?i:lt);|<)?[a-zA-Z0-9][^ \t\n\f\r"<>|()\x{A0}{}]*@(?:[^ \t\n\f\r"<>|(){}.\x{A0}]+\.)*(?:[^ \t\n\f\r"<>|(){}.\x{A0}]+)(?:&(?i:gt);|>)?"#,
        ),
        ("TWITTER", r"(?:@[a-zA-Z_][a-zA-Z_0-9]*|#{LETTER}+)"),
        (
            "ABMONTH",
            r"(?i:jan|feb|mar|apr|jun|jul|aug|sep|sept|oct|nov|dec)",
        ),
        ("ABDAYS", r"(?i:mon|tue|tues|wed|thu|thurs|fri)"),
        (
            "ABSTATE",
            r"(?:(?i:ala|ariz)|[A](?i:z)|[A](?i:rk)|(?i:calif|colo|conn|ct|dak)|[D](?i:el)|(?i:fla|ga)|[I](?i:ll)|(?i:ind|kans?|ky)|[L](?i:a)|[M](?i:ass)|(?i:md|mich|minn)|[M](?i:iss)|(?i:mo|mont|neb|nev|okla)|[O](?i:re)|[P](?i:a)|(?i:penn|tenn)|[T](?i:ex)|(?i:va|vt)|[W](?i:ash)|(?i:wisc?|wyo))",
        ),
        (
            "ABCOMP",
            r"(?:(?i:inc|cos?|corp)|(?i:pp?t)[ye](?i:s)?|(?i:ltd|plc|rt|bancorp|bhd|assn|univ|intl|sys))",
        ),
        ("ABNUM", r"(?i:tel|est|ext|sq)"),
        ("ABPTIT", r"(?i:jr|sr|bros|(?:ed|ph)\.d|blvd|rd|esq)"),
        (
            "ABBREV1",
            r"(?:{ABMONTH}|{ABDAYS}|{ABSTATE}|{ABCOMP}|{ABNUM}|{ABPTIT}|(?i:etc|al|seq|bldg))\.",
        ),
        (
            "ACRO",
            r"(?:[A-Za-z](?:\.[A-Za-z])*|(?i:(?:canada|sino|korean|eu|japan|non)-u\.s|u\.s\.-(?:u\.k|u\.s\.s\.r)))",
        ),
        (
            "ABTITLE",
            r"(?:(?i:mr|mrs|ms)|[M](?i:iss)|(?i:drs?|profs?|sens?|reps?|attys?|lt|col|gen|messrs|govs?|adm|rev|maj|sgt|cpl|pvt|capt|ste?|ave|pres|lieut|hon|brig|co?mdr|pfc|spc|supts?|det|mt|ft|adj|adv|asst|assoc|ens|insp|mlle|mme|msgr|sfc))",
        ),
        (
            "ABCOMP2",
            r"(?:(?i:invt|elec|natl)|(?i:m)[ft](?i:g)|(?i:dept))",
        ),
        (
            "ABBREV4",
            r"(?:{ABTITLE}|(?i:vs|alex|wm|jos|cie|a\.k\.a|cf|treas|ph)|{ACRO}|{ABCOMP2})",
        ),
        ("ABBREV2", r"{ABBREV4}\."),
        ("ACRONYM", r"{ACRO}\."),
        ("ABBREV3", r"(?i:ca|figs?|prop|nos?|art|bldg|prop|pp|op)\."),
        (
            "PHONE",
            r"(?:(?:\([0-9]{2,3}\)[ \x{A0}]?|(?:\+\+?)?(?:[0-9]{2,4}[\- \x{A0}])?[0-9]{2,4}[\- \x{A0}])[0-9]{3,4}[\- \x{A0}]?[0-9]{3,5}|(?:(?:\+\+?)?[0-9]{2,4}\.)?[0-9]{2,4}\.[0-9]{3,4}\.[0-9]{3,5})",
        ),
        (
            "LDOTS",
            r"(?:\.{3,5}|(?:\.[ \x{A0}]){2,4}\.|[\x{85}\x{2026}])",
        ),
        ("INSENTP", r"[,;:\x{3001}]"),
        (
            "QUOTES",
            r"(?:{APOS}|''|[`\x{2018}\x{2019}\x{201A}\x{201B}\x{201C}\x{201D}\x{91}\x{92}\x{93}\x{94}\x{201E}\x{201F}\x{2039}\x{203A}\x{AB}\x{BB}]{1,2})",
        ),
        ("DBLQUOT", r#"(?:"|&(?i:quot);)"#),
        (
            "TBSPEC",
            r"(?:-(?i:rrb|lrb|rcb|lcb|rsb|lsb)-|(?i:c\.d\.s)|(?i:pro)-|(?i:anti)-|(?i:s)(?:&|&(?i:amp);)(?i:p)-500|(?i:s)(?:&|&(?i:amp);)(?i:ls)|(?i:cap){APOS}(?i:n)|(?i:c){APOS}(?i:est))",
        ),
        ("TBSPEC2", r"{APOS}[0-9][0-9]"),
        ("SMILEY", r"[<>]?[:;=][\-o*']?[()DPdpO\\{@|\[\]]"),
        (
            "ASIANSMILEY",
            r"(?:[\^x=~<>]\.\[\^(?i:x)=~<>\]|[\-\^x=~<>']_[\-\^x=~<>']|\([\-\^x=~<>'][_.]?[\-\^x=~<>']\)|\([\^x=~<>']-[\^x=~<>'`]\))",
        ),
        ("MISCSYMBOL", r"[{MISC_SYMBOL}]"),
        (
            "ACRONYM_NEXT",
            r"(?:[A](?i:bout)|[A](?i:ccording)|[A](?i:dditionally)|[A](?i:fter)|[A](?i:n)|[A]|[A](?i:s)|[A](?i:t)|[B](?i:ut)|[E](?i:arlier)|[H](?i:e)|[H](?i:er)|[H](?i:ere)|[H](?i:owever)|[I](?i:f)|[I](?i:n)|[I](?i:t)|[L](?i:ast)|[M](?i:any)|[M](?i:ore)|[M](?i:r)\.|[M](?i:s)\.|[N](?i:ow)|[O](?i:nce)|[O](?i:ne)|[O](?i:ther)|[O](?i:ur)|[S](?i:he)|[S](?i:ince)|[S](?i:o)|[S](?i:ome)|[S](?i:uch)|[T](?i:hat)|[T](?i:he)|[T](?i:heir)|[T](?i:hen)|[T](?i:here)|[T](?i:hese)|[T](?i:hey)|[T](?i:his)|[W](?i:e)|[W](?i:hen)|[W](?i:hile)|[W](?i:hat)|[Y](?i:et)|[Y](?i:ou)|{SGML})",
        ),
    ];
    let mut out: Vec<(&'static str, String)> = Vec::new();
    for (name, body) in defs {
        let mut s = body
            .replace("{LETTER_EXTRA}", LETTER_EXTRA)
            .replace("{MISC_SYMBOL}", MISC_SYMBOL);
        for (m, v) in &out {
            s = s.replace(&format!("{{{m}}}"), v);
        }
        out.push((name, s));
    }
    out
}

fn rules() -> Vec<Rule> {
    use Action::*;
    let m = macros();
    let x = |s: &str| -> String {
        let mut s = s.to_string();
        for (name, v) in m.iter().rev() {
            s = s.replace(&format!("{{{name}}}"), v);
        }
        s
    };
    let r = |p: &str, a: Action| Rule {
        pattern: x(p),
        context: None,
        action: a,
    };
    let t = |p: &str, c: &str, a: Action| Rule {
        pattern: x(p),
        context: Some(x(c)),
        action: a,
    };
    vec![
        r(r"(?i:c)[+][+]", Keep),
        r(r"(?i:c|f)#", Keep),
        r(r"(?i:cannot)", PushBack(3)),
        r(r"(?i:'twas)", PushBack(3)),
        r(r"(?i:'tis)", PushBack(2)),
        r(r"(?i:gonna|gotta|lemme|gimme|wanna)", PushBack(2)),
        r(r"{SGML}", NoBreak),
        r(
            r"&(?i:md|mdash|ndash);|[\x{96}\x{97}\x{2013}\x{2014}\x{2015}]",
            Fixed("--"),
        ),
        r(r"{SPAMP}", Amp),
        r(r"&(?:(?i:ht|tl|ur|lr|qc|ql|qr|odq|cdq)|#[0-9]+);", Keep),
        t(r"{WORD}", r"{REDAUX}", Word),
        t(r"{SWORD}", r"{SREDAUX}", Word),
        r(r"{WORD}", Word),
        r(r"{APOWORD}", Keep),
        t(r"{APOWORD2}", r"\p{L}", Keep),
        r(r"{FULLURL}", Keep),
        r(r"{LIKELYURL}", Keep),
        r(r"{EMAIL}", Keep),
        r(r"{TWITTER}", Keep),
        t(r"{REDAUX}", r"[^A-Za-z]", Quote(false)),
        t(r"{SREDAUX}", r"[^A-Za-z]", Quote(false)),
        r(r"{DATE}", Keep),
        r(r"{NUMBER}", Word),
        r(r"{SUBSUPNUM}", Keep),
        r(r"{FRAC}", NoBreak),
        r(r"{FRAC2}", Fraction),
        r(r"{TBSPEC}", Amp),
        r(r"{THING3}", Keep),
        r(r"{DOLSIGN}", Keep),
        r(r"{DOLSIGN2}", Currency),
        t(r"{ACRONYM}", r"{SPACENLS}{ACRONYM_NEXT}{SPACENL}", Acronym),
        t(r"{ABBREV3}", r"{SPACENL}?\p{Nd}", Keep),
        t(r"(?:(?i:pt)[eyEY]|(?i:co))\.", r"{SPACE}(?i:ltd|lim)", Keep),
        t(r"{ABBREV1}", r"{SENTEND}", AlsoRescanLast),
        t(r"{ABBREV1}", r"[\s\S][\s\S]", Keep),
        r(r"{ABBREV1}", AlsoRescanLast),
        r(r"{ABBREV2}", Keep),
        t(r"{ABBREV4}", r"{SPACE}", Keep),
        t(r"{ACRO}", r"{SPACENL}", Keep),
        t(r"{TBSPEC2}", r"{SPACENL}", Keep),
        t(r"{FILENAME}", r"(?:{SPACENL}|[.?!,])", Keep),
        t(r"{WORD}\.", r"{INSENTP}", Word),
        r(r"{PHONE}", Parens),
        t(r"{DBLQUOT}", r"[A-Za-z0-9$]", Quote(true)),
        r(r"{DBLQUOT}", Quote(false)),
        r(r"\x{7F}", Skip),
        r(r"<|&(?i:lt);", Fixed("<")),
        r(r">|&(?i:gt);", Fixed(">")),
        t(r"{SMILEY}", r"[^A-Za-z0-9]", Parens),
        r(r"{ASIANSMILEY}", Parens),
        r(r"\{", Fixed("-LCB-")),
        r(r"\}", Fixed("-RCB-")),
        r(r"\[", Fixed("-LSB-")),
        r(r"\]", Fixed("-RSB-")),
        r(r"\(", Fixed("-LRB-")),
        r(r"\)", Fixed("-RRB-")),
        r(r"-+", Hyphens),
        r(r"{LDOTS}", Fixed("...")),
        r(r"@+|#+|_+", Keep),
        r(r"\*+|(?:\\\*){1,3}", Keep),
        r(r"{INSENTP}", Keep),
        r(r"[?!]+", Keep),
        r(
            r"[.\x{A1}\x{BF}\x{37E}\x{589}\x{61F}\x{6D4}\x{700}-\x{702}\x{7FA}\x{3002}]",
            Keep,
        ),
        r(r"=", Keep),
        r(r"/", Keep),
        t(r"{HTHING}\.", r"{INSENTP}", Word),
        r(r"{HTHING}", Word),
        t(r"{THING}\.", r"{INSENTP}", Keep),
        r(r"{THING}", Keep),
        t(r"{THINGA}\.", r"{INSENTP}", Amp),
        r(r"{THINGA}", Amp),
        t(r"'", r"[A-Za-z][^ \t\n\r\x{A0}]", Quote(true)),
        r(r"{REDAUX}", Quote(false)),
        r(r"{SREDAUX}", Quote(false)),
        r(r"{QUOTES}", Quote(false)),
        r(r"<<|>>", Keep),
        r(r"{MISCSYMBOL}", Keep),
        r(r"\x{00}|{SPACE}+|[\x{200B}\x{200E}-\x{200F}\x{FEFF}]", Skip),
        r(r"{NEWLINE}", Newline),
        r(r"&(?i:nbsp);", Skip),
        r(r"[^\n]", Skip),
    ]
}

impl Lexer {
    fn new() -> Lexer {
        let rules = rules();
        let mut patterns = Vec::new();
        let mut ids = Vec::new();
        for (i, rule) in rules.iter().enumerate() {
            patterns.push(rule.pattern.clone());
            ids.push((i, false));
            if let Some(c) = &rule.context {
                patterns.push(format!("(?:{})(?:{c})", rule.pattern));
                ids.push((i, true));
            }
        }
        let dfa = DFA::builder()
            .configure(
                DFA::config()
                    .match_kind(MatchKind::All)
                    .cache_capacity(32 << 20)
                    .minimum_cache_clear_count(None),
            )
            .syntax(syntax::Config::new().unicode(true).utf8(true))
            .build_many(&patterns)
            .unwrap_or_else(|e| {
                unreachable!("the PTB grammar is a fixed, valid set of patterns: {e}")
            });
        let contexts = rules
            .iter()
            .map(|r| {
                r.context.as_ref().map(|c| {
                    regex::Regex::new(&format!(r"\A(?:{c})\z"))
                        .unwrap_or_else(|e| unreachable!("fixed trailing-context pattern: {e}"))
                })
            })
            .collect();
        Lexer {
            dfa,
            ids,
            contexts,
            actions: rules.iter().map(|r| r.action).collect(),
            scanners: Default::default(),
        }
    }

    /// Runs the DFA from `start`, calling `found(state, end)` at every match, ends ascending.
    fn walk(
        &self,
        scan: &mut Scanner,
        text: &str,
        start: usize,
        mut found: impl FnMut(&mut Scanner, LazyStateID, usize),
    ) {
        let input = Input::new(text).range(start..).anchored(Anchored::Yes);
        let Ok(mut sid) = self.dfa.start_state_forward(&mut scan.cache, &input) else {
            return;
        };
        for (at, &b) in text.as_bytes().iter().enumerate().skip(start) {
            let Ok(next) = self.dfa.next_state(&mut scan.cache, sid, b) else {
                return;
            };
            sid = next;
            if sid.is_tagged() {
                if sid.is_match() {
                    found(scan, sid, at);
                } else if sid.is_dead() || sid.is_quit() {
                    return;
                }
            }
        }
        if let Ok(eoi) = self.dfa.next_eoi_state(&mut scan.cache, sid) {
            if eoi.is_match() {
                found(scan, eoi, text.len());
            }
        }
    }

    /// The earliest rule that a match state completes (a rule with a trailing context only
    /// together with it), remembered per state.
    fn best_rule(&self, scan: &mut Scanner, sid: LazyStateID) -> Option<usize> {
        if scan.clears != scan.cache.clear_count() {
            // State ids are reused after the cache is cleared.
            scan.best.clear();
            scan.clears = scan.cache.clear_count();
        }
        if let Some(&r) = scan.best.get(&sid) {
            return r;
        }
        let rule = (0..self.dfa.match_len(&scan.cache, sid))
            .map(|i| self.ids[self.dfa.match_pattern(&scan.cache, sid, i).as_usize()])
            .filter(|&(rule, with_context)| with_context || self.contexts[rule].is_none())
            .map(|(rule, _)| rule)
            .min();
        scan.best.insert(sid, rule);
        rule
    }

    /// The rule that applies at `start`: (rule, token length), by JFlex's longest-match rule.
    fn choose(&self, scan: &mut Scanner, text: &str, start: usize) -> (usize, usize) {
        // Longest total match (trailing context included), then earliest rule: ends only grow
        // along the walk, and one state holds every pattern that ends at its position.
        let mut best: Option<(usize, usize)> = None; // (rule, total end)
        self.walk(scan, text, start, |scan, sid, end| {
            if end > start
                && let Some(rule) = self.best_rule(scan, sid)
            {
                best = Some((rule, end));
            }
        });
        let Some((rule, end)) = best else {
            // Nothing matches (cannot happen: the last rule takes any character but '\n', and
            // '\n' is a newline); consume one character.
            let len = text[start..].chars().next().map_or(1, char::len_utf8);
            return (usize::MAX, len);
        };
        let Some(context) = &self.contexts[rule] else {
            return (rule, end - start);
        };
        // The token is the longest match of the rule's own pattern that the context follows.
        let own = self.ids.iter().position(|&id| id == (rule, false));
        let mut split = None;
        self.walk(scan, text, start, |scan, sid, e| {
            let has_own = (0..self.dfa.match_len(&scan.cache, sid))
                .any(|i| Some(self.dfa.match_pattern(&scan.cache, sid, i).as_usize()) == own);
            if has_own && e <= end && context.is_match(&text[e..end]) {
                split = Some(e);
            }
        });
        (rule, split.unwrap_or(end) - start)
    }
}

/// A lazy DFA cache, and the best rule of its match states.
struct Scanner {
    cache: Cache,
    best: rustc_hash::FxHashMap<LazyStateID, Option<usize>>,
    clears: usize,
}

/// Builds the tokenizer's automaton now (it takes a moment), e.g. on a thread of its own
/// while the input is read; the first tokenisation would do it otherwise.
pub fn warm_up() {
    lexer();
}

fn lexer() -> &'static Lexer {
    static LEXER: OnceLock<Lexer> = OnceLock::new();
    LEXER.get_or_init(Lexer::new)
}

/// A token, or the end of a line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Token {
    /// A token's text.
    Word(String),
    /// A line break.
    Newline,
}

fn quotes(tok: &str, probably_left: bool) -> String {
    let mut s = tok.replace("&apos;", "'").replace("&quot;", "\"");
    s = if probably_left {
        s.replace('\'', "`").replace('"', "``")
    } else {
        s.replace('"', "''")
    };
    s.chars()
        .map(|c| match c {
            '\u{91}' | '\u{2018}' | '\u{201B}' | '\u{2039}' => "`".to_string(),
            '\u{92}' | '\u{2019}' | '\u{203A}' => "'".to_string(),
            '\u{93}' | '\u{201C}' | '\u{AB}' => "``".to_string(),
            '\u{94}' | '\u{201D}' | '\u{BB}' => "''".to_string(),
            c => c.to_string(),
        })
        .collect()
}

fn amp(tok: &str) -> Cow<'_, str> {
    if !tok.contains('&') {
        return tok.into();
    }
    let lower = tok.to_ascii_lowercase();
    if !lower.contains("&amp;") {
        return tok.into();
    }
    let mut out = String::new();
    let mut i = 0;
    while i < tok.len() {
        if lower[i..].starts_with("&amp;") {
            out.push('&');
            i += 5;
        } else {
            let c = tok[i..].chars().next().unwrap_or(' ');
            out.push(c);
            i += c.len_utf8();
        }
    }
    out.into()
}

fn without_soft_hyphens(tok: &str) -> Cow<'_, str> {
    if !tok.contains('\u{AD}') {
        return tok.into();
    }
    let s: String = tok.chars().filter(|c| *c != '\u{AD}').collect();
    if s.is_empty() { "-".into() } else { s.into() }
}

/// Splits text into PTB tokens, as CoreNLP 3.4.1's `PTBTokenizer` with its default options.
pub fn tokenize(text: &str) -> Vec<Token> {
    tokenize_span(text, 0, text.len()).0
}

/// The tokens of `text` that start in `start..stop` (`start` being where a token starts), and
/// where the last of them ends. Rules see the whole text after each token, so a span's tokens
/// are those of the whole text.
fn tokenize_span(text: &str, start: usize, stop: usize) -> (Vec<Token>, usize) {
    let mut out = Vec::new();
    let end = scan(text, start, stop, |t| {
        out.push(t.map_or(Token::Newline, |w| Token::Word(w.into_owned())))
    });
    (out, end)
}

/// Calls `emit` with each token that starts in `start..stop` (`None` for a line break); returns
/// where the last token ends.
fn scan(
    text: &str,
    start: usize,
    stop: usize,
    mut emit: impl FnMut(Option<Cow<'_, str>>),
) -> usize {
    let lx = lexer();
    let mut scan = lx
        .scanners
        .lock()
        .ok()
        .and_then(|mut c| c.pop())
        .unwrap_or_else(|| Scanner {
            cache: lx.dfa.create_cache(),
            best: Default::default(),
            clears: 0,
        });
    let mut pos = start;
    while pos < stop {
        let (rule, len) = lx.choose(&mut scan, text, pos);
        let action = lx.actions.get(rule).copied().unwrap_or(Action::Skip);
        let matched = &text[pos..pos + len];
        let (token, consumed): (Option<Cow<'_, str>>, usize) = match action {
            Action::Keep => (Some(matched.into()), len),
            Action::PushBack(n) => {
                let keep = matched
                    .char_indices()
                    .rev()
                    .nth(n - 1)
                    .map_or(0, |(i, _)| i);
                (Some(matched[..keep].into()), keep)
            }
            Action::AlsoRescanLast => {
                let last = matched.char_indices().last().map_or(0, |(i, _)| i);
                (Some(matched.into()), last)
            }
            Action::Acronym => {
                let last = matched.char_indices().last().map_or(0, |(i, _)| i);
                if matched.chars().count() == 2 {
                    (Some(matched[..last].into()), last)
                } else {
                    (Some(matched.into()), last)
                }
            }
            Action::Fixed(s) => (Some(s.into()), len),
            Action::Word => (Some(without_soft_hyphens(matched)), len),
            Action::Amp => (Some(amp(matched)), len),
            Action::Quote(left) => (Some(quotes(matched, left).into()), len),
            Action::NoBreak => (Some(matched.replace(' ', "\u{A0}").into()), len),
            Action::Parens => (
                Some(
                    matched
                        .replace(' ', "\u{A0}")
                        .replace('(', "-LRB-")
                        .replace(')', "-RRB-")
                        .into(),
                ),
                len,
            ),
            Action::Currency => {
                let s: String = matched
                    .chars()
                    .map(|c| match c {
                        '\u{A2}' => "cents".to_string(),
                        '\u{A3}' => "#".to_string(),
                        '\u{80}' | '\u{A4}' | '\u{20A0}' | '\u{20AC}' => "$".to_string(),
                        c => c.to_string(),
                    })
                    .collect();
                (Some(s.into()), len)
            }
            Action::Fraction => {
                let s = match matched {
                    "\u{BC}" => "1/4",
                    "\u{BD}" => "1/2",
                    "\u{BE}" => "3/4",
                    "\u{2153}" => "1/3",
                    "\u{2154}" => "2/3",
                    other => other,
                };
                (Some(s.into()), len)
            }
            Action::Hyphens => {
                let n = matched.len();
                (
                    Some(if (3..=4).contains(&n) { "--" } else { matched }.into()),
                    len,
                )
            }
            Action::Skip => (None, len),
            Action::Newline => {
                emit(None);
                (None, len)
            }
        };
        if let Some(t) = token {
            emit(Some(t));
        }
        // A rule that consumes nothing would loop; JFlex never produces such a match.
        pos += consumed.max(1).min(text.len() - pos);
        while !text.is_char_boundary(pos) {
            pos += 1;
        }
    }
    // The lazy DFA's states are built as text needs them: keep them for the next call.
    if let Ok(mut scanners) = lx.scanners.lock() {
        scanners.push(scan);
    }
    pos
}

/// Splits `text` into spans of whole lines, one per core (or fewer).
fn line_spans(text: &str, parts: usize) -> Vec<(usize, usize)> {
    let mut bounds = vec![0];
    for k in 1..parts {
        let mut target = text.len() * k / parts;
        while !text.is_char_boundary(target) {
            target += 1;
        }
        let Some(nl) = text[target..].find('\n') else {
            break;
        };
        let b = target + nl + 1;
        if b > *bounds.last().unwrap_or(&0) && b < text.len() {
            bounds.push(b);
        }
    }
    bounds.push(text.len());
    bounds.windows(2).map(|w| (w[0], w[1])).collect()
}

#[cfg(test)]
mod span_tests {
    #[test]
    fn spans_split_only_at_char_boundaries() {
        let text = "about\u{fffd}) av\u{fffd} the\u{fffd}k\n".repeat(40);
        for parts in 1..9 {
            let spans = super::line_spans(&text, parts);
            assert_eq!(spans.first().unwrap().0, 0);
            assert_eq!(spans.last().unwrap().1, text.len());
        }
    }
}

/// Runs `each` over spans of whole lines on vti's threads and joins the results in order. A token
/// starts at every line's start (the previous line ends with a newline token) unless a token
/// spans the line break: then a span does not end where the next begins, and the text is
/// processed in one go.
fn in_line_spans<T>(
    text: &str,
    parts: usize,
    each: impl Fn(usize, usize) -> (T, usize) + Sync,
) -> Vec<T>
where
    T: Send,
{
    let spans = line_spans(text, parts);
    if spans.len() > 1 {
        let done = crate::parallel::map(&spans, |&(a, b)| each(a, b));
        if done.iter().zip(&spans).all(|((_, end), (_, b))| end == b) {
            return done.into_iter().map(|(t, _)| t).collect();
        }
    }
    vec![each(0, text.len()).0]
}

#[cfg(test)]
fn tokenize_in_parts(text: &str, parts: usize) -> Vec<Token> {
    in_line_spans(text, parts, |a, b| tokenize_span(text, a, b))
        .into_iter()
        .flatten()
        .collect()
}

/// Whitespace as Python's `str.split()` sees it.
fn is_py_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1C}'..='\u{1F}').contains(&c)
}

/// Collapses runs of whitespace to single spaces and trims, like `" ".join(s.split())`.
pub fn normalise_whitespace(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    push_normalised(&mut out, s);
    out
}

fn push_normalised(out: &mut String, s: &str) {
    let mut first = true;
    for w in s.split(is_py_space).filter(|w| !w.is_empty()) {
        if !first {
            out.push(' ');
        }
        out.push_str(w);
        first = false;
    }
}

/// A caption's kept tokens, lower-cased and joined by single spaces.
#[derive(Default)]
struct Line {
    text: String,
    tokens: usize,
}

impl Line {
    fn push(&mut self, w: &str) {
        if self.tokens > 0 {
            self.text.push(' ');
        }
        self.text.push_str(w);
        self.tokens += 1;
    }

    fn append(&mut self, o: Line) {
        if self.tokens == 0 {
            *self = o;
        } else if o.tokens > 0 {
            self.text.push(' ');
            self.text.push_str(&o.text);
            self.tokens += o.tokens;
        }
    }
}

/// The toolkit's tokenisation of a batch of captions: each caption's PTB tokens, lower-cased,
/// without punctuation, joined by single spaces. The captions are tokenised together, as the
/// toolkit does, because a few rules look past the end of a line.
pub fn tokenize_captions<S: AsRef<str>>(captions: &[S]) -> Vec<String> {
    let mut joined = String::with_capacity(captions.iter().map(|c| c.as_ref().len() + 1).sum());
    for (i, c) in captions.iter().enumerate() {
        if i > 0 {
            joined.push('\n');
        }
        push_normalised(&mut joined, c.as_ref());
    }
    let spans = in_line_spans(&joined, crate::parallel::threads(), |a, b| {
        let mut lines = vec![Line::default()];
        let mut lower = String::new();
        let end = scan(&joined, a, b, |t| {
            let Some(w) = t else {
                lines.push(Line::default());
                return;
            };
            lower.clear();
            if w.is_ascii() {
                lower.push_str(&w);
                lower.make_ascii_lowercase();
            } else {
                lower.push_str(&w.to_lowercase());
            }
            // Every punctuation token starts with a symbol.
            let word_like = lower.starts_with(|c: char| c.is_alphanumeric());
            if word_like || !PUNCTUATION.contains(&lower.as_str()) {
                if let Some(l) = lines.last_mut() {
                    l.push(&lower);
                }
            }
        });
        (lines, end)
    });
    let mut lines: Vec<Line> = Vec::with_capacity(captions.len());
    for span in spans {
        let mut span = span.into_iter();
        // A span ends with a line break, or inside a line that the next span goes on with.
        if let Some(last) = lines.last_mut()
            && let Some(first) = span.next()
        {
            last.append(first);
        }
        lines.extend(span);
    }
    lines.truncate(captions.len());
    lines.resize_with(captions.len(), Line::default);
    lines.into_iter().map(|l| l.text).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_on_several_cores_give_the_tokens_of_one_pass() {
        // Lines that end where a rule looks into the next line (an acronym before a capital,
        // an abbreviation before a digit), with empty lines between some of them.
        let lines = [
            "Walk past the U.S.",
            "Then turn left at No.",
            "5 and stop.",
            "",
            "Don't go (yet) -- wait near the \"red\" door; it's 3.5 m away.",
            "Go to the A.",
            "B. C. room",
        ];
        let text: String = (0..40)
            .map(|i| lines[i % lines.len()])
            .collect::<Vec<_>>()
            .join("\n");
        let whole = tokenize(&text);
        for parts in [2, 3, 7, 13, 40] {
            assert_eq!(tokenize_in_parts(&text, parts), whole, "{parts} parts");
        }
        let (head, end) = tokenize_span(&text, 0, 10);
        assert!(end >= 10 && head.len() < whole.len());
    }
}
