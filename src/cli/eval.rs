//! `vti eval`: the standard instruction metrics.

use std::path::PathBuf;

use anyhow::{Context, bail};
use serde_json::{Value, json};

use super::locate;

mod trajectory;
use crate::datasets::predictions::{self, References};
use crate::io::Output;
use crate::metrics::corpus::{self, Report, Score};
use crate::metrics::faithfulness::{self, Faithfulness, Summary};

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

When every input record has events (records from vti describe do), vti's own faithfulness is
reported too (Faithful): it reads the action content of each instruction (turns with their side
and size — slight, turn, around —, flights of stairs up or down, distances, the stop) and aligns
it, in order, with the route the record's events make: consecutive turns add up, route turns of
at least --min-turn-deg must be said (smaller ones of at least 20 degrees may be), and one stated
turn may stand for several of one side a few steps apart (\"turn around\" for two lefts). An
item's score is its right turns and flights over everything stated or due (wrong sides, missing
and invented turns and flights count against it); Faithful is the mean over items. It needs no
references. --faithfulness prints the breakdown: direction accuracy (right sides of aligned
turns), missing and invented turns, sizes, order (right turns in order over right turns in any
order), exact items, stairs, the stop and the ratio of stated to walked distance; inputs without
references are then scored for faithfulness alone.";

