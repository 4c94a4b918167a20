//! The crate's layering, read from its source: dependencies between modules point one way (no
//! import cycle, at the top level or inside a module), and no subcommand file of `src/cli/`
//! reaches into another's (they share only `args`, `locate` and what `cli/mod.rs` holds).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let p = entry.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a source file (`src/vtp/draw.rs` → `[vtp, draw]`, `src/vtp/mod.rs` → `[vtp]`).
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap().with_extension("");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    ) {
        parts.pop();
    }
    parts
}

/// The code of a file without its comments and without the items marked `#[cfg(test)]` (test
/// modules and test helpers), wherever they stand: code after a test module is read too.
fn code(file: &Path) -> String {
    without_tests(&std::fs::read_to_string(file).unwrap())
}

fn without_tests(text: &str) -> String {
    let text: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = String::new();
    let mut rest = text.as_str();
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        rest = &rest[at + "#[cfg(test)]".len()..];
        rest = &rest[item_end(rest)..];
    }
    out.push_str(rest);
    out
}

/// Where the item at the start of `code` ends: after its `;`, or after the brace that closes
/// its body (braces in string literals do not count).
fn item_end(code: &str) -> usize {
    let bytes = code.as_bytes();
    let (mut depth, mut i) = (0usize, 0);
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
            }
            b';' if depth == 0 => return i + 1,
            b'{' => depth += 1,
            b'}' => {
                depth -= 1;
                if depth == 0 {
                    return i + 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    bytes.len()
}

/// The modules a file's code names: `crate::a::b` and `super::x` (resolved), as full paths.
fn references(module: &[String], is_mod_file: bool, code: &str) -> BTreeSet<Vec<String>> {
    let mut out = BTreeSet::new();
    let words = |s: &str| -> Vec<String> {
        s.split("::")
            .take_while(|w| {
                !w.is_empty()
                    && w.chars()
                        .all(|c| c.is_ascii_lowercase() || c == '_' || c.is_ascii_digit())
            })
            .map(String::from)
            .collect()
    };
    for (i, _) in code.match_indices("crate::") {
        out.insert(words(&code[i + 7..]));
    }
    for (i, _) in code.match_indices("super::") {
        // `super` of a mod.rs file's module is its parent; of a plain file, its folder's module.
        let mut base = module.to_vec();
        if !is_mod_file || !base.is_empty() {
            base.pop();
        }
        base.extend(words(&code[i + 7..]));
        out.insert(base);
    }
    out
}

/// Whether the graph has a cycle; returns one if so.
fn cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == v) {
            return Some(path[at..].to_vec());
        }
        if !done.insert(v.to_string()) {
            return None;
        }
        path.push(v.to_string());
        for w in graph.get(v).into_iter().flatten() {
            if let Some(c) = visit(w, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        None
    }
    let mut done = BTreeSet::new();
    for v in graph.keys() {
        if let Some(c) = visit(v, graph, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

#[test]
fn modules_depend_one_way_and_subcommands_do_not_reach_into_each_other() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    // Edges between sibling modules at every level: `a → b` when code in `a` (or below it) names
    // `b` (or below it), and both have the same parent.
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut cli_reach = Vec::new();
    for file in &files {
        let module = module_of(&src, file);
        let is_mod_file = file
            .file_name()
            .is_some_and(|n| n == "mod.rs" || n == "lib.rs");
        for target in references(&module, is_mod_file, &code(file)) {
            let common = module
                .iter()
                .zip(&target)
                .take_while(|(a, b)| a == b)
                .count();
            if common < module.len() && common < target.len() {
                let name = |m: &[String]| m[..=common].join("::");
                graph
                    .entry(name(&module))
                    .or_default()
                    .insert(name(&target));
            }
            // A subcommand file (cli::x) naming another subcommand (cli::y).
            if module.len() == 2 && module[0] == "cli" && target.len() >= 2 && target[0] == "cli" {
                let other = target[1].as_str();
                let shared = ["args", "locate"].contains(&other);
                let is_item = !files.iter().any(|f| module_of(&src, f) == ["cli", other]);
                if other != module[1] && !shared && !is_item {
                    cli_reach.push(format!("{} names cli::{other}", file.display()));
                }
            }
        }
    }
    assert!(
        graph.contains_key("cli") && graph.contains_key("speaker"),
        "{graph:?}"
    );
    assert_eq!(cycle(&graph), None, "an import cycle");
    assert!(cli_reach.is_empty(), "{cli_reach:#?}");
}

#[test]
fn a_cycle_is_found() {
    let g = |edges: &[(&str, &str)]| {
        let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            g.entry(a.to_string()).or_default().insert(b.to_string());
        }
        g
    };
    assert_eq!(cycle(&g(&[("a", "b"), ("b", "c")])), None);
    assert_eq!(
        cycle(&g(&[("a", "b"), ("b", "c"), ("c", "a")])),
        Some(vec!["a".to_string(), "b".into(), "c".into()])
    );
    let code = without_tests(
        "use crate::a::X;\n#[cfg(test)]\nmod tests {\n    use crate::b::{Y, Z};\n    const S: &str = \"}\";\n}\nfn f() { crate::c::g() }\n#[cfg(test)]\nuse crate::d::W;\n",
    );
    assert!(
        code.contains("crate::a") && code.contains("crate::c"),
        "{code}"
    );
    assert!(
        !code.contains("crate::b") && !code.contains("crate::d"),
        "{code}"
    );
    let found = references(
        &["cli".into(), "video".into()],
        false,
        "use super::track::X;",
    );
    assert!(
        found.contains(&vec!["cli".to_string(), "track".into()]),
        "{found:?}"
    );
}

/// The lines of each function in `code`, by name (a function runs from its `fn` line to the
/// brace that closes its body).
fn function_lengths(code: &str) -> Vec<(String, usize)> {
    let lines: Vec<&str> = code.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let t = lines[i].trim_start();
        let signature = t
            .strip_prefix("pub(super) ")
            .or(t.strip_prefix("pub(crate) "))
            .or(t.strip_prefix("pub "))
            .unwrap_or(t);
        if let Some(rest) = signature.strip_prefix("fn ") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            let (mut depth, mut opened, mut j) = (0i64, false, i);
            while j < lines.len() {
                depth +=
                    lines[j].matches('{').count() as i64 - lines[j].matches('}').count() as i64;
                opened |= lines[j].contains('{');
                if (opened && depth <= 0) || (!opened && lines[j].trim_end().ends_with(';')) {
                    break;
                }
                j += 1;
            }
            out.push((name, j - i + 1));
            i = j;
        }
        i += 1;
    }
    out
}

#[test]
fn training_and_batch_commands_parse_and_call_the_library() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src.join("cli"), &mut files);
    let mut found = Vec::new();
    for file in &files {
        let code = code(file);
        // Checkpoint probing, trainer state and worker pools live in the library (help texts
        // may name the files).
        for marker in [
            "join(\"trainer_state",
            "join(\"vp_",
            "join(\"adapter",
            "TrainerState",
            "GrpoState",
            "thread::scope",
            "AtomicUsize",
        ] {
            if code.contains(marker) {
                found.push(format!("{} has {marker}", file.display()));
            }
        }
        let name = file
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        if name.starts_with("cli/train/") || name == "cli/batch.rs" {
            for (f, n) in function_lengths(&code) {
                if n > 60 {
                    found.push(format!("{name}: fn {f} has {n} lines"));
                }
            }
        }
    }
    assert!(found.is_empty(), "{found:#?}");
    let lengths = function_lengths(
        "fn a() {\n    x;\n}\npub fn b(\n    y: u8,\n) -> u8 {\n    if y > 0 { 1 } else { 0 }\n}\n",
    );
    assert_eq!(lengths, [("a".to_string(), 3), ("b".to_string(), 5)]);
}
