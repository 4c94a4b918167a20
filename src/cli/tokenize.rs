//! `vti tokenize`: the tokens the metrics see.

use std::io::BufRead;
use std::path::PathBuf;

use crate::io::{Output, open_input};
use crate::metrics::ptb;

pub(super) const HELP: &str = "\
Prints each input line as the metrics see it: tokenised like the coco-caption toolkit's PTB
tokenizer (CoreNLP 3.4.1 PTBTokenizer -preserveLines -lowerCase), with the punctuation tokens the
toolkit drops removed. With --raw, prints the PTB tokens themselves (case kept, nothing dropped).";

pub(super) const EXAMPLES: &str = "\
Examples:
  echo \"Don't stop (near the sofa); walk 3.5m.\" | vti tokenize
  vti tokenize --raw instructions.txt";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Text files, one sentence per line; `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Print the PTB tokens without lower-casing or dropping punctuation.
    #[arg(long)]
    raw: bool,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let inputs = crate::io::or_stdin(args.inputs);
    let mut lines = Vec::new();
    for path in &inputs {
        for line in open_input(path)?.lines() {
            lines.push(line.map_err(|e| crate::Error::io(path, e))?);
        }
    }
    let mut out = Output::create(None)?;
    if args.raw {
        for line in &lines {
            let toks: Vec<String> = ptb::tokenize(line)
                .into_iter()
                .filter_map(|t| match t {
                    ptb::Token::Word(w) => Some(w),
                    ptb::Token::Newline => None,
                })
                .collect();
            out.line(&toks.join(" "))?;
        }
    } else {
        for t in ptb::tokenize_captions(&lines) {
            out.line(&t)?;
        }
    }
    out.finish()?;
    Ok(())
}
