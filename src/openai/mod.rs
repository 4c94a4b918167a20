//! OpenAI-compatible chat completions: the wire format that vLLM, SGLang, llama.cpp's server,
//! OpenAI, Gemini's compatibility endpoint and Qwen's speak, and that `vti serve` answers.
//!
//! Only the part of the protocol vti uses is modelled: one non-streamed completion per request,
//! messages whose content is a string or a list of text and `image_url` parts (images as
//! base64 `data:` URLs), and the sampling fields. Unknown response fields are ignored, so any
//! of those servers' answers parse. vti's own extension, [`VtiExtension`], travels in the
//! request's `vti` field and is sent only to servers that understand it (`vti serve`).

pub mod cache;
pub mod client;

use base64::Engine;
use serde::{Deserialize, Serialize};

/// A `POST /v1/chat/completions` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatRequest {
    /// The model's name on the server.
    pub model: String,
    /// The conversation, oldest first.
    pub messages: Vec<Message>,
    /// 0: greedy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// Nucleus sampling's mass.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_p: Option<f64>,
    /// The sampler's seed (servers that honour it give the same answer for the same seed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The most tokens of the answer (the older name, which every server reads).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_tokens: Option<usize>,
    /// The most tokens of the answer (OpenAI's newer name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_completion_tokens: Option<usize>,
    /// How many answers (choices); vti asks for one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub n: Option<usize>,
    /// Streaming: the answer as server-sent events of chunks (vti's clients do not ask for it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream: Option<bool>,
    /// Streaming's options (`{"include_usage": true}` adds a last chunk with the usage).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stream_options: Option<serde_json::Value>,
    /// The answer's form (`{"type": "json_object"}`, a JSON schema, …), as the server spells
    /// it: servers differ ([`crate::judge::Format`]); `vti serve` takes only `text`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub response_format: Option<serde_json::Value>,
    /// vti's extension (VTMod's masks, or the record to draw them from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vti: Option<VtiExtension>,
}

/// One message of the conversation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Message {
    /// `system`, `user` or `assistant`.
    pub role: String,
    /// Its text, or its parts.
    pub content: Content,
}

/// A message's content: plain text or a list of parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Content {
    /// Text only.
    Text(String),
    /// Text and images, in order.
    Parts(Vec<ContentPart>),
}

/// One part of a message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ContentPart {
    /// A piece of text.
    Text {
        /// The text.
        text: String,
    },
    /// An image.
    ImageUrl {
        /// Where it is (vti sends and accepts `data:` URLs only).
        image_url: ImageUrl,
    },
}

/// An image part's address.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageUrl {
    /// A `data:image/png;base64,…` or `data:image/jpeg;base64,…` URL.
    pub url: String,
    /// OpenAI's resolution hint (`low`, `high`, `auto`); passed on, not used by `vti serve`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

/// vti's extension of a request: what VTMod reads besides the frames.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VtiExtension {
    /// One entry per image part of the request, in order: that frame's trajectory-prompt mask as
    /// a PNG `data:` URL (red, green, blue channels are VTMod's three masks: a channel value
    /// above 127 is 1), or `null` for a frame without one (VTMod then reads an empty mask).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masks: Option<Vec<Option<String>>>,
    /// A vti record (with events, keyframes and poses) whose masks the server draws itself;
    /// used when `masks` is absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<serde_json::Value>,
}

/// A chat completion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChatResponse {
    /// The server's id of the completion.
    #[serde(default)]
    pub id: String,
    /// `chat.completion`.
    #[serde(default)]
    pub object: String,
    /// Unix time of the answer.
    #[serde(default)]
    pub created: u64,
    /// The model that answered.
    #[serde(default)]
    pub model: String,
    /// The answers (vti asks for one).
    pub choices: Vec<Choice>,
    /// Tokens read and written, when the server counts them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub usage: Option<Usage>,
}

/// One answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Its position.
    #[serde(default)]
    pub index: usize,
    /// The assistant's message.
    pub message: AnswerMessage,
    /// `stop` (the model ended it) or `length` (it ran into the token limit).
    #[serde(default)]
    pub finish_reason: Option<String>,
}

/// The assistant's message in an answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnswerMessage {
    /// `assistant`.
    #[serde(default)]
    pub role: String,
    /// The text (`null` from some servers when the model wrote nothing).
    #[serde(default)]
    pub content: Option<String>,
}

/// Token counts of a completion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Usage {
    /// Tokens of the prompt, images included.
    #[serde(default)]
    pub prompt_tokens: u64,
    /// Tokens of the answer.
    #[serde(default)]
    pub completion_tokens: u64,
    /// Both.
    #[serde(default)]
    pub total_tokens: u64,
}

impl std::ops::AddAssign for Usage {
    fn add_assign(&mut self, o: Usage) {
        self.prompt_tokens += o.prompt_tokens;
        self.completion_tokens += o.completion_tokens;
        self.total_tokens += o.total_tokens;
    }
}

