//! Quality filtering (the paper's QF): a judge model behind an OpenAI-compatible API scores
//! each record's instruction from 1 to 10, the authors' scale, and records below a threshold
//! are dropped from training data.
//!
//! The rubric is vti's own. By default the judge reads the instruction with the route it is
//! meant to describe (the events' `[Action i: …]` texts), so it can mark instructions whose
//! turns contradict the route; `Input::Instruction` shows the instruction alone, as the authors'
//! text-only judge does, and `Input::Images` adds the keyframes. An answer the rubric's format
//! does not give a score in is asked again; one that never does leaves the record unscored, its
//! score `null` with the reason: a score is never guessed.

use std::path::Path;

use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::openai::client::Client;
use crate::openai::{ChatRequest, ChatResponse, Content, ContentPart, ImageUrl, Message, data_url};
use crate::record::Record;
use crate::stage::{Context, Stage};
use crate::workdir;

/// The rubric, as the judge's system message.
pub const RUBRIC: &str = "You rate navigation instructions written for training robots that \
follow spoken directions inside buildings. Give one score from 1 to 10 for how useful the \
instruction would be to someone walking the route for the first time.
Look at three things. Route: when the route is given, the instruction's moves (walk, turn \
left or right, go up or down stairs) must happen in the same order and to the same side; a turn \
to the wrong side or a move the route does not have is a serious fault. Landmarks: it should name \
concrete things to recognise the way by (rooms, doors, furniture, stairs); with none it is weak. \
Completeness and language: it should cover the whole walk and say where to stop, in fluent \
sentences rather than fragments or a bare list.
Scale: 1-3 wrong or unusable (contradicts the route, fewer than eight words, no direction); 4-5 \
vague (few landmarks, parts of the walk missing); 6-7 usable but plain; 8-10 fluent, concrete, \
faithful to the route, with a clear place to stop.
Reply with one JSON object and nothing else: {\"reason\": \"<one short sentence>\", \"score\": \
<integer 1-10>}.";

/// What the judge is shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Input {
    /// The instruction and the route (the events' action texts).
    #[default]
    Route,
    /// The instruction alone (the authors' text-only judge).
    Instruction,
    /// The instruction, the route and the keyframes (clean frames where there are, else overlays).
    Images,
}

/// Which text of a record is judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Judged {
    /// `instruction`: what a speaker wrote.
    #[default]
    Instruction,
    /// The one entry of `references`: a dataset's human instruction (records imported one per
    /// episode), as the authors filter R2R-CE's training instructions.
    Reference,
}

/// How the judge is asked to shape its answer (the request's `response_format`). Servers that
/// honour a schema constrain the answer to it, which small judges need to give a score at all;
/// servers spell it differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Format {
    /// Nothing asked: the rubric's words alone (every server).
    #[default]
    None,
    /// `{"type": "json_object"}`: any JSON object (OpenAI, vLLM, llama.cpp).
    JsonObject,
    /// `{"type": "json_schema", "json_schema": {...}}`: the verdict's schema, strictly (OpenAI's
    /// structured outputs, vLLM, SGLang, llama.cpp's own server).
    JsonSchema,
    /// `{"type": "json_object", "schema": {...}}`: the verdict's schema as llama-cpp-python's
    /// server (and Anyscale's) reads it.
    JsonObjectSchema,
}

impl Format {
    /// The verdict's JSON schema: a reason, then an integer score from 1 to 10 (a server that
    /// constrains the answer writes the fields in this order: the score follows the reason).
    fn schema() -> Value {
        json!({
            "type": "object",
            "properties": {
                "reason": {"type": "string"},
                "score": {"type": "integer", "enum": [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]},
            },
            "required": ["reason", "score"],
            "additionalProperties": false,
        })
    }

    /// The request's `response_format`.
    pub fn body(self) -> Option<Value> {
        match self {
            Format::None => None,
            Format::JsonObject => Some(json!({"type": "json_object"})),
            Format::JsonSchema => Some(json!({
                "type": "json_schema",
                "json_schema": {"name": "verdict", "strict": true, "schema": Format::schema()},
            })),
            Format::JsonObjectSchema => {
                Some(json!({"type": "json_object", "schema": Format::schema()}))
            }
        }
    }
}

/// A judge's reading of one answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// 1 to 10.
    pub score: u8,
    /// The judge's reason.
    pub reason: String,
}

