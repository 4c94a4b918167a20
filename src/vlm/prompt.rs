//! The checkpoint's tokenizer (`tokenizer.json`) and the chat prompt: Qwen3-VL's ChatML template,
//! for vti's own prompt a single user turn and no system turn, the paper's interleaved layout
//! inside it; `vti serve` renders a client's whole conversation with the same template.

use std::path::Path;

use super::VlmError;
use super::config::Config;

/// One piece of the user turn.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// Text, as it is.
    Text(String),
    /// An image that gives this many tokens to the text decoder.
    Image(usize),
}

/// Who speaks a turn of the conversation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Instructions to the model.
    System,
    /// The person asking (the only role whose turns may hold images).
    User,
    /// The model's earlier answers.
    Assistant,
}

impl Role {
    /// The role's name in the template (`system`, `user`, `assistant`).
    pub fn name(self) -> &'static str {
        match self {
            Role::System => "system",
            Role::User => "user",
            Role::Assistant => "assistant",
        }
    }
}

/// One turn of a conversation.
#[derive(Debug, Clone, PartialEq)]
pub struct Turn {
    /// Who speaks.
    pub role: Role,
    /// What is said, in order.
    pub parts: Vec<Part>,
}

/// A tokenizer with the special tokens the prompt needs.
#[derive(Clone)]
pub struct Tokenizer {
    inner: tokenizers::Tokenizer,
    /// Ids that end an answer (`<|im_end|>`, `<|endoftext|>`).
    pub stop: Vec<u32>,
}

impl Tokenizer {
    /// Reads `tokenizer.json` in `dir` and checks that its special tokens have the ids `config`
    /// gives them.
    pub fn for_checkpoint(dir: &Path, config: &Config) -> Result<Tokenizer, VlmError> {
        let path = dir.join("tokenizer.json");
        let bad = |message: String| VlmError::Config {
            path: path.clone(),
            message,
        };
        let inner = tokenizers::Tokenizer::from_file(&path).map_err(|e| bad(e.to_string()))?;
        let id = |name: &str| {
            inner
                .token_to_id(name)
                .ok_or_else(|| bad(format!("has no {name} token")))
        };
        for (name, want) in [
            ("<|image_pad|>", config.image_token_id),
            ("<|vision_start|>", config.vision_start_token_id),
            ("<|vision_end|>", config.vision_end_token_id),
        ] {
            let got = id(name)?;
            if got != want {
                return Err(bad(format!(
                    "{name} is token {got}, but config.json says {want}"
                )));
            }
        }
        id("<|im_start|>")?;
        check_chat_template(dir)?;
        let mut stop = vec![id("<|im_end|>")?];
        stop.extend(inner.token_to_id("<|endoftext|>"));
        Ok(Tokenizer { inner, stop })
    }

    /// The ids of `text`, special tokens written in it included.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, VlmError> {
        self.inner
            .encode(text, false)
            .map(|e| e.get_ids().to_vec())
            .map_err(|e| VlmError::Input(format!("cannot tokenise the prompt: {e}")))
    }

    /// The text of `ids` without special tokens, its whitespace runs made single spaces.
    pub fn decode(&self, ids: &[u32]) -> Result<String, VlmError> {
        let text = self
            .inner
            .decode(ids, true)
            .map_err(|e| VlmError::Input(format!("cannot decode the answer: {e}")))?;
        Ok(text.split_whitespace().collect::<Vec<_>>().join(" "))
    }

    /// The ids of a whole chat prompt: one user turn made of `parts`, then the assistant's turn
    /// opened for generation.
    pub fn chat(&self, parts: &[Part]) -> Result<Vec<u32>, VlmError> {
        self.encode(&render_chat(parts))
    }

    /// The ids of a whole conversation, then the assistant's turn opened for generation.
    pub fn chat_turns(&self, turns: &[Turn]) -> Result<Vec<u32>, VlmError> {
        self.encode(&render_turns(turns))
    }

    /// The ids of the assistant's `answer` after a prompt, closed as the chat template closes a
    /// turn (`<|im_end|>` and a newline), as training appends it.
    pub fn answer(&self, answer: &str) -> Result<Vec<u32>, VlmError> {
        self.encode(&format!("{answer}<|im_end|>\n"))
    }
}

