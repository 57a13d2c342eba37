//! A study split over machines: `holospray study --shard K/N` runs the trials of the
//! participants shard K owns, `holospray study merge DIR…` joins the N shards' folders into the
//! folder the unsharded run would have written, byte for byte (every trial's randomness comes
//! from the study's seed and the trial's place in the plan, never from the machine or the order
//! the trials ran in).
//!
//! Shard K of N owns participant `p` (0-based) when `p mod N = K − 1`: each shard gets every
//! N-th participant, so shards of a study of many participants take about the same time, and a
//! participant's nine trials (one simulated person) stay on one machine.

use crate::study::{StudyState, TrialRow};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Shard `k` of `n` (1 ≤ k ≤ n).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub k: u32,
    pub n: u32,
}

impl Shard {
    /// Reads `K/N`.
    ///
    /// ```
    /// use holospray_app::study::Shard;
    /// assert_eq!(Shard::parse("2/3"), Ok(Shard { k: 2, n: 3 }));
    /// assert!(Shard::parse("4/3").is_err());
    /// ```
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "--shard {text}: give K/N with 1 ≤ K ≤ N (e.g. 2/3: the second of three \
                 shards; a Slurm array passes $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)"
            )
        };
        let (k, n) = text.split_once('/').ok_or_else(bad)?;
        let (k, n): (u32, u32) =
            (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    /// Whether participant `p` (0-based) is this shard's.
    #[must_use]
    pub fn owns(self, p: u32) -> bool {
        p % self.n == self.k - 1
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// Which of the N shards a merge has been given: each K once (1 ≤ K ≤ N), and all of them by
/// [`Cover::finish`].
#[derive(Debug)]
pub struct Cover<'a> {
    n: u32,
    seen: Vec<Option<&'a Path>>,
    /// The state file a shard's folder holds and the command that writes it, for the messages.
    state_file: &'static str,
    command: &'static str,
}

impl<'a> Cover<'a> {
    /// None of `n` shards yet.
    #[must_use]
    pub fn new(n: u32, state_file: &'static str, command: &'static str) -> Self {
        Self { n, seen: vec![None; n as usize], state_file, command }
    }

    /// `dir` holds `shard` (as its state file says), of these N.
    pub fn add(&mut self, dir: &'a Path, shard: Shard) -> Result<(), String> {
        if shard.k == 0 || shard.k > shard.n || shard.n != self.n {
            return Err(format!(
                "{}: its {} says shard {shard}, which is no shard of {} (K/N with 1 ≤ K ≤ N): \
                 run the shard again with `{} --shard K/{}`",
                dir.display(),
                self.state_file,
                self.n,
                self.command,
                self.n
            ));
        }
        if let Some(other) = self.seen[shard.k as usize - 1].replace(dir) {
            return Err(format!(
                "{} and {} are both shard {shard}: give each shard once",
                other.display(),
                dir.display()
            ));
        }
        Ok(())
    }

    /// Every shard was given.
    pub fn finish(self) -> Result<(), String> {
        let n = self.n;
        let missing: Vec<String> = (1..=n)
            .filter(|k| self.seen[*k as usize - 1].is_none())
            .map(|k| format!("{k}/{n}"))
            .collect();
        if missing.is_empty() {
            Ok(())
        } else {
            Err(format!("shard {} missing: give all {n} shards' folders", missing.join(", ")))
        }
    }
}

/// One shard's folder, read.
#[derive(Debug)]
pub struct ShardDir {
    pub dir: PathBuf,
    pub state: StudyState,
}

/// Reads `DIR/study.json` of a shard.
pub fn read_shard(dir: &Path) -> Result<ShardDir, String> {
    let path = dir.join("study.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (a shard's folder is the --out of `holospray study --shard K/N`)",
            path.display()
        )
    })?;
    let state: StudyState = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a study's state: {e}", path.display()))?;
    if state.shard.is_none() {
        return Err(format!(
            "{} is a whole study, not a shard: merge the folders of `holospray study --shard K/N`",
            dir.display()
        ));
    }
    Ok(ShardDir { dir: dir.to_path_buf(), state })
}

/// The whole study of `shards`: they must be the N shards of one study (the same participants,
/// seed, recording and configuration, each K once) and each must have finished its share.
pub fn merge(shards: &[ShardDir]) -> Result<StudyState, String> {
    let first = shards.first().ok_or("give the shards' folders to merge")?;
    let n = first.state.shard.map_or(0, |s| s.n);
    let config = |s: &StudyState| serde_json::to_string(&s.config).unwrap_or_default();
    let mut cover = Cover::new(n, "study.json", "holospray study");
    for s in shards {
        let st = &s.state;
        let shard = st.shard.ok_or("a shard without its K/N")?;
        let same = st.participants == first.state.participants
            && st.seed == first.state.seed
            && st.record == first.state.record
            && config(st) == config(&first.state)
            && shard.n == n;
        if !same {
            return Err(format!(
                "{} and {} are not shards of one study (participants, seed, recording, \
                 configuration and N must be the same)",
                first.dir.display(),
                s.dir.display()
            ));
        }
        cover.add(&s.dir, shard)?;
    }
    cover.finish()?;
    let specs =
        crate::study::plan(first.state.participants, first.state.seed, &crate::study::MODES);
    let mut trials = vec![None; specs.len()];
    for s in shards {
        let shard = s.state.shard.expect("checked above");
        let unfinished = specs
            .iter()
            .zip(&s.state.trials)
            .filter(|(spec, t)| shard.owns(spec.participant) && t.is_none())
            .count();
        if s.state.trials.len() != specs.len() {
            return Err(format!(
                "{}: its state has {} trials, its plan {}: it is not this study's",
                s.dir.display(),
                s.state.trials.len(),
                specs.len()
            ));
        }
        if unfinished > 0 {
            return Err(format!(
                "shard {shard} in {} has {unfinished} of its trials unfinished: `holospray \
                 study --resume {}` runs them",
                s.dir.display(),
                s.dir.display()
            ));
        }
        for (i, spec) in specs.iter().enumerate() {
            if shard.owns(spec.participant) {
                trials[i] = s.state.trials[i].clone();
            }
        }
    }
    Ok(StudyState { shard: None, trials, ..first.state.clone() })
}

/// The recordings of `shard`'s trials in its folder (`trials/*.mcap`), as (name, path); a
/// recording the state says was made and that is absent is an error.
pub fn recordings(s: &ShardDir) -> Result<Vec<(String, PathBuf)>, String> {
    if !s.state.record {
        return Ok(Vec::new());
    }
    let shard = s.state.shard.expect("a shard");
    let rows: Vec<TrialRow> = s.state.rows().into_iter().flatten().collect();
    rows.iter()
        .filter(|r| shard.owns(r.spec.participant))
        .map(|r| {
            let name = crate::study::recording_name(&r.spec);
            let path = s.dir.join("trials").join(&name);
            if path.is_file() {
                Ok((name, path))
            } else {
                Err(format!("{} is missing: the shard's recordings are incomplete", path.display()))
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_participant_belongs_to_one_shard() {
        for n in 1..5 {
            for p in 0..20 {
                let owners = (1..=n).filter(|&k| Shard { k, n }.owns(p)).count();
                assert_eq!(owners, 1, "participant {p} of {n} shards");
            }
        }
        for bad in ["0/3", "3", "a/b", "1/0", "2/1", "-1/2"] {
            assert!(Shard::parse(bad).unwrap_err().contains("K/N"), "{bad}");
        }
    }
}
