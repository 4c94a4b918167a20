//! `vti batch`: a folder of synthetic tours of several sizes and codecs, two of them broken, run
//! whole and in three shards with a kill in the middle, gives the same results; and generated
//! instructions exported into VLN-CE episodes read back as those instructions.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

use crate::common::vti;

/// The records of `results.jsonl` without their timings (which differ from run to run).
fn results(out: &Path) -> Vec<Value> {
    std::fs::read_to_string(out.join("results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            v["batch"].as_object_mut().unwrap().remove("seconds");
            v
        })
        .collect()
}

#[test]
fn a_sharded_batch_resumed_after_a_kill_gives_the_results_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tours = d.join("tours");
    std::fs::create_dir_all(tours.join("more")).unwrap();
    let sizes = ["320x240", "256x192", "192x256", "160x120"];
    for k in 0..10 {
        let name = if k % 3 == 0 {
            format!("more/t{k}.mp4")
        } else {
            format!("t{k}.mp4")
        };
        let seed = (k + 1).to_string();
        let actions = if k % 2 == 0 {
            "1,1,1,2,2,2,1,1,1"
        } else {
            "1,1,3,3,3,1,1"
        };
        vti(
            &[
                "synth",
                "--size",
                sizes[k % 4],
                "--fps",
                "10",
                "--seed",
                &seed,
                "--actions",
                actions,
                &name,
            ],
            b"",
            &tours,
        )
        .ok();
    }
    // Other codecs and containers.
    for (from, to, codec) in [
        ("t1.mp4", "t1-vp9.webm", "libvpx-vp9"),
        ("t2.mp4", "t2-mjpeg.avi", "mjpeg"),
    ] {
        let status = Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-i", from, "-c:v", codec, to])
            .current_dir(&tours)
            .status()
            .expect("ffmpeg runs (scripts/setup.sh installs it)");
        assert!(status.success(), "{to}");
    }
    // Two tours joined at a hard cut: tracked and described as two segments.
    std::fs::write(tours.join("join.txt"), "file t4.mp4\nfile t8.mp4\n").unwrap();
    let status = Command::new("ffmpeg")
        .args([
            "-v",
            "error",
            "-y",
            "-f",
            "concat",
            "-i",
            "join.txt",
            "-c",
            "copy",
            "spliced.mp4",
        ])
        .current_dir(&tours)
        .status()
        .unwrap();
    assert!(status.success());
    // Two broken videos: not a video at all, and one cut short.
    std::fs::write(tours.join("junk.mp4"), b"not a video").unwrap();
    let whole = std::fs::read(tours.join("t4.mp4")).unwrap();
    std::fs::write(tours.join("cut.mp4"), &whole[..whole.len() / 3]).unwrap();
    let n_videos = 15;

    // One uninterrupted run: the broken ones fail with their reason, the rest are done.
    let one = d.join("one");
    let run = vti(&["batch", "tours", "--out", "one", "--jobs", "2"], b"", d);
    assert!(!run.out.status.success());
    assert!(
        run.stdout().is_empty(),
        "stdout carries no data: {}",
        run.stdout()
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        (summary["items"].as_u64(), summary["failed"].as_u64()),
        (Some(n_videos), Some(2))
    );
    assert_eq!(summary["done"].as_u64(), Some(n_videos - 2));
    let failures = std::fs::read_to_string(one.join("failures.jsonl")).unwrap();
    let failed: Vec<String> = failures
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["item"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(failed, ["cut", "junk"]);
    let want = results(&one);
    assert_eq!(want.len() as u64, n_videos - 2 + 1);
    let spliced: Vec<&Value> = want
        .iter()
        .filter(|r| r["batch"]["item"] == "spliced")
        .collect();
    assert_eq!(spliced.len(), 2);
    assert_eq!(
        (spliced[0]["id"].as_str(), spliced[1]["id"].as_str()),
        (Some("spliced#1"), Some("spliced#2"))
    );
    assert_eq!(spliced[1]["segment"]["cut_before"], true);
    for r in &want {
        assert!(
            r["instruction"].as_str().is_some_and(|t| !t.is_empty()),
            "{r}"
        );
        assert!(r["faithfulness"]["score"].as_f64().is_some(), "{r}");
        assert!(!r["camera_path"].as_array().unwrap().is_empty());
        let kf = r["keyframes"][0]["overlay"].as_str().unwrap();
        assert!(one.join("work").join(kf).is_file(), "{kf}");
    }
    let ids: Vec<&str> = want.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert!(
        ids.contains(&"more-t0") && ids.contains(&"t1-vp9") && ids.contains(&"t2-mjpeg"),
        "{ids:?}"
    );

    // Three shards into one folder; the first is killed once it has stored a video, then run again.
    let sharded = d.join("sharded");
    let bin = env!("CARGO_BIN_EXE_vti");
    let mut first = Command::new(bin)
        .args([
            "batch", "tours", "--out", "sharded", "--shard", "1/3", "--jobs", "1",
        ])
        .current_dir(d)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stored = |dir: &Path| {
        std::fs::read_dir(dir.join("items")).map_or(0, |e| {
            e.filter(|f| f.as_ref().is_ok_and(|f| f.path().is_file()))
                .count()
        })
    };
    let started = std::time::Instant::now();
    while stored(&sharded) == 0 && started.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    first.kill().unwrap();
    first.wait().unwrap();
    let after_kill = stored(&sharded);
    assert!(after_kill >= 1);
    for shard in ["1/3", "2/3", "3/3"] {
        let r = vti(
            &["batch", "tours", "--out", "sharded", "--shard", shard],
            b"",
            d,
        );
        let err = r.stderr();
        assert!(err.contains(&format!("batch {shard}")), "{err}");
    }
    assert_eq!(results(&sharded), want);
    assert_eq!(
        std::fs::read_to_string(sharded.join("failures.jsonl")).unwrap(),
        failures
    );
    // A rerun of everything runs nothing but the failures.
    let again = vti(&["batch", "tours", "--out", "sharded"], b"", d);
    assert!(
        again.stderr().contains(&format!(
            "2 videos run (2 failed), {} already done",
            n_videos - 2
        )),
        "{}",
        again.stderr()
    );

    // Bad arguments are one-line errors.
    let bad = vti(&["batch", "tours", "--out", "x", "--shard", "4/3"], b"", d);
    assert!(!bad.out.status.success() && bad.stderr().contains("shards are counted from 1"));
    vti(&["batch", "nothing-here", "--out", "x"], b"", d).fails();
}

