//! `vti eval`: the standard instruction metrics.

use std::path::PathBuf;

use anyhow::{Context, bail};
use serde_json::{Value, json};

use super::locate;
use crate::datasets::predictions;
use crate::io::Output;
use crate::metrics::corpus::{self, Report, Score};
use crate::metrics::faithfulness;

pub(super) const HELP: &str = "\
Scores generated instructions against human references with BLEU-1..4, METEOR, ROUGE-L, CIDEr-D
and SPICE, computed as the coco-caption toolkit (pycocoevalcap 1.2) computes them: texts are
whitespace-normalised and PTB-tokenised (see `vti tokenize`), BLEU is aggregated from summed
n-gram statistics with the closest reference length, ROUGE-L and CIDEr-D are means of item
scores, and CIDEr-D's document frequencies come from the evaluated references. BLEU, ROUGE-L and
CIDEr-D equal the toolkit's values exactly. METEOR 1.5 is computed natively (normalisation,
exact/stem/synonym/paraphrase matching, the jar's beam-search alignment and its corpus
aggregation, which sums statistics) from the WordNet and paraphrase data of pycocoevalcap's
meteor/ folder (meteor-1.5.jar and data/paraphrase-en.gz), taken from --meteor-data, else
VTI_METEOR_DATA, else meteor/ in vti's data directory (${XDG_DATA_HOME:-~/.local/share}/vti,
which scripts/setup.sh fills); a folder named by the flag or the variable that lacks the data is
reported, not replaced. The first run turns the data into compact tables cached in
${XDG_CACHE_HOME:-~/.cache}/vti. Without the data METEOR is reported as unavailable. SPICE runs
the official jar when it is set up (--spice-jar, else VTI_SPICE_JAR, else spice/spice-1.0.jar in
the data directory; with Stanford CoreNLP 3.6.0 in lib/ beside the jar and `java` on PATH; see
the README) and is otherwise reported as unavailable with the reason, never as 0.

Inputs: vti records (JSON Lines with `instruction` and `references`, e.g. from
`vti describe --format jsonl`), or the authors' evaluator format (a JSON list of
{prediction, references}). With --references, references come from an R2R-style file
([{path_id, instructions}]) by trajectory id instead. Several inputs are scored as one corpus.
Follow the standard protocol by giving one item per trajectory with all of its instructions as
references (`vti dataset import … --group trajectory`).

When every input record has events (records from vti describe do), vti's own turn faithfulness
is reported too (Turns): for each item, 1 minus the edit distance between the turn directions the
instruction names (left, right, around, in order) and the turns its events make (a net rotation
of at least --min-turn-deg), over the longer sequence's length; the mean over items.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti describe --format jsonl trajectories.jsonl > predictions.jsonl
  vti eval predictions.jsonl
  vti eval --format json --per-item scores.jsonl predictions.jsonl
  vti eval --references R2R_val_unseen.json predictions.json";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    /// A table for people.
    Table,
    /// One JSON object: a key per metric (null when unavailable) and the item count.
    Json,
}

#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Prediction files (JSON Lines records or a JSON list); `-` or nothing reads stdin.
    #[arg(value_name = "INPUT")]
    inputs: Vec<PathBuf>,
    /// R2R-style references file ([{path_id, instructions}]) to join by trajectory id.
    #[arg(long, value_name = "FILE")]
    references: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    format: Format,
    /// Also write per-item scores as JSON Lines to this file.
    #[arg(long, value_name = "FILE")]
    per_item: Option<PathBuf>,
    /// METEOR's data: a folder with meteor-1.5.jar and data/paraphrase-en.gz, like pycocoevalcap's meteor/ [env: VTI_METEOR_DATA; default: meteor/ in vti's data directory].
    #[arg(long, value_name = "DIR")]
    meteor_data: Option<PathBuf>,
    /// SPICE's jar (spice-1.0.jar, with CoreNLP 3.6.0 in lib/ beside it) [env: VTI_SPICE_JAR; default: spice/spice-1.0.jar in vti's data directory].
    #[arg(long, value_name = "JAR")]
    spice_jar: Option<PathBuf>,
    /// Cut every tokenised text to N words before SPICE (the authors' protocol: 100; 150 for RxR).
    #[arg(long, value_name = "N")]
    max_words: Option<usize>,
    /// For turn faithfulness, an event turns when it rotates at least this many degrees.
    #[arg(long, value_name = "DEG", default_value_t = 30.0)]
    min_turn_deg: f64,
}

