//! What a report says of how its episodes came together: which episodes of
//! the directory's configuration are missing (a shard not yet run, or
//! failed), and which machines the timings come from.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::config::ExperimentConfig;
use crate::error::CliError;
use crate::runner::{Job, Summary};

/// The episodes of `out/config.toml` with no finished run, as
/// `(approach, scene)`; `None` without a configuration file (runs written
/// by the Python package alone).
pub fn missing_episodes(out: &Path) -> Result<Option<Vec<(String, String)>>, CliError> {
    let path = out.join("config.toml");
    if !path.exists() {
        return Ok(None);
    }
    let c = ExperimentConfig::load(&path)?;
    let mut missing = Vec::new();
    for label in c.agents.keys() {
        for scene in &c.scenes {
            if !Job::new(out, label, scene).finished() {
                missing.push((label.clone(), scene.clone()));
            }
        }
    }
    Ok(Some(missing))
}

/// Per approach, the machines (`host (cpu)`, with the thread count) its
/// episodes ran on, for the approaches whose episodes ran on more than one.
pub fn mixed_machines<'a>(
    runs: impl IntoIterator<Item = (&'a str, &'a [Summary])>,
) -> BTreeMap<String, BTreeMap<String, usize>> {
    let mut all: BTreeSet<String> = BTreeSet::new();
    let mut per: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for (label, summaries) in runs {
        for s in summaries {
            let p = &s.provenance;
            let machine = if p.threads > 0 {
                format!("{}, {} thread(s)", p.machine(), p.threads)
            } else {
                p.machine()
            };
            all.insert(machine.clone());
            *per.entry(label.to_string())
                .or_default()
                .entry(machine)
                .or_default() += 1;
        }
    }
    // One machine for the whole table: nothing to say.
    if all.len() <= 1 {
        return BTreeMap::new();
    }
    per
}

/// The Markdown notes for `table.md`: missing episodes and mixed machines
/// (empty when there is nothing to say).
pub fn notes_markdown(
    missing: Option<&[(String, String)]>,
    machines: &BTreeMap<String, BTreeMap<String, usize>>,
) -> String {
    let mut md = String::new();
    if let Some(missing) = missing.filter(|m| !m.is_empty()) {
        md.push_str(&format!(
            "\n**{} episode(s) of this directory's configuration have not finished**, so the means above cover fewer episodes: {}.\n",
            missing.len(),
            missing
                .iter()
                .map(|(a, s)| format!("{a} on {s}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if !machines.is_empty() {
        md.push_str("\nThe episodes ran on more than one machine, so times compare only within one; per approach, episodes per machine:\n\n");
        for (label, per) in machines {
            let list: Vec<String> = per.iter().map(|(m, n)| format!("{m}: {n}")).collect();
            md.push_str(&format!("- {label}: {}\n", list.join("; ")));
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::provenance::Provenance;

    fn summary_on(host: &str) -> Summary {
        let json = serde_json::json!({
            "agent": "a", "scene": "s", "converged": true, "reason": "converged",
            "iterations": 1, "t_error_m": 0.0, "r_error_deg": 0.0, "traj_length_m": 0.0,
            "ms_per_iter_controller": 0.0, "ms_per_iter_total": 0.0,
            "init_t_error_m": 0.0, "init_r_error_deg": 0.0, "final_photometric_error": 0.0,
            "lower_bound_steps": 1, "seed": 0
        });
        let mut s: Summary = serde_json::from_value(json).unwrap();
        s.provenance = Provenance {
            host: host.into(),
            cpu_model: "cpu".into(),
            threads: 1,
            ..Provenance::default()
        };
        s
    }

    #[test]
    fn one_machine_says_nothing_and_two_are_listed() {
        let same = [summary_on("h1"), summary_on("h1")];
        assert!(mixed_machines([("a", &same[..])]).is_empty());
        let mixed = [summary_on("h1"), summary_on("h2")];
        let m = mixed_machines([("a", &mixed[..])]);
        assert_eq!(m["a"].len(), 2);
        let md = notes_markdown(Some(&[("a".into(), "s".into())]), &m);
        assert!(md.contains("1 episode(s)") && md.contains("a on s"), "{md}");
        assert!(md.contains("h1 (cpu), 1 thread(s): 1"), "{md}");
        assert!(notes_markdown(Some(&[]), &BTreeMap::new()).is_empty());
    }
}