#[test]
fn generated_instructions_export_into_vlnce_episodes() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let episodes = root.join("examples/r2r-ce-tiny/episodes.json");
    let gt = root.join("examples/r2r-ce-tiny/episodes_gt.json");
    let imported = vti(
        &[
            "dataset",
            "import",
            "r2r-ce",
            "--episodes",
            episodes.to_str().unwrap(),
            "--gt",
            gt.to_str().unwrap(),
        ],
        b"",
        d,
    )
    .ok()
    .stdout();
    let kf = vti(&["keyframes"], imported.as_bytes(), d).ok().stdout();
    let described = vti(&["describe", "--format", "jsonl"], kf.as_bytes(), d)
        .ok()
        .stdout();
    // Leave one episode without an instruction.
    let mut lines: Vec<&str> = described.lines().collect();
    let dropped: Value = serde_json::from_str(lines.pop().unwrap()).unwrap();
    std::fs::write(d.join("described.jsonl"), lines.join("\n") + "\n").unwrap();
    let r = vti(
        &[
            "dataset",
            "export",
            "vlnce",
            "--template",
            episodes.to_str().unwrap(),
            "--out",
            "gen.json.gz",
            "described.jsonl",
        ],
        b"",
        d,
    )
    .ok();
    assert!(
        r.stderr().contains("1 without one left out"),
        "{}",
        r.stderr()
    );
    // Read back: the same episodes, with the generated instructions and no tokens.
    let back = vti(
        &[
            "dataset",
            "import",
            "r2r-ce",
            "--episodes",
            "gen.json.gz",
            "--gt",
            gt.to_str().unwrap(),
        ],
        b"",
        d,
    )
    .ok()
    .records();
    assert_eq!(back.len(), lines.len());
    for (b, line) in back.iter().zip(&lines) {
        let a: Value = serde_json::from_str(line).unwrap();
        assert_eq!(b["source"]["episode_id"], a["source"]["episode_id"]);
        assert_eq!(b["references"][0], a["instruction"]);
        assert_eq!(b["steps"], a["steps"]);
    }
    assert!(
        back.iter()
            .all(|b| b["source"]["episode_id"] != dropped["source"]["episode_id"])
    );
    let raw: Value = {
        use std::io::Read;
        let mut s = String::new();
        flate2::read::GzDecoder::new(std::fs::File::open(d.join("gen.json.gz")).unwrap())
            .read_to_string(&mut s)
            .unwrap();
        serde_json::from_str(&s).unwrap()
    };
    assert!(
        raw["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|e| e["instruction"].get("instruction_tokens").is_none())
    );
    // Two records for one episode are an error, and nothing is written.
    std::fs::write(
        d.join("twice.jsonl"),
        format!("{}\n{}\n", lines[0], lines[0]),
    )
    .unwrap();
    vti(
        &[
            "dataset",
            "export",
            "vlnce",
            "--template",
            episodes.to_str().unwrap(),
            "--out",
            "twice.json",
            "twice.jsonl",
        ],
        b"",
        d,
    )
    .fails();
    assert!(!d.join("twice.json").exists());
}