/// The score and reason in a judge's answer, or why there are none: a JSON object with an
/// integer `score` of 1 to 10 (fenced in ``` or set in other text is fine), else a reply that is
/// only the number, else `score: N` written out.
pub fn verdict(text: &str) -> std::result::Result<Verdict, String> {
    let object = text
        .find('{')
        .zip(text.rfind('}'))
        .filter(|(a, b)| a < b)
        .and_then(|(a, b)| serde_json::from_str::<Value>(&text[a..=b]).ok());
    let (score, reason) = match object {
        Some(v) => (
            v.get("score").and_then(|s| {
                s.as_f64()
                    .or_else(|| s.as_str().and_then(|t| t.trim().parse().ok()))
            }),
            v.get("reason")
                .and_then(Value::as_str)
                .unwrap_or_default()
                .to_string(),
        ),
        None => (
            text.trim()
                .trim_end_matches('.')
                .parse::<f64>()
                .ok()
                .or_else(|| written_score(text)),
            String::new(),
        ),
    };
    let score = score.ok_or_else(|| {
        format!(
            "the judge's answer has no score: {:?}",
            text.chars().take(120).collect::<String>()
        )
    })?;
    if score.fract() != 0.0 || !(1.0..=10.0).contains(&score) {
        return Err(format!(
            "the judge's score {score} is not an integer from 1 to 10"
        ));
    }
    Ok(Verdict {
        score: score as u8,
        reason: reason.split_whitespace().collect::<Vec<_>>().join(" "),
    })
}

/// `score: 7` or `score = 7` in free text.
fn written_score(text: &str) -> Option<f64> {
    let lower = text.to_lowercase();
    let at = lower.find("score")?;
    let rest =
        lower[at + 5..].trim_start_matches(|c: char| c == '"' || c == '\'' || c.is_whitespace());
    let rest = rest.strip_prefix(':').or_else(|| rest.strip_prefix('='))?;
    let digits: String = rest
        .trim_start()
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    digits.parse().ok()
}

/// The stage that writes a judge's score into each record's `quality` field:
/// `{"score": 7, "reason": …, "judge": {"model", "endpoint", "input"}}`, or `score: null` with
/// `error` when the judge never gave one.
pub struct Judge {
    /// The judge's server.
    pub client: Client,
    /// The judge's name on it.
    pub model: String,
    /// What the judge is shown.
    pub input: Input,
    /// Which text is judged.
    pub judged: Judged,
    /// The judge's sampling temperature (the authors use 0.1).
    pub temperature: f64,
    /// The sampler's seed.
    pub seed: u64,
    /// The most tokens of an answer.
    pub max_tokens: usize,
    /// The rubric, instead of vti's.
    pub rubric: Option<String>,
    /// The answer's form asked for.
    pub format: Format,
    /// Requests in flight at once.
    pub concurrency: usize,
}

impl Judge {
    /// The request that asks about `record`.
    pub fn request(&self, record: &Record, work: &Path) -> Result<ChatRequest> {
        let unusable = |message: &str| Error::Unusable {
            id: record.id.clone(),
            message: message.into(),
        };
        let instruction = match self.judged {
            Judged::Instruction => record.instruction.as_deref(),
            Judged::Reference => match record.references.as_slice() {
                [one] => Some(one.as_str()),
                [] => None,
                many => {
                    return Err(unusable(&format!(
                        "has {} references; judge one per record (vti dataset import --group episode)",
                        many.len()
                    )));
                }
            },
        }
        .filter(|t| !t.trim().is_empty())
        .ok_or_else(|| match self.judged {
            Judged::Instruction => unusable("has no instruction to judge"),
            Judged::Reference => unusable("has no reference to judge"),
        })?;
        let mut text = String::new();
        if self.input != Input::Instruction {
            let events = record
                .events
                .as_deref()
                .filter(|e| !e.is_empty())
                .ok_or_else(|| unusable("has no events (run vti keyframes), or judge with --judge-input instruction"))?;
            text.push_str("The route, step by step:\n");
            for (i, e) in events.iter().enumerate() {
                text.push_str(&format!("[Action {}: {}]\n", i + 1, e.text));
            }
            text.push('\n');
        }
        text.push_str(&format!("The instruction: \"{instruction}\""));
        let mut parts = Vec::new();
        if self.input == Input::Images {
            let keyframes = record
                .keyframes
                .as_deref()
                .filter(|k| !k.is_empty())
                .ok_or_else(|| unusable("has no keyframes to show the judge"))?;
            record.keyframe_events().map_err(|why| unusable(&why))?;
            parts.push(ContentPart::Text {
                text: "The keyframes of the walk, in order:".into(),
            });
            for (k, kf) in keyframes.iter().enumerate() {
                let file = kf
                    .image
                    .as_deref()
                    .or(kf.overlay.as_deref())
                    .ok_or_else(|| unusable(&format!("keyframe {k} has no image")))?;
                let path = workdir::resolve(work, file);
                let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
                let mime = if file.ends_with(".jpg") || file.ends_with(".jpeg") {
                    "image/jpeg"
                } else {
                    "image/png"
                };
                parts.push(ContentPart::ImageUrl {
                    image_url: ImageUrl {
                        url: data_url(mime, &bytes),
                        detail: None,
                    },
                });
            }
        }
        parts.push(ContentPart::Text { text });
        let content = match parts.as_slice() {
            [ContentPart::Text { text }] => Content::Text(text.clone()),
            _ => Content::Parts(parts),
        };
        Ok(ChatRequest {
            model: self.model.clone(),
            messages: vec![
                Message {
                    role: "system".into(),
                    content: Content::Text(self.rubric.as_deref().unwrap_or(RUBRIC).to_string()),
                },
                Message {
                    role: "user".into(),
                    content,
                },
            ],
            temperature: Some(self.temperature),
            top_p: None,
            seed: Some(self.seed),
            max_tokens: Some(self.max_tokens),
            max_completion_tokens: None,
            n: None,
            stream: None,
            stream_options: None,
            response_format: self.format.body(),
            vti: None,
        })
    }

