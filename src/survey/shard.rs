//! Shards: task `I` of `N` takes every `N`-th galaxy of the manifest, starting at the `I`-th
//! (zero-based), so that `N` tasks cover the sample once and a task's share does not
//! depend on which galaxies are already done.

use crate::{Error, Result};

/// Task `index` of `count` (`0 <= index < count`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole sample in one task.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `I/N` (zero-based `I`, e.g. `0/8` .. `7/8`).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || {
            Error::config(format!(
                "--shard must be I/N with 0 <= I < N (zero-based), got '{s}'"
            ))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Slurm array task, from `SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_MIN`
    /// (default 0) and `SLURM_ARRAY_TASK_COUNT`, read through `var`; `None` when
    /// `SLURM_ARRAY_TASK_ID` is unset.
    pub fn from_slurm(var: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let Some(id) = var("SLURM_ARRAY_TASK_ID") else {
            return Ok(None);
        };
        let num = |name: &str, v: &str| -> Result<usize> {
            v.trim().parse().map_err(|_| {
                Error::config(format!(
                    "the environment variable {name} is '{v}', not a whole number"
                ))
            })
        };
        let id = num("SLURM_ARRAY_TASK_ID", &id)?;
        let min = match var("SLURM_ARRAY_TASK_MIN") {
            Some(v) => num("SLURM_ARRAY_TASK_MIN", &v)?,
            None => 0,
        };
        let count = match var("SLURM_ARRAY_TASK_COUNT") {
            Some(v) => num("SLURM_ARRAY_TASK_COUNT", &v)?,
            None => {
                return Err(Error::config(
                    "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not (Slurm 18.08 or later sets both); give --shard I/N",
                ))
            }
        };
        if id < min || id - min >= count {
            return Err(Error::config(format!(
                "SLURM_ARRAY_TASK_ID {id} is outside the array ({count} tasks from {min}): submit with --array=0-{}",
                count.saturating_sub(1)
            )));
        }
        Ok(Some(Shard {
            index: id - min,
            count,
        }))
    }

    /// Whether the galaxy at position `k` of the manifest belongs to this shard.
    pub fn takes(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_sample() {
        let n = 4;
        let mut hits = vec![0; 11];
        for i in 0..n {
            let s = Shard::parse(&format!("{i}/{n}")).unwrap();
            for (k, h) in hits.iter_mut().enumerate() {
                if s.takes(k) {
                    *h += 1;
                }
            }
        }
        assert!(hits.iter().all(|&h| h == 1));
        for bad in ["4/4", "1", "a/2", "0/0", "-1/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn slurm_environment() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_slurm(env(&[])).unwrap(), None);
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "5"),
            ("SLURM_ARRAY_TASK_MIN", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]))
        .unwrap();
        assert_eq!(s, Some(Shard { index: 2, count: 4 }));
        assert!(Shard::from_slurm(env(&[("SLURM_ARRAY_TASK_ID", "1")])).is_err());
        assert!(Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "4")
        ]))
        .is_err());
    }
}
