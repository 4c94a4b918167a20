//! Shards: the share of a batch's videos one job of many takes, with no coordination between
//! the jobs.

/// `i/n`: the i-th of n shards, counted from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which one, 1 to `count`.
    pub index: u64,
    /// How many.
    pub count: u64,
}

impl Default for Shard {
    fn default() -> Self {
        Shard { index: 1, count: 1 }
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?}: expected I/N, e.g. 3/16"))?;
        let (index, count) = (i.trim().parse::<u64>(), n.trim().parse::<u64>());
        match (index, count) {
            (Ok(index), Ok(count)) if count >= 1 && (1..=count).contains(&index) => {
                Ok(Shard { index, count })
            }
            _ => Err(format!(
                "shard {s:?}: expected I/N with 1 <= I <= N (shards are counted from 1)"
            )),
        }
    }
}

impl Shard {
    /// Whether item `id` is this shard's. By a hash of the id, not its position, so that adding
    /// videos to a folder does not move the others to other shards.
    pub fn takes(&self, id: &str) -> bool {
        // FNV-1a: stable across platforms and versions, unlike the standard library's hasher.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in id.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h % self.count == self.index - 1
    }
}

impl Shard {
    /// This job's shard as the scheduler that started it says (`var` reads its variables): a
    /// task of a Slurm job array (`SLURM_ARRAY_TASK_ID` counted from `SLURM_ARRAY_TASK_MIN` in
    /// steps of `SLURM_ARRAY_TASK_STEP`, of `SLURM_ARRAY_TASK_COUNT` tasks), or a Kubernetes
    /// indexed job's `JOB_COMPLETION_INDEX` (0-based) of `shards` completions, which Kubernetes
    /// does not tell its pods. `shards`, when given to a Slurm task, must be the array's size.
    pub fn from_scheduler(
        var: &dyn Fn(&str) -> Option<String>,
        shards: Option<u64>,
    ) -> Result<Shard, String> {
        let number = |name: &str| -> Result<Option<u64>, String> {
            match var(name).filter(|v| !v.trim().is_empty()) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| format!("--shard auto: {name} is {v:?}, not a whole number")),
            }
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let missing =
                |name: &str| format!("--shard auto: Slurm set SLURM_ARRAY_TASK_ID but not {name}");
            let min =
                number("SLURM_ARRAY_TASK_MIN")?.ok_or_else(|| missing("SLURM_ARRAY_TASK_MIN"))?;
            let count = number("SLURM_ARRAY_TASK_COUNT")?
                .ok_or_else(|| missing("SLURM_ARRAY_TASK_COUNT"))?;
            let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            if shards.is_some_and(|n| n != count) {
                return Err(format!(
                    "--shard auto: --shards {} but the Slurm array has {count} tasks",
                    shards.unwrap_or_default()
                ));
            }
            let offset = id.checked_sub(min).filter(|o| o % step == 0);
            return match offset.map(|o| o / step + 1) {
                Some(index) if (1..=count).contains(&index) => Ok(Shard { index, count }),
                _ => Err(format!(
                    "--shard auto: task {id} of a Slurm array from {min} in steps of {step} with \
                     {count} tasks cannot be placed (an array with gaps, such as --array=1,5,9?); \
                     submit --array=0-{} or give --shard I/N",
                    count.saturating_sub(1)
                )),
            };
        }
        if let Some(k) = number("JOB_COMPLETION_INDEX")? {
            let count = shards.ok_or(
                "--shard auto: a Kubernetes indexed job does not tell its pods how many there are: \
                 give --shards N (the job's completions)",
            )?;
            if k >= count {
                return Err(format!(
                    "--shard auto: JOB_COMPLETION_INDEX is {k}, but --shards {count} counts 0 to {}",
                    count.saturating_sub(1)
                ));
            }
            return Ok(Shard {
                index: k + 1,
                count,
            });
        }
        Err(
            "--shard auto: this is not a task of a Slurm job array (no SLURM_ARRAY_TASK_ID) or of \
             a Kubernetes indexed job (no JOB_COMPLETION_INDEX); give --shard I/N"
                .into(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_every_item_once() {
        let ids: Vec<String> = (0..200).map(|i| format!("tours/t{i}")).collect();
        let shards: Vec<Shard> = (1..=3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        let mut sizes = [0; 3];
        for id in &ids {
            let owners: Vec<usize> = (0..3).filter(|&k| shards[k].takes(id)).collect();
            assert_eq!(owners.len(), 1, "{id}");
            sizes[owners[0]] += 1;
        }
        assert!(sizes.iter().all(|&s| s > 40), "{sizes:?}");
        for bad in ["0/3", "4/3", "1/0", "3", "a/b"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_scheduler_says_which_shard_a_job_is() {
        let env = |vars: &[(&str, &str)]| {
            let vars: Vec<(String, String)> = vars
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect();
            move |k: &str| vars.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone())
        };
        let slurm = |id: &str, min: &str, step: &str, count: &str| {
            env(&[
                ("SLURM_ARRAY_TASK_ID", id),
                ("SLURM_ARRAY_TASK_MIN", min),
                ("SLURM_ARRAY_TASK_STEP", step),
                ("SLURM_ARRAY_TASK_COUNT", count),
            ])
        };
        let at = |index, count| Ok(Shard { index, count });
        assert_eq!(
            Shard::from_scheduler(&slurm("0", "0", "1", "16"), None),
            at(1, 16)
        );
        assert_eq!(
            Shard::from_scheduler(&slurm("15", "0", "1", "16"), None),
            at(16, 16)
        );
        assert_eq!(
            Shard::from_scheduler(&slurm("7", "5", "1", "3"), None),
            at(3, 3)
        );
        assert_eq!(
            Shard::from_scheduler(&slurm("6", "0", "2", "4"), Some(4)),
            at(4, 4)
        );
        let k8s = env(&[("JOB_COMPLETION_INDEX", "2")]);
        assert_eq!(Shard::from_scheduler(&k8s, Some(3)), at(3, 3));
        for (vars, shards, says) in [
            (slurm("3", "0", "2", "4"), None, "cannot be placed"),
            (slurm("9", "0", "1", "4"), None, "cannot be placed"),
            (slurm("1", "0", "1", "4"), Some(8), "has 4 tasks"),
            (slurm("x", "0", "1", "4"), None, "not a whole number"),
            (
                env(&[("SLURM_ARRAY_TASK_ID", "1")]),
                None,
                "not SLURM_ARRAY_TASK_MIN",
            ),
            (k8s.clone(), None, "give --shards N"),
            (k8s.clone(), Some(2), "counts 0 to 1"),
            (env(&[]), Some(2), "not a task of a Slurm job array"),
        ] {
            let e = Shard::from_scheduler(&vars, shards).unwrap_err();
            assert!(e.contains(says) && e.starts_with("--shard auto"), "{e}");
        }
    }
}