    fn input_name(&self) -> &'static str {
        match self.input {
            Input::Route => "route",
            Input::Instruction => "instruction",
            Input::Images => "images",
        }
    }
}

/// The score a record's `quality` field holds, `None` when unscored or not judged.
pub fn score_of(record: &Record) -> Option<u8> {
    record
        .extra
        .get("quality")?
        .get("score")?
        .as_u64()
        .and_then(|s| u8::try_from(s).ok())
}

impl Stage for Judge {
    fn apply(&mut self, record: &mut Record, cx: &Context) -> Result<()> {
        let quality = self.quality(record, cx.workdir)?;
        record.extra.insert("quality".into(), quality);
        Ok(())
    }

    /// Up to `concurrency` records judged at once.
    fn apply_batch(&mut self, records: &mut [&mut Record], cx: &Context) -> Vec<Result<()>> {
        let this: &Judge = self;
        let qualities =
            crate::parallel::map_on(records, this.concurrency, |r| this.quality(r, cx.workdir));
        records
            .iter_mut()
            .zip(qualities)
            .map(|(r, q)| q.map(|q| drop(r.extra.insert("quality".into(), q))))
            .collect()
    }
}

impl Judge {
    /// The judge's verdict on `record`, its `quality` field: a score and a reason, or no score
    /// and why.
    fn quality(&self, record: &Record, work: &Path) -> Result<Value> {
        let req = self.request(record, work)?;
        let answer = self
            .client
            .complete(&req, &|a: &ChatResponse| verdict(a.text()?).map(|_| ()));
        let judge =
            json!({"model": self.model, "endpoint": self.client.url(), "input": self.input_name()});
        Ok(match answer {
            Ok(done) => {
                let v = done
                    .response
                    .text()
                    .map_err(|e| e.to_string())
                    .and_then(verdict);
                match v {
                    Ok(v) => json!({"score": v.score, "reason": v.reason, "judge": judge}),
                    Err(e) => json!({"score": null, "error": e, "judge": judge}),
                }
            }
            Err(e) => json!({"score": null, "error": e.to_string(), "judge": judge}),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_are_read_from_json_fenced_or_written_out() {
        assert_eq!(
            verdict(r#"{"score": 7, "reason": "Clear stop."}"#),
            Ok(Verdict {
                score: 7,
                reason: "Clear stop.".into()
            })
        );
        assert_eq!(
            verdict("```json\n{\"score\": \"9\", \"reason\": \"ok\"}\n```").map(|v| v.score),
            Ok(9)
        );
        assert_eq!(verdict("Score: 4. Too vague.").map(|v| v.score), Ok(4));
        assert_eq!(verdict("I'd say score = 10").map(|v| v.score), Ok(10));
        assert_eq!(verdict(" 8\n").map(|v| v.score), Ok(8));
    }

    #[test]
    fn answers_without_a_valid_score_are_refused_not_guessed() {
        for bad in [
            "",
            "It is a fine instruction.",
            r#"{"reason": "no score"}"#,
            r#"{"score": 0}"#,
            r#"{"score": 11}"#,
            r#"{"score": 6.5}"#,
            "score: high",
            "7 or 8",
        ] {
            assert!(verdict(bad).is_err(), "{bad:?} gave a score");
        }
    }

    #[test]
    fn each_format_spells_the_verdicts_schema_as_its_servers_read_it() {
        assert_eq!(Format::None.body(), None);
        assert_eq!(
            Format::JsonObject.body(),
            Some(json!({"type": "json_object"}))
        );
        let strict = Format::JsonSchema.body().unwrap();
        assert_eq!(strict["type"], "json_schema");
        assert_eq!(strict["json_schema"]["strict"], true);
        let llama = Format::JsonObjectSchema.body().unwrap();
        assert_eq!(llama["type"], "json_object");
        for schema in [&strict["json_schema"]["schema"], &llama["schema"]] {
            let scores: Vec<u64> = schema["properties"]["score"]["enum"]
                .as_array()
                .unwrap()
                .iter()
                .filter_map(Value::as_u64)
                .collect();
            assert_eq!(scores, (1..=10).collect::<Vec<_>>());
            assert_eq!(schema["required"], json!(["reason", "score"]));
        }
    }
}