const NAMES: [&str; 8] = [
    "BLEU-1", "BLEU-2", "BLEU-3", "BLEU-4", "METEOR", "ROUGE-L", "CIDEr", "SPICE",
];

fn values(r: &Report) -> [Score; 8] {
    let v = Score::Value;
    [
        v(r.bleu[0]),
        v(r.bleu[1]),
        v(r.bleu[2]),
        v(r.bleu[3]),
        r.meteor.clone(),
        v(r.rouge_l),
        v(r.cider),
        r.spice.clone(),
    ]
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    std::thread::spawn(crate::metrics::ptb::warm_up);
    let refs = args
        .references
        .as_deref()
        .map(predictions::read_references)
        .transpose()?;
    let inputs = crate::io::or_stdin(args.inputs);
    let mut items = Vec::new();
    for path in &inputs {
        items.extend(predictions::read_items(path, refs.as_ref())?);
    }
    let meteor = locate::meteor_data(args.meteor_data.as_deref())
        .to_result()
        .map(|dir| corpus::MeteorSource::Data {
            dir: dir.to_path_buf(),
            cache: locate::cache_dir(),
        });
    let opts = corpus::Options {
        meteor,
        spice: locate::spice(args.spice_jar.as_deref()).setup(),
        max_words: args.max_words,
    };
    let Some(report) = corpus::evaluate(&items, &opts) else {
        bail!("nothing to evaluate: the input has no items");
    };
    // Turn faithfulness, when every item knows its turns.
    let turns: Option<Vec<f64>> = items
        .iter()
        .map(|i| {
            let t = i.turns.as_ref()?;
            Some(faithfulness::score(&i.candidate, t, args.min_turn_deg))
        })
        .collect();
    let mean_turns = turns
        .as_ref()
        .map(|t| t.iter().sum::<f64>() / t.len() as f64);

    if let Some(path) = &args.per_item {
        let mut out = Output::create(Some(path))?;
        for (k, s) in report.per_item.iter().enumerate() {
            let mut row = json!({
                "id": s.id, "BLEU-1": s.bleu[0], "BLEU-2": s.bleu[1], "BLEU-3": s.bleu[2], "BLEU-4": s.bleu[3],
                "METEOR": s.meteor, "ROUGE-L": s.rouge_l, "CIDEr": s.cider, "SPICE": s.spice,
            });
            if let Some(t) = &turns {
                row["Turns"] = json!(t[k]);
            }
            out.line(&row.to_string())?;
        }
        out.finish()
            .with_context(|| format!("writing {}", path.display()))?;
    }

    let mut out = Output::create(None)?;
    match args.format {
        Format::Json => {
            let mut obj = serde_json::Map::new();
            let mut unavailable = serde_json::Map::new();
            for (name, score) in NAMES.iter().zip(values(&report)) {
                match score {
                    Score::Value(v) => obj.insert(name.to_string(), json!(v)),
                    Score::Unavailable(why) => {
                        unavailable.insert(name.to_string(), Value::String(why.to_string()));
                        obj.insert(name.to_string(), Value::Null)
                    }
                };
            }
            if let Some(t) = mean_turns {
                obj.insert("Turns".into(), json!(t));
            }
            obj.insert("items".into(), json!(report.items));
            obj.insert("unavailable".into(), Value::Object(unavailable));
            out.line(&Value::Object(obj).to_string())?;
        }
        Format::Table => {
            for (name, score) in NAMES.iter().zip(values(&report)) {
                match score {
                    Score::Value(v) => out.line(&format!("{name:<8} {v:.4}"))?,
                    Score::Unavailable(why) => {
                        out.line(&format!("{name:<8} unavailable: {why}"))?
                    }
                }
            }
            if let Some(t) = mean_turns {
                out.line(&format!("{:<8} {t:.4}", "Turns"))?;
            }
            out.line(&format!("{:<8} {}", "items", report.items))?;
        }
    }
    out.finish()?;
    Ok(())
}