pub(super) const EXAMPLES: &str = "\
Examples:
  vti describe --format jsonl trajectories.jsonl > predictions.jsonl
  vti eval predictions.jsonl
  vti eval --format json --per-item scores.jsonl predictions.jsonl
  vti eval --references R2R_val_unseen.json predictions.json
  vti eval --faithfulness --per-item f.jsonl described.jsonl
  vti eval trajectory est.jsonl groundtruth.csv --gt-format csv --align sim3";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Format {
    /// A table for people.
    Table,
    /// One JSON object: a key per metric (null when unavailable) and the item count.
    Json,
}

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub(super) struct Args {
    /// `vti eval trajectory`: a camera path against ground truth, instead of instructions.
    #[command(subcommand)]
    what: Option<What>,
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
    /// Print faithfulness in full (and score inputs without references for it alone).
    #[arg(long)]
    faithfulness: bool,
    /// For faithfulness, route turns of at least this many degrees must be said.
    #[arg(long, value_name = "DEG", default_value_t = 45.0)]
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

/// What else `vti eval` scores.
#[derive(Debug, clap::Subcommand)]
enum What {
    /// Score a tracked camera path against ground truth (ATE, RPE), as evo does.
    #[command(long_about = trajectory::HELP, after_help = trajectory::EXAMPLES)]
    Trajectory(trajectory::Args),
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    if let Some(What::Trajectory(a)) = args.what {
        return trajectory::run(a);
    }
    std::thread::spawn(crate::metrics::ptb::warm_up);
    let table = args
        .references
        .as_deref()
        .map(predictions::read_references)
        .transpose()?;
    let refs = match (&table, args.faithfulness) {
        (Some(t), _) => References::Table(t),
        (None, true) => References::Optional,
        (None, false) => References::Own,
    };
    let inputs = crate::io::or_stdin(args.inputs.clone());
    let mut items = Vec::new();
    for path in &inputs {
        items.extend(predictions::read_items(path, refs)?);
    }
    if items.is_empty() {
        bail!("nothing to evaluate: the input has no items");
    }
    let opts = faithfulness::Options {
        min_turn_deg: args.min_turn_deg,
        ..faithfulness::Options::default()
    };
    // Faithfulness, when every item has its route.
    let faithful: Option<Vec<Faithfulness>> = items
        .iter()
        .map(|i| Some(faithfulness::assess(&i.candidate, i.route.as_ref()?, &opts)))
        .collect();
    if args.faithfulness && faithful.is_none() {
        let i = items
            .iter()
            .find(|i| i.route.is_none())
            .map_or("", |i| &i.id);
        bail!(
            "item {i} has no events and action_space to check faithfulness against (records from vti keyframes or vti describe have them)"
        );
    }
    let summary = faithful.as_deref().and_then(Summary::of);
    // The n-gram metrics, unless faithfulness is all that can be scored.
    let unreferenced = items.iter().filter(|i| i.references.is_empty()).count();
    let report = if unreferenced == 0 {
        Some(ngram_report(&items, &args)?)
    } else {
        eprintln!(
            "vti eval: {unreferenced} of {} items have no references: faithfulness only",
            items.len()
        );
        None
    };

    if let Some(path) = &args.per_item {
        let mut out = Output::create(Some(path))?;
        for (k, item) in items.iter().enumerate() {
            let mut row = match &report {
                Some(r) => {
                    let s = &r.per_item[k];
                    json!({
                        "id": s.id, "BLEU-1": s.bleu[0], "BLEU-2": s.bleu[1], "BLEU-3": s.bleu[2], "BLEU-4": s.bleu[3],
                        "METEOR": s.meteor, "ROUGE-L": s.rouge_l, "CIDEr": s.cider, "SPICE": s.spice,
                    })
                }
                None => json!({ "id": item.id }),
            };
            if let Some(f) = &faithful {
                row["Faithful"] = json!(f[k].score());
                if args.faithfulness {
                    row["faithfulness"] = json!(f[k]);
                }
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
            if let Some(report) = &report {
                let mut unavailable = serde_json::Map::new();
                for (name, score) in NAMES.iter().zip(values(report)) {
                    match score {
                        Score::Value(v) => obj.insert(name.to_string(), json!(v)),
                        Score::Unavailable(why) => {
                            unavailable.insert(name.to_string(), Value::String(why.to_string()));
                            obj.insert(name.to_string(), Value::Null)
                        }
                    };
                }
                obj.insert("unavailable".into(), Value::Object(unavailable));
            }
            if let Some(s) = &summary {
                obj.insert("Faithful".into(), json!(s.score));
                if args.faithfulness {
                    obj.insert("faithfulness".into(), json!(s));
                }
            }
            obj.insert("items".into(), json!(items.len()));
            out.line(&Value::Object(obj).to_string())?;
        }
        Format::Table => {
            if let Some(report) = &report {
                for (name, score) in NAMES.iter().zip(values(report)) {
                    match score {
                        Score::Value(v) => out.line(&format!("{name:<9} {v:.4}"))?,
                        Score::Unavailable(why) => {
                            out.line(&format!("{name:<9} unavailable: {why}"))?
                        }
                    }
                }
            }
            if let Some(s) = &summary {
                out.line(&format!("{:<9} {:.4}", "Faithful", s.score))?;
                if args.faithfulness {
                    for line in breakdown(s) {
                        out.line(&line)?;
                    }
                }
            }
            out.line(&format!("{:<9} {}", "items", items.len()))?;
        }
    }
    out.finish()?;
    Ok(())
}

/// BLEU, METEOR, ROUGE-L, CIDEr-D and SPICE of `items`.
fn ngram_report(items: &[corpus::Item], args: &Args) -> anyhow::Result<Report> {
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
    corpus::evaluate(items, &opts).context("nothing to evaluate: the input has no items")
}

/// The lines of `vti eval --faithfulness` after Faithful.
fn breakdown(s: &Summary) -> Vec<String> {
    let share = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.4}"));
    vec![
        format!(
            "{:<9} {}   right side, of the stated turns aligned with route turns",
            "Direction",
            share(s.direction)
        ),
        format!(
            "{:<9} {}   of the route turns that must be said, left out",
            "Missing",
            share(s.missing)
        ),
        format!(
            "{:<9} {}   of the stated turns, not made by the route",
            "Invented",
            share(s.invented)
        ),
        format!(
            "{:<9} {}   right size (slight, turn, around), of the right turns",
            "Size",
            share(s.size)
        ),
        format!(
            "{:<9} {}   right turns in order, over right turns in any order",
            "Order",
            share(s.order)
        ),
        format!(
            "{:<9} {:.4}   items with every turn and flight right, none missing or invented",
            "Exact", s.exact
        ),
        format!(
            "{:<9} {} right, {} missing, {} invented (flights)",
            "Stairs", s.stairs_right, s.stairs_missing, s.stairs_invented
        ),
        format!(
            "{:<9} {:.4}   items that say where to stop",
            "Stop", s.says_stop
        ),
        format!(
            "{:<9} {}   median stated / walked distance, of the items that state distances",
            "Distance",
            share(s.distance_ratio)
        ),
    ]
}