/// A single-node Slurm cluster of `scripts/slurm/start.sh` in `dir` (all its files there),
/// stopped when dropped.
struct Slurm {
    dir: std::path::PathBuf,
    conf: String,
}

impl Slurm {
    fn start(dir: &Path) -> Slurm {
        let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm");
        let out = Command::new("bash")
            .arg(scripts.join("start.sh"))
            .arg(dir)
            .output()
            .expect("bash runs");
        assert!(
            out.status.success(),
            "Slurm did not start (scripts/setup.sh installs slurm-wlm and munge): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let said = String::from_utf8_lossy(&out.stdout);
        let conf = said
            .lines()
            .find_map(|l| l.strip_prefix("export SLURM_CONF="))
            .expect("start.sh says where slurm.conf is")
            .to_string();
        Slurm {
            dir: dir.to_path_buf(),
            conf,
        }
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm");
        let _ = Command::new("bash")
            .arg(scripts.join("stop.sh"))
            .arg(&self.dir)
            .status();
    }
}

/// `vti batch --shard auto` as the tasks of a real Slurm job array (a single-node cluster
/// started here, without cgroups): the array's results are those of one uninterrupted run.
#[test]
fn a_slurm_array_with_shard_auto_gives_the_results_of_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tours = d.join("tours");
    std::fs::create_dir_all(&tours).unwrap();
    for k in 0..5 {
        let seed = (k + 20).to_string();
        let actions = ["1,1,2,2,1,1", "1,3,3,1,1,1", "1,1,1,1"][k % 3];
        vti(
            &[
                "synth",
                "--size",
                "160x120",
                "--fps",
                "5",
                "--seed",
                &seed,
                "--actions",
                actions,
                &format!("t{k}.mp4"),
            ],
            b"",
            &tours,
        )
        .ok();
    }
    vti(&["batch", "tours", "--out", "one"], b"", d).ok();
    let want = results(&d.join("one"));
    assert_eq!(want.len(), 5);

