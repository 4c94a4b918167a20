//! Answers kept on disk under a hash of what was asked (the endpoint and the request body, never
//! the key), so a rerun of the same requests costs nothing and an interrupted run finishes only
//! what is left.

use std::io;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::ChatResponse;

/// A folder of cached answers, one JSON file per request.
#[derive(Debug, Clone)]
pub struct Cache {
    dir: PathBuf,
}

impl Cache {
    /// A cache in `dir` (made when the first answer is kept).
    pub fn new(dir: impl Into<PathBuf>) -> Cache {
        Cache { dir: dir.into() }
    }

    /// Its folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The key of a request `body` sent to `url`.
    pub fn key(url: &str, body: &[u8]) -> String {
        let mut h = Sha256::new();
        h.update(url.as_bytes());
        h.update(b"\n");
        h.update(body);
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    fn path(&self, key: &str) -> PathBuf {
        self.dir.join(&key[..2]).join(format!("{key}.json"))
    }

    /// The answer kept for `key`. A file that does not read as an answer (a disk filled up by
    /// something else) counts as absent and is replaced by the next answer.
    pub fn get(&self, key: &str) -> Option<ChatResponse> {
        let text = std::fs::read(self.path(key)).ok()?;
        serde_json::from_slice(&text).ok()
    }

    /// Keeps `answer` for `key`, whole or not at all (written aside, then renamed).
    pub fn put(&self, key: &str, answer: &ChatResponse) -> io::Result<()> {
        let path = self.path(key);
        let dir = path.parent().unwrap_or(&self.dir);
        std::fs::create_dir_all(dir)?;
        let tmp = dir.join(format!(".{key}.{}.tmp", std::process::id()));
        let bytes = serde_json::to_vec(answer).map_err(io::Error::other)?;
        std::fs::write(&tmp, bytes)?;
        std::fs::rename(&tmp, &path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_answer_is_found_under_its_request_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let cache = Cache::new(dir.path().join("c"));
        let a = Cache::key("http://h/v1/chat/completions", b"{\"x\":1}");
        let b = Cache::key("http://other/v1/chat/completions", b"{\"x\":1}");
        assert_ne!(a, b);
        assert_eq!(a.len(), 64);
        let answer: ChatResponse = serde_json::from_str(
            r#"{"choices":[{"message":{"role":"assistant","content":"Stop."}}]}"#,
        )
        .unwrap();
        assert!(cache.get(&a).is_none());
        cache.put(&a, &answer).unwrap();
        assert_eq!(cache.get(&a), Some(answer));
        assert!(cache.get(&b).is_none());
        std::fs::write(cache.path(&b), "{trunc").unwrap_or(());
        assert!(cache.get(&b).is_none());
    }
}
