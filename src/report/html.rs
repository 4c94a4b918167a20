//! Writing HTML by hand: escaping, the page shell with its inline style, and small tables.
//!
//! The pages are opened from disk, often on machines with no network, so everything they need
//! is inline or beside them; nothing is fetched. Every text that comes from a record or a file
//! passes through [`escape`] (or [`script_json`] inside a script), so an instruction that
//! contains markup shows as text.

use std::fmt::Write as _;

use serde_json::Value;

/// The style every page shares, inline so that a page is one file.
const STYLE: &str = include_str!("style.css");

/// `text` with the five characters that are special in HTML text and attribute values
/// replaced by entities.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// `value` as JSON that is safe inside `<script type="application/json">`: `<`, `>` and `&` are
/// written as `\u` escapes, so no string in it can close the script element, and JSON.parse
/// reads it back unchanged.
pub fn script_json(value: &Value) -> String {
    let text = value.to_string();
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '<' => out.push_str("\\u003c"),
            '>' => out.push_str("\\u003e"),
            '&' => out.push_str("\\u0026"),
            _ => out.push(c),
        }
    }
    out
}

/// A whole page: `title` (text, escaped here) and `body` (HTML).
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>\n{STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        escape(title)
    )
}

/// A JSON value for people: strings as they are, numbers rounded to four decimals, `null` as a
/// dash, and arrays and objects as compact JSON. Escaped.
pub fn value(v: &Value) -> String {
    let text = match v {
        Value::Null => "—".to_string(),
        Value::String(s) => s.clone(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.to_string(),
            (None, Some(f)) => number(f, 4),
            _ => n.to_string(),
        },
        other => other.to_string(),
    };
    escape(&text)
}

/// `x` with at most `decimals` decimals and no trailing zeros (`0.5`, `12`, `0.3333`).
pub fn number(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" { "0".to_string() } else { s }
}

/// A two-column table of an object's keys and values, in the object's order (nested objects are
/// flattened with dotted keys, so that a faithfulness breakdown reads as rows).
pub fn key_values(obj: &serde_json::Map<String, Value>, class: &str) -> String {
    let mut rows = Vec::new();
    flatten("", obj, &mut rows);
    let mut out = format!("<table class=\"kv {}\">\n", escape(class));
    for (k, v) in rows {
        let _ = writeln!(
            out,
            "<tr><th scope=\"row\">{}</th><td>{}</td></tr>",
            escape(&k),
            value(v)
        );
    }
    out.push_str("</table>\n");
    out
}

fn flatten<'a>(
    prefix: &str,
    obj: &'a serde_json::Map<String, Value>,
    rows: &mut Vec<(String, &'a Value)>,
) {
    for (k, v) in obj {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Object(inner) if !inner.is_empty() => flatten(&key, inner, rows),
            _ => rows.push((key, v)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn markup_in_text_is_escaped() {
        assert_eq!(
            escape(r#"<b>"Tom" & 'Jerry'</b>"#),
            "&lt;b&gt;&quot;Tom&quot; &amp; &#39;Jerry&#39;&lt;/b&gt;"
        );
        assert_eq!(escape("turn left, 90°"), "turn left, 90°");
        let p = page("</title><script>x</script>", "");
        assert!(p.contains("<title>&lt;/title&gt;&lt;script&gt;x&lt;/script&gt;</title>"));
    }

    #[test]
    fn json_in_a_script_cannot_close_it_and_reads_back() {
        let v = json!({"t": "</script><script>alert(1)</script> & more"});
        let s = script_json(&v);
        assert!(
            !s.contains('<') && !s.contains('>') && !s.contains('&'),
            "{s}"
        );
        assert_eq!(serde_json::from_str::<Value>(&s).unwrap(), v);
    }

    #[test]
    fn values_read_for_people() {
        assert_eq!(value(&json!(0.123456)), "0.1235");
        assert_eq!(value(&json!(3)), "3");
        assert_eq!(value(&json!(2.5)), "2.5");
        assert_eq!(value(&json!(null)), "—");
        assert_eq!(value(&json!("a<b")), "a&lt;b");
        assert_eq!(value(&json!([1, "x"])), "[1,&quot;x&quot;]");
        assert_eq!(number(-0.00001, 2), "0");
        assert_eq!(number(12.0, 3), "12");
    }

    #[test]
    fn nested_objects_become_dotted_rows() {
        let obj = json!({"score": 0.5, "turns": {"named": 2, "made": 3}, "note": "<ok>"});
        let t = key_values(obj.as_object().unwrap(), "faith");
        assert!(
            t.contains("<th scope=\"row\">turns.named</th><td>2</td>"),
            "{t}"
        );
        assert!(t.contains("<td>&lt;ok&gt;</td>"), "{t}");
        let order: Vec<_> = ["score", "turns.named", "turns.made", "note"]
            .iter()
            .map(|k| t.find(&format!(">{k}<")).unwrap())
            .collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{t}");
    }
}