    // --edtc and --prompts choose one stage's reading of the method, as for vti video.
    vti(
        &["batch", "tours", "--out", "paper", "--edtc", "paper"],
        b"",
        d,
    )
    .ok();
    let paper = results(&d.join("paper"));
    assert!(
        paper.iter().all(|r| r["edtc"]["preset"] == "paper"),
        "{paper:?}"
    );
    assert!(want.iter().all(|r| r["edtc"]["preset"] == "reference"));

    // Outside a scheduler, --shard auto says what it needs.
    let outside = vti(&["batch", "tours", "--out", "x", "--shard", "auto"], b"", d).fails();
    assert!(
        outside.stderr().contains("not a task of a Slurm job array"),
        "{}",
        outside.stderr()
    );

    let slurm = Slurm::start(&d.join("slurm"));
    let job = d.join("job.sh");
    std::fs::write(
        &job,
        format!(
            "#!/bin/bash\nset -e\ncd {}\nexec {} batch tours --out array --shard auto\n",
            d.display(),
            env!("CARGO_BIN_EXE_vti")
        ),
    )
    .unwrap();
    let status = Command::new("timeout")
        .args([
            "600",
            "sbatch",
            "--wait",
            "--array=0-2",
            "--cpus-per-task=1",
            "--quiet",
        ])
        .arg(format!("--output={}/task-%a.log", d.display()))
        .arg(&job)
        .env("SLURM_CONF", &slurm.conf)
        .status()
        .expect("sbatch runs");
    let logs: String = (0..3)
        .map(|t| std::fs::read_to_string(d.join(format!("task-{t}.log"))).unwrap_or_default())
        .collect();
    assert!(status.success(), "{status:?}: {logs}");
    for shard in ["1/3", "2/3", "3/3"] {
        assert!(logs.contains(&format!("batch {shard}:")), "{logs}");
    }
    drop(slurm);
    assert_eq!(results(&d.join("array")), want);
}

#[test]
fn a_manifest_gives_each_video_its_lens() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let barrel = "0.12,-0.05,0.001,-0.001";
    vti(
        &[
            "synth", "--size", "320x240", "--fps", "10", "--hfov", "90", "--seed", "4",
            "--actions", "1,1,2,2,2,1", "--distortion", barrel, "barrel.mp4",
        ],
        b"",
        d,
    )
    .ok();
    std::fs::write(
        d.join("m.csv"),
        format!("path,id,fov,distortion\nbarrel.mp4,with,90,{}\nbarrel.mp4,without,90,\n", barrel.replace(',', " ")),
    )
    .unwrap();
    vti(&["batch", "m.csv", "--out", "out"], b"", d).ok();
    let records = results(&d.join("out"));
    let camera = |id: &str| {
        records
            .iter()
            .find(|r| r["id"] == id)
            .unwrap_or_else(|| panic!("no record {id}"))["camera"]
            .clone()
    };
    // The lens is what the tracker undistorted with, and what the record's camera says.
    assert_eq!(camera("with")["lens"]["model"], "radial-tangential", "{}", camera("with"));
    assert_eq!(camera("with")["lens"]["k"][0].as_f64(), Some(0.12));
    assert!(camera("without").get("lens").is_none(), "{}", camera("without"));
    let path = |id: &str| records.iter().find(|r| r["id"] == id).unwrap()["camera_path"].clone();
    assert_ne!(path("with"), path("without"), "the lens changes the tracked path");
    // A malformed lens is the row's one-line error.
    std::fs::write(d.join("bad.csv"), "path,distortion\nbarrel.mp4,0.1 0.2\n").unwrap();
    let bad = vti(&["batch", "bad.csv", "--out", "bad"], b"", d);
    assert!(!bad.out.status.success());
    assert!(bad.stderr().contains("bad.csv:2") && bad.stderr().contains("4 or 5 coefficients"), "{}", bad.stderr());
}
