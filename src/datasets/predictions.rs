//! Reading what to evaluate: candidates with their references, in the formats people have.
//!
//! - vti records (JSON Lines): `instruction` and `references`.
//! - The authors' evaluator format: a JSON array of `{"prediction": …, "references": […]}` (or
//!   `"reference": "…"`); extra keys are ignored.
//! - Either of those without references, plus an R2R-style references file
//!   (`[{"path_id": …, "instructions": […]}]`), joined by trajectory id (`trajectory_id` or
//!   `path_id` of an item, or a record's `source.trajectory_id`).
//!
//! Texts are whitespace-normalised on reading, as every evaluator in this field does.

use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;
use serde_json::Value;

use crate::actions::ActionSpace;
use crate::error::{Error, Result};
use crate::metrics::corpus::Item;
use crate::metrics::ptb::normalise_whitespace;
use crate::record::Event;

fn bad(path: &Path, line: usize, message: String) -> Error {
    Error::Record {
        path: path.to_path_buf(),
        line,
        message,
    }
}

fn id_string(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

fn strings(v: &Value) -> Option<Vec<String>> {
    v.as_array()?
        .iter()
        .map(|x| x.as_str().map(normalise_whitespace))
        .collect()
}

/// The fields of an item that evaluation reads. Deserialising into it skips everything else
/// (a record's steps, poses and keyframes) without building it, which keeps large pipe records
/// cheap to read.
#[derive(Debug, Default, serde::Deserialize)]
struct Fields {
    instruction: Option<Value>,
    prediction: Option<Value>,
    id: Option<Value>,
    trajectory_id: Option<Value>,
    path_id: Option<Value>,
    source: Option<Value>,
    references: Option<Value>,
    reference: Option<Value>,
    events: Option<Value>,
    action_space: Option<Value>,
}

/// The fields of a JSON object, and only of an object (a derived struct would also take an
/// array, field by field).
struct Object(Fields);

impl<'de> Deserialize<'de> for Object {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = Object;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> std::result::Result<Object, A::Error> {
                Fields::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(Object)
            }
        }
        d.deserialize_map(Visit)
    }
}

impl Fields {
    /// The trajectory id: `trajectory_id`, `path_id`, or `source.trajectory_id`.
    fn trajectory_id(&self) -> Option<String> {
        self.trajectory_id
            .as_ref()
            .or(self.path_id.as_ref())
            .or_else(|| self.source.as_ref()?.get("trajectory_id"))
            .and_then(id_string)
    }
}

/// One item from its fields; `n` is its position (line or array index, 1-based).
fn item(path: &Path, n: usize, f: Fields, refs: References) -> Result<Item> {
    let candidate = f
        .instruction
        .as_ref()
        .or(f.prediction.as_ref())
        .ok_or_else(|| {
            bad(
                path,
                n,
                "item has no \"instruction\" or \"prediction\"".into(),
            )
        })?;
    let candidate = candidate.as_str().ok_or_else(|| {
        bad(
            path,
            n,
            "the instruction/prediction must be a string".into(),
        )
    })?;
    let id =
        f.id.as_ref()
            .and_then(id_string)
            .or_else(|| f.trajectory_id())
            .unwrap_or_else(|| n.to_string());
    let references = match refs {
        References::Table(table) => {
            let tid = f.trajectory_id().ok_or_else(|| {
                bad(
                    path,
                    n,
                    "item has no trajectory_id to look its references up by".into(),
                )
            })?;
            table.get(&tid).cloned().ok_or_else(|| {
                bad(
                    path,
                    n,
                    format!("no references for trajectory {tid} in the references file"),
                )
            })?
        }
        References::Own | References::Optional => match (&f.references, &f.reference) {
            (Some(r), _) => strings(r)
                .ok_or_else(|| bad(path, n, "\"references\" must be a list of strings".into()))?,
            (None, Some(Value::String(r))) => vec![normalise_whitespace(r)],
            _ if refs == References::Optional => Vec::new(),
            _ => return Err(bad(path, n, format!("item {id} has no \"references\""))),
        },
    };
    if references.is_empty() && refs != References::Optional {
        return Err(bad(
            path,
            n,
            format!("item {id} has an empty reference list"),
        ));
    }
    // A record's events and action space give its route (its other fields need not be valid
    // here; without them faithfulness is not available for the item).
    let route = match (f.events, f.action_space) {
        (Some(events), Some(space)) => serde_json::from_value::<Vec<Event>>(events)
            .ok()
            .zip(serde_json::from_value::<ActionSpace>(space).ok())
            .map(|(events, space)| crate::record::moves(&events, space)),
        _ => None,
    };
    Ok(Item {
        id,
        candidate: normalise_whitespace(candidate),
        references,
        route,
    })
}

