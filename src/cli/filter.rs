//! `vti filter`: quality filtering by a judge model (the paper's QF).

use std::cell::RefCell;
use std::path::PathBuf;

use anyhow::Context as _;

use crate::io::Output;
use crate::judge::{self, Format, Input, Judge, Judged};
use crate::openai::client::Client;
use crate::stage::Pipeline;

use super::args::EndpointArgs;

pub(super) const HELP: &str = "\
Asks a judge model behind an OpenAI-compatible server (--endpoint, --api-model) to score each
record's instruction from 1 to 10 (the authors' scale) with vti's rubric: are the moves those of
the route, in order and to the right side; does it name things to recognise the way by; does it
cover the walk and say where to stop, in fluent sentences. The score and the judge's reason go
into the record's `quality` field ({\"score\", \"reason\", \"judge\"}).

--judge-input route (the default) shows the judge the instruction and the route (the events'
[Action i: ...] texts); instruction shows the instruction alone, as the authors' text-only judge
does; images adds the keyframes. An answer without a valid score is asked again (up to
--retries); one that never gives one leaves the record unscored (score null, with the error) -
a score is never guessed.

Without --threshold every record is written with its score. With it, records scored at least
the threshold are written (the authors keep 6 and up) and the others - the unscored too - go to
--rejected when given. Answers are cached (--api-cache), so a rerun with another threshold
asks nothing again.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti filter --endpoint http://127.0.0.1:8080/v1 --api-model judge described.jsonl > scored.jsonl
  vti filter --endpoint https://api.openai.com/v1 --api-model gpt-5.4 \\
    --api-key-env OPENAI_API_KEY --threshold 6 --rejected dropped.jsonl train.jsonl > kept.jsonl
  # The authors' reading: R2R-CE's human training instructions, text only, keep 6 and up:
  vti dataset import r2r-ce --episodes train.json.gz | vti filter --judge-text reference \
    --judge-input instruction --threshold 6 --endpoint URL --api-model qwen3-max > kept.jsonl";

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Record files (JSON Lines, optionally gzipped); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// Keep only records scored at least this.
    #[arg(long, value_name = "SCORE", value_parser = clap::value_parser!(u8).range(1..=10))]
    threshold: Option<u8>,
    /// Write the records --threshold drops, unscored ones included, to this file.
    #[arg(long, value_name = "FILE", requires = "threshold")]
    rejected: Option<PathBuf>,
    /// What the judge is shown.
    #[arg(long, value_enum, default_value = "route")]
    judge_input: Input,
    /// Which text is judged: a speaker's instruction, or the record's one reference (a
    /// dataset's human instruction, from `vti dataset import --group episode`).
    #[arg(long, value_enum, default_value = "instruction")]
    judge_text: Judged,
    /// The judge's sampling temperature (the authors use 0.1).
    #[arg(long, value_name = "T", default_value_t = 0.1)]
    temperature: f64,
    /// Seeds the judge's sampler, where the server honours it.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The most tokens of an answer.
    #[arg(long, value_name = "N", default_value_t = 512)]
    max_tokens: usize,
    /// The answer's form asked of the server (`response_format`): a schema makes a small judge
    /// give a score; json-schema is OpenAI's, vLLM's and SGLang's spelling, json-object-schema
    /// llama-cpp-python's.
    #[arg(long, value_enum, default_value = "none")]
    response_format: Format,
    /// The rubric (the judge's system message), from a file, instead of vti's.
    #[arg(long, value_name = "FILE")]
    rubric_file: Option<PathBuf>,
    /// Write to this file (atomically) instead of stdout.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    #[command(flatten)]
    endpoint: EndpointArgs,
}

pub(super) fn run(args: Args, g: &super::Globals) -> anyhow::Result<()> {
    let (client, model) = args.endpoint.options("vti filter")?;
    if !(args.temperature.is_finite() && args.temperature >= 0.0) || args.max_tokens == 0 {
        anyhow::bail!("--temperature must be a number of 0 or more and --max-tokens at least 1");
    }
    let rubric = match &args.rubric_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read the rubric {}", p.display()))?;
            if text.trim().is_empty() {
                anyhow::bail!("the rubric {} is empty", p.display());
            }
            Some(text.trim_end().to_string())
        }
        None => None,
    };
    let judge = Judge {
        client: Client::new(client),
        model,
        input: args.judge_input,
        judged: args.judge_text,
        temperature: args.temperature,
        seed: args.seed,
        max_tokens: args.max_tokens,
        rubric,
        format: args.response_format,
        concurrency: args.endpoint.concurrency(),
    };
    let mut pipeline =
        Pipeline::records(vec![Box::new(judge)]).batched(args.endpoint.concurrency() * 4);
    let rejected = RefCell::new(
        args.rejected
            .as_deref()
            .map(|p| Output::create(Some(p)))
            .transpose()?,
    );
    let tally = RefCell::new([0usize; 3]); // kept, dropped, unscored
    let threshold = args.threshold;
    let ran = super::run_pipeline(
        g,
        &g.workdir(),
        &args.inputs,
        &mut pipeline,
        args.output.as_deref(),
        &|out, r| {
            let score = judge::score_of(r);
            let mut t = tally.borrow_mut();
            if score.is_none() {
                t[2] += 1;
            }
            match (threshold, score) {
                (None, _) => {
                    t[0] += 1;
                    out.record(r)
                }
                (Some(min), Some(s)) if s >= min => {
                    t[0] += 1;
                    out.record(r)
                }
                _ => {
                    t[1] += 1;
                    match rejected.borrow_mut().as_mut() {
                        Some(o) => o.record(r),
                        None => Ok(()),
                    }
                }
            }
        },
    );
    if let Some(o) = rejected.into_inner() {
        o.finish()?;
    }
    let [kept, dropped, unscored] = tally.into_inner();
    eprintln!(
        "vti filter: {kept} written, {dropped} dropped{}, {unscored} unscored",
        threshold
            .map(|t| format!(" (score below {t} or none)"))
            .unwrap_or_default()
    );
    ran
}