/// vti writes Qwen's ChatML prompt itself; a checkpoint whose chat template is something else
/// is refused rather than prompted wrongly.
fn check_chat_template(dir: &Path) -> Result<(), VlmError> {
    let json_template = |name: &str, key: &str| -> Option<String> {
        let text = std::fs::read_to_string(dir.join(name)).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).ok()?;
        v.get(key).map(|t| t.to_string())
    };
    let found = [
        (
            "chat_template.jinja",
            std::fs::read_to_string(dir.join("chat_template.jinja")).ok(),
        ),
        (
            "chat_template.json",
            json_template("chat_template.json", "chat_template"),
        ),
        (
            "tokenizer_config.json",
            json_template("tokenizer_config.json", "chat_template"),
        ),
    ];
    for (name, template) in found {
        if let Some(t) = template
            && !(t.contains("<|im_start|>") && t.contains("<|vision_start|>"))
        {
            return Err(VlmError::Config {
                path: dir.join(name),
                message: "the chat template is not Qwen3-VL's (vti writes <|im_start|> turns with \
                          <|vision_start|> images)"
                    .into(),
            });
        }
    }
    Ok(())
}

/// The text of the chat prompt of one user turn made of `parts`, with each image's placeholder
/// repeated for its tokens.
pub fn render_chat(parts: &[Part]) -> String {
    let mut s = String::new();
    push_turn(&mut s, Role::User, parts);
    s.push_str("<|im_start|>assistant\n");
    s
}

/// The text of the chat prompt of `turns` (as Qwen3-VL's template writes them: each turn
/// `<|im_start|>ROLE\n…<|im_end|>\n`, no system turn added), then the assistant's turn opened.
pub fn render_turns(turns: &[Turn]) -> String {
    let mut s = String::new();
    for t in turns {
        push_turn(&mut s, t.role, &t.parts);
    }
    s.push_str("<|im_start|>assistant\n");
    s
}

/// Appends one closed turn.
fn push_turn(s: &mut String, role: Role, parts: &[Part]) {
    s.push_str("<|im_start|>");
    s.push_str(role.name());
    s.push('\n');
    for p in parts {
        match p {
            Part::Text(t) => s.push_str(t),
            Part::Image(n) => {
                s.push_str("<|vision_start|>");
                s.push_str(&"<|image_pad|>".repeat(*n));
                s.push_str("<|vision_end|>");
            }
        }
    }
    s.push_str("<|im_end|>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_become_their_placeholders_between_the_texts() {
        let parts = [
            Part::Text("Write it.".into()),
            Part::Image(2),
            Part::Text("[Action 1: go forward for 2m]".into()),
            Part::Image(1),
            Part::Text("[Action 2: turn left for 90 degrees]".into()),
            Part::Image(1),
        ];
        assert_eq!(
            render_chat(&parts),
            "<|im_start|>user\nWrite it.<|vision_start|><|image_pad|><|image_pad|><|vision_end|>\
             [Action 1: go forward for 2m]<|vision_start|><|image_pad|><|vision_end|>\
             [Action 2: turn left for 90 degrees]<|vision_start|><|image_pad|><|vision_end|>\
             <|im_end|>\n<|im_start|>assistant\n"
        );
    }

    #[test]
    fn a_conversation_of_one_user_turn_is_vtis_prompt_and_others_take_their_roles() {
        let parts = vec![Part::Text("Go.".into()), Part::Image(1)];
        let one = [Turn {
            role: Role::User,
            parts: parts.clone(),
        }];
        assert_eq!(render_turns(&one), render_chat(&parts));
        let turns = [
            Turn {
                role: Role::System,
                parts: vec![Part::Text("Be brief.".into())],
            },
            Turn {
                role: Role::User,
                parts: vec![Part::Text("Hi".into())],
            },
            Turn {
                role: Role::Assistant,
                parts: vec![Part::Text("Hello.".into())],
            },
            Turn {
                role: Role::User,
                parts,
            },
        ];
        assert_eq!(
            render_turns(&turns),
            "<|im_start|>system\nBe brief.<|im_end|>\n<|im_start|>user\nHi<|im_end|>\n\
             <|im_start|>assistant\nHello.<|im_end|>\n<|im_start|>user\nGo.\
             <|vision_start|><|image_pad|><|vision_end|><|im_end|>\n<|im_start|>assistant\n"
        );
    }
}