/// Reads an R2R-style references file: `[{"path_id": …, "instructions": […]}]`.
pub fn read_references(path: &Path) -> Result<HashMap<String, Vec<String>>> {
    let text = read_text(path)?;
    let v: Value = serde_json::from_str(&text).map_err(|e| Error::Dataset {
        path: path.into(),
        message: format!("not valid JSON: {e}"),
    })?;
    let list = v.as_array().ok_or_else(|| Error::Dataset {
        path: path.into(),
        message: "expected a JSON list of {path_id, instructions}".into(),
    })?;
    let mut out = HashMap::new();
    for (i, e) in list.iter().enumerate() {
        let err = |m: &str| Error::Dataset {
            path: path.into(),
            message: format!("entry {}: {m}", i + 1),
        };
        let id = e
            .get("path_id")
            .and_then(id_string)
            .ok_or_else(|| err("no path_id"))?;
        let ins = e
            .get("instructions")
            .and_then(strings)
            .ok_or_else(|| err("\"instructions\" must be a list of strings"))?;
        out.insert(id, ins);
    }
    Ok(out)
}

fn read_text(path: &Path) -> Result<String> {
    let bytes = if path == Path::new("-") {
        let mut b = Vec::new();
        std::io::Read::read_to_end(&mut std::io::stdin(), &mut b)
            .map_err(|e| Error::io(path, e))?;
        b
    } else {
        std::fs::read(path).map_err(|e| Error::io(path, e))?
    };
    String::from_utf8(bytes).map_err(|e| Error::Dataset {
        path: path.into(),
        message: format!("not valid UTF-8 (byte {})", e.utf8_error().valid_up_to()),
    })
}

/// Where the items' references come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum References<'a> {
    /// Each item's own `references` (or `reference`), which it must have.
    Own,
    /// An R2R-style table by trajectory id ([`read_references`]).
    Table(&'a HashMap<String, Vec<String>>),
    /// Each item's own when it has them (for scores that need none, like faithfulness).
    Optional,
}

