//! Shards: one study split over several processes or machines.
//!
//! A study's jobs form a deterministic list (agents in configuration order,
//! then scenes; a noise study prefixes its cells). Shard `I/N` runs the jobs
//! whose index in that list is `I` mod `N`. Shards of one study may run at
//! the same time over one shared directory: every file is written under a
//! unique temporary name and renamed into place, a finished episode is one
//! whose `summary.json` exists, and `mpcvs report` merges whatever is there.
//!
//! Without `--shard`, a Slurm job array gives the shard: `SLURM_ARRAY_TASK_ID`
//! with `SLURM_ARRAY_TASK_COUNT`, or with `SLURM_ARRAY_TASK_MIN` and
//! `SLURM_ARRAY_TASK_MAX` (an array `--array=MIN-MAX` with step 1).

use std::fmt;
use std::str::FromStr;

use crate::error::CliError;

/// Shard `index` of `count`: the jobs whose index is `index` mod `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard's number, `0..count`.
    pub index: usize,
    /// How many shards the study is split into (>= 1).
    pub count: usize,
}

impl Shard {
    /// `index` of `count`, refused unless `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 {
            return Err("a study cannot be split into 0 shards".into());
        }
        if index >= count {
            return Err(format!(
                "shard {index} of {count} does not exist (shards are numbered 0..{count})"
            ));
        }
        Ok(Shard { index, count })
    }

    /// True if the job at `job_index` of the study's list belongs to this shard.
    pub fn selects(&self, job_index: usize) -> bool {
        job_index % self.count == self.index
    }

    /// The shard a Slurm job array gives, read through `var` (the process
    /// environment in [`Shard::from_slurm_env`]); `None` outside an array.
    pub fn from_slurm(var: impl Fn(&str) -> Option<String>) -> Result<Option<Self>, CliError> {
        let Some(id) = var("SLURM_ARRAY_TASK_ID") else {
            return Ok(None);
        };
        let number = |name: &str, text: &str| {
            text.trim().parse::<usize>().map_err(|_| {
                CliError::Usage(format!("{name}=`{text}` is not a non-negative integer"))
            })
        };
        let id = number("SLURM_ARRAY_TASK_ID", &id)?;
        let shard = if let Some(count) = var("SLURM_ARRAY_TASK_COUNT") {
            let count = number("SLURM_ARRAY_TASK_COUNT", &count)?;
            let min = match var("SLURM_ARRAY_TASK_MIN") {
                Some(m) => number("SLURM_ARRAY_TASK_MIN", &m)?,
                None => 0,
            };
            Shard::new(id.saturating_sub(min), count)
        } else {
            match (var("SLURM_ARRAY_TASK_MIN"), var("SLURM_ARRAY_TASK_MAX")) {
                (Some(min), Some(max)) => {
                    let (min, max) = (
                        number("SLURM_ARRAY_TASK_MIN", &min)?,
                        number("SLURM_ARRAY_TASK_MAX", &max)?,
                    );
                    if max < min || id < min {
                        return Err(CliError::Usage(format!(
                            "SLURM_ARRAY_TASK_ID={id} with MIN={min}, MAX={max} is no task of the array"
                        )));
                    }
                    Shard::new(id - min, max - min + 1)
                }
                _ => {
                    return Err(CliError::Usage(
                        "SLURM_ARRAY_TASK_ID is set but neither SLURM_ARRAY_TASK_COUNT nor \
                         SLURM_ARRAY_TASK_MIN/MAX: pass --shard I/N"
                            .into(),
                    ));
                }
            }
        };
        shard
            .map(Some)
            .map_err(|e| CliError::Usage(format!("Slurm array: {e}")))
    }

    /// [`Shard::from_slurm`] on this process's environment.
    pub fn from_slurm_env() -> Result<Option<Self>, CliError> {
        Shard::from_slurm(|name| std::env::var(name).ok())
    }
}

impl FromStr for Shard {
    type Err = String;

    /// `I/N`, e.g. `0/4`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}`: expected I/N, e.g. 0/4"))?;
        let p = |v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("`{s}`: expected I/N with non-negative integers, e.g. 0/4"))
        };
        Shard::new(p(i)?, p(n)?)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// `--shard I/N`, shared by the commands that run studies.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ShardArgs {
    /// Run only shard I of N (jobs whose index is I mod N) and write no
    /// report; `mpcvs report --out DIR` merges the shards. Default: the Slurm
    /// array task (SLURM_ARRAY_TASK_ID and _COUNT or _MIN/_MAX), else all.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<Shard>,
}

impl ShardArgs {
    /// The flag, else the Slurm array's task, else `None` (every job).
    pub fn resolve(&self) -> Result<Option<Shard>, CliError> {
        match self.shard {
            Some(s) => Ok(Some(s)),
            None => Shard::from_slurm_env(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn parses_and_refuses_shards() {
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { index: 2, count: 5 }));
        assert!(
            "5/5"
                .parse::<Shard>()
                .unwrap_err()
                .contains("does not exist")
        );
        assert!("0/0".parse::<Shard>().is_err());
        assert!("1".parse::<Shard>().unwrap_err().contains("I/N"));
        assert!("-1/3".parse::<Shard>().is_err());
        assert_eq!(Shard::new(1, 3).unwrap().to_string(), "1/3");
    }

    #[test]
    fn shards_partition_the_job_list() {
        let n = 3;
        let mut owners = [0; 20];
        for i in 0..n {
            let s = Shard::new(i, n).unwrap();
            for (j, o) in owners.iter_mut().enumerate() {
                if s.selects(j) {
                    *o += 1;
                }
            }
        }
        assert!(owners.iter().all(|&o| o == 1));
    }

    #[test]
    fn slurm_arrays_give_the_shard() {
        assert_eq!(Shard::from_slurm(env(&[])).unwrap(), None);
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]));
        assert_eq!(s.unwrap(), Some(Shard { index: 2, count: 4 }));
        // --array=1-3: ids 1, 2, 3 are shards 0, 1, 2 of 3.
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
        ]));
        assert_eq!(s.unwrap(), Some(Shard { index: 2, count: 3 }));
        let s = Shard::from_slurm(env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ]));
        assert_eq!(s.unwrap(), Some(Shard { index: 2, count: 3 }));
        for bad in [
            env(&[("SLURM_ARRAY_TASK_ID", "1")]),
            env(&[
                ("SLURM_ARRAY_TASK_ID", "x"),
                ("SLURM_ARRAY_TASK_COUNT", "2"),
            ]),
            env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_COUNT", "2"),
            ]),
            env(&[
                ("SLURM_ARRAY_TASK_ID", "0"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
                ("SLURM_ARRAY_TASK_MAX", "3"),
            ]),
        ] {
            assert!(Shard::from_slurm(bad).is_err());
        }
    }
}