/// An error answer: `{"error": {"message": …, "type": …}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorResponse {
    /// What went wrong.
    pub error: ErrorBody,
}

/// The body of an error answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    /// For people.
    pub message: String,
    /// A class of error (`invalid_request_error`, `server_error`, …).
    #[serde(rename = "type", default)]
    pub kind: String,
    /// A machine-readable code, when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<String>,
}

/// `GET /v1/models`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelList {
    /// `list`.
    pub object: String,
    /// The models served.
    pub data: Vec<ModelCard>,
}

/// One served model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// Its name, as requests give it in `model`.
    pub id: String,
    /// `model`.
    pub object: String,
    /// Unix time it was loaded.
    pub created: u64,
    /// Who serves it.
    pub owned_by: String,
}

impl ChatResponse {
    /// The first answer's text, or why there is none.
    pub fn text(&self) -> Result<&str, String> {
        let choice = self
            .choices
            .first()
            .ok_or_else(|| "the answer has no choices".to_string())?;
        choice
            .message
            .content
            .as_deref()
            .ok_or_else(|| "the answer's message has no content".to_string())
    }
}

/// `bytes` of an image of type `mime` (`image/png`, `image/jpeg`) as a `data:` URL.
pub fn data_url(mime: &str, bytes: &[u8]) -> String {
    format!(
        "data:{mime};base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

/// The type and bytes of a base64 `data:` URL, or why it is not one.
pub fn parse_data_url(url: &str) -> Result<(String, Vec<u8>), String> {
    let rest = url
        .strip_prefix("data:")
        .ok_or_else(|| "only data: URLs are accepted for images".to_string())?;
    let (head, payload) = rest
        .split_once(',')
        .ok_or_else(|| "the data: URL has no comma".to_string())?;
    let mime = head
        .strip_suffix(";base64")
        .ok_or_else(|| "the data: URL is not base64".to_string())?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(payload.trim())
        .map_err(|e| format!("the data: URL's base64 is invalid: {e}"))?;
    Ok((mime.to_string(), bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_with_text_and_image_parts_reads_back_as_written() {
        let req = ChatRequest {
            model: "m".into(),
            messages: vec![
                Message {
                    role: "system".into(),
                    content: Content::Text("Be brief.".into()),
                },
                Message {
                    role: "user".into(),
                    content: Content::Parts(vec![
                        ContentPart::Text { text: "Go.".into() },
                        ContentPart::ImageUrl {
                            image_url: ImageUrl {
                                url: data_url("image/png", b"\x89PNG"),
                                detail: None,
                            },
                        },
                    ]),
                },
            ],
            temperature: Some(0.0),
            top_p: None,
            seed: Some(7),
            max_tokens: Some(20),
            max_completion_tokens: None,
            n: None,
            stream: None,
            stream_options: None,
            response_format: None,
            vti: Some(VtiExtension {
                masks: Some(vec![None]),
                record: None,
            }),
        };
        let json = serde_json::to_string(&req).unwrap();
        assert!(json.contains(r#""type":"image_url""#), "{json}");
        assert!(json.contains(r#""content":"Be brief.""#), "{json}");
        assert_eq!(serde_json::from_str::<ChatRequest>(&json).unwrap(), req);
    }

    #[test]
    fn answers_from_other_servers_parse_and_say_what_is_missing() {
        // llama.cpp's shape: extra fields, `usage`, a null logprobs.
        let a: ChatResponse = serde_json::from_str(
            r#"{"id":"x","object":"chat.completion","created":1,"model":"s",
                "system_fingerprint":"b1","choices":[{"index":0,"logprobs":null,
                "message":{"role":"assistant","content":"Turn left."},"finish_reason":"stop"}],
                "usage":{"prompt_tokens":5,"completion_tokens":3,"total_tokens":8}}"#,
        )
        .unwrap();
        assert_eq!(a.text(), Ok("Turn left."));
        assert_eq!(a.usage.unwrap().total_tokens, 8);
        let empty: ChatResponse = serde_json::from_str(r#"{"choices":[]}"#).unwrap();
        assert!(empty.text().unwrap_err().contains("no choices"));
        assert!(serde_json::from_str::<ChatResponse>(r#"{"id":"x"}"#).is_err());
    }

    #[test]
    fn data_urls_round_trip_and_others_are_refused() {
        let url = data_url("image/jpeg", &[1, 2, 3, 250]);
        assert_eq!(
            parse_data_url(&url).unwrap(),
            ("image/jpeg".to_string(), vec![1, 2, 3, 250])
        );
        assert!(parse_data_url("https://example.com/a.png").is_err());
        assert!(parse_data_url("data:image/png;base64,@@@").is_err());
        assert!(parse_data_url("data:image/png,abc").is_err());
    }
}