/// Reads the items of one input file (`-` for stdin), in order.
pub fn read_items(path: &Path, refs: References) -> Result<Vec<Item>> {
    let text = read_text(path)?;
    let not_object = |n| bad(path, n, "an item must be a JSON object".into());
    let invalid = |n, e: serde_json::Error| bad(path, n, format!("not valid JSON: {e}"));
    if text.trim_start().starts_with('[') {
        // Straight into the fields when every element is an object; otherwise through values,
        // which say which element is wrong.
        if let Ok(list) = serde_json::from_str::<Vec<Object>>(&text) {
            return list
                .into_iter()
                .enumerate()
                .map(|(i, Object(f))| item(path, i + 1, f, refs))
                .collect();
        }
        let v: Value = serde_json::from_str(&text).map_err(|e| invalid(e.line(), e))?;
        let list = v.as_array().map(Vec::as_slice).unwrap_or_default();
        return list
            .iter()
            .enumerate()
            .map(|(i, x)| {
                if !x.is_object() {
                    return Err(not_object(i + 1));
                }
                let f = Fields::deserialize(x).map_err(|e| bad(path, i + 1, e.to_string()))?;
                item(path, i + 1, f, refs)
            })
            .collect();
    }
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, l))
        .collect();
    // Pipe records can be large (every step's pose): parse lines on all cores.
    crate::parallel::map(&lines, |&(n, line)| {
        // A struct would also accept a JSON array; an item must be an object.
        if !line.trim_start().starts_with('{') {
            return match serde_json::from_str::<serde::de::IgnoredAny>(line) {
                Ok(_) => Err(not_object(n)),
                Err(e) => Err(invalid(n, e)),
            };
        }
        let f: Fields = serde_json::from_str(line).map_err(|e| invalid(n, e))?;
        item(path, n, f, refs)
    })
    .into_iter()
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, s: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, s).unwrap();
        p
    }

    #[test]
    fn reads_records_author_lists_and_reference_files() {
        let dir = tempfile::tempdir().unwrap();
        let jsonl = write(
            dir.path(),
            "a.jsonl",
            "{\"vti\":1,\"id\":\"x\",\"instruction\":\" Walk  on. \",\"references\":[\"Go\\non\"],\"source\":{\"trajectory_id\":7}}\n\n",
        );
        let items = read_items(&jsonl, References::Own).unwrap();
        assert_eq!(
            items,
            [Item {
                id: "x".into(),
                candidate: "Walk on.".into(),
                references: vec!["Go on".into()],
                route: None,
            }]
        );

        let list = write(
            dir.path(),
            "b.json",
            r#"[{"prediction": "a", "reference": "b", "extra": 1}, {"prediction": "c", "references": ["d", "e"], "trajectory_id": 4}]"#,
        );
        let items = read_items(&list, References::Own).unwrap();
        assert_eq!(items[0].references, ["b"]);
        assert_eq!(items[1].id, "4");

        let refs = write(
            dir.path(),
            "r.json",
            r#"[{"path_id": 7, "instructions": ["one", "two", "three"]}]"#,
        );
        let table = read_references(&refs).unwrap();
        let joined = read_items(&jsonl, References::Table(&table)).unwrap();
        assert_eq!(joined[0].references.len(), 3);
    }

    #[test]
    fn bad_items_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (
                "{\"references\": [\"a\"]}\n",
                "1: item has no \"instruction\" or \"prediction\"",
            ),
            (
                "{\"prediction\": \"a\", \"references\": []}\n",
                "1: item 1 has an empty reference list",
            ),
            ("{\"prediction\": \"a\"}\n", "has no \"references\""),
            (
                "{\"prediction\": \"a\", \"references\": [3]}\n",
                "must be a list of strings",
            ),
            ("[1, 2", "not valid JSON"),
            (
                "[{\"prediction\": \"a\", \"references\": [\"b\"]}, [\"c\", [\"d\"]]]",
                "2: an item must be a JSON object",
            ),
            (
                "{\"prediction\": 5, \"references\": [\"a\"]}\n",
                "must be a string",
            ),
        ];
        for (i, (text, want)) in cases.iter().enumerate() {
            let p = write(dir.path(), &format!("{i}.json"), text);
            let e = read_items(&p, References::Own).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        let p = dir.path().join("bin.jsonl");
        std::fs::write(&p, b"{\"prediction\": \"\xff\"}").unwrap();
        assert!(
            read_items(&p, References::Own)
                .unwrap_err()
                .to_string()
                .contains("not valid UTF-8")
        );
        let p = write(dir.path(), "nort.jsonl", "{\"prediction\": \"a\"}\n");
        let e = read_items(&p, References::Table(&HashMap::new()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no trajectory_id"), "{e}");
        assert!(
            read_items(&write(dir.path(), "empty.jsonl", ""), References::Own)
                .unwrap()
                .is_empty()
        );
    }
}
