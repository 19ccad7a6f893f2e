//! Shards: three `reproduce --shard I/3` processes started at once into one
//! directory, then `report`, give the table of the unsharded run (timings
//! aside); a missing shard is named by `report`; a re-submitted shard skips
//! what is finished; a Slurm array's variables give the shard. The same for
//! a robustness study (`noise-sweep --shard`).

mod common;
use common::table_without_timings;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// A small study: 2 agents x 3 scenes at the quick profile's size.
const STUDY: [&str; 6] = [
    "--quick",
    "--agents",
    "dfvs,cem-mpc",
    "--scenes",
    "test-bedroom-a,test-kitchen-b,test-office-a",
    "--no-progress",
];

fn mpcvs(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mpcvs"));
    c.args(args);
    // The test itself may run inside a Slurm job.
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
    ] {
        c.env_remove(v);
    }
    c
}

fn ok(out: Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn reproduce(out: &Path, extra: &[&str]) -> Command {
    let mut args = vec!["reproduce", "--out", out.to_str().unwrap(), "--jobs", "1"];
    args.extend_from_slice(&STUDY);
    args.extend_from_slice(extra);
    mpcvs(&args)
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mpcvs-shards-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn finished(dir: &Path) -> usize {
    let mut n = 0;
    for agent in std::fs::read_dir(dir.join("runs"))
        .into_iter()
        .flatten()
        .flatten()
    {
        for scene in std::fs::read_dir(agent.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            n += usize::from(scene.path().join("summary.json").exists());
        }
    }
    n
}

/// `count` shards of one study started at once (`command(["--shard",
/// "I/N"])`), awaited; their standard outputs, in shard order.
fn shards_at_once(count: usize, command: impl Fn(&[&str]) -> Command) -> Vec<String> {
    let children: Vec<Child> = (0..count)
        .map(|i| {
            command(&["--shard", &format!("{i}/{count}")])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    children
        .into_iter()
        .enumerate()
        .map(|(i, c)| ok(c.wait_with_output().unwrap(), &format!("shard {i}/{count}")))
        .collect()
}

#[test]
fn three_shards_at_once_merge_into_the_unsharded_table() {
    let whole = temp_dir("whole");
    ok(reproduce(&whole, &[]).output().unwrap(), "unsharded");

    let sharded = temp_dir("sharded");
    for (i, text) in shards_at_once(3, |extra| reproduce(&sharded, extra))
        .into_iter()
        .enumerate()
    {
        assert!(
            text.contains(&format!("shard {i}/3: ran 2 episodes")),
            "{text}"
        );
    }
    // A shard writes no report; and no temporary file is left behind.
    assert!(!sharded.join("table.md").exists());
    assert_eq!(finished(&sharded), 6);
    let leftovers: Vec<_> = walk(&sharded)
        .into_iter()
        .filter(|p| p.to_string_lossy().contains(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    let text = ok(
        mpcvs(&["report", "--out", sharded.to_str().unwrap()])
            .output()
            .unwrap(),
        "report",
    );
    assert!(!text.contains("not finished"), "{text}");
    assert_eq!(
        table_without_timings(&sharded),
        table_without_timings(&whole)
    );

    // Re-submitted, a shard finds its episodes finished.
    let text = ok(
        reproduce(&sharded, &["--shard", "1/3"]).output().unwrap(),
        "re-submitted shard",
    );
    assert!(text.contains("shard 1/3: ran 0 episodes"), "{text}");
}

#[test]
fn report_names_the_episodes_of_a_shard_not_run() {
    let dir = temp_dir("partial");
    // Slurm's variables stand for --shard (an array --array=4-6, task 5).
    let text = ok(
        reproduce(&dir, &[])
            .env("SLURM_ARRAY_TASK_ID", "5")
            .env("SLURM_ARRAY_TASK_MIN", "4")
            .env("SLURM_ARRAY_TASK_MAX", "6")
            .output()
            .unwrap(),
        "shard from Slurm",
    );
    assert!(text.contains("shard 1/3: ran 2 episodes"), "{text}");
    let text = ok(
        mpcvs(&["report", "--out", dir.to_str().unwrap()])
            .output()
            .unwrap(),
        "report",
    );
    assert!(text.contains("4 episode(s)"), "{text}");
    let md = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        md.contains("4 episode(s) of this directory's configuration have not finished"),
        "{md}"
    );

    // A bad shard is refused before anything runs.
    let out = reproduce(&temp_dir("bad"), &["--shard", "3/3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("does not exist"));
}

fn noise_sweep(out: &Path, extra: &[&str]) -> Command {
    let mut args = vec![
        "noise-sweep",
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "1",
        "--seeds",
        "2",
        "--model",
        "latency",
        "--levels",
        "3",
        "--model",
        "gain-bias",
        "--levels",
        "0.3",
        "--quick",
        "--agents",
        "dfvs",
        "--scenes",
        "test-bedroom-a,test-kitchen-b",
        "--no-progress",
    ];
    args.extend_from_slice(extra);
    mpcvs(&args)
}

/// noise.csv's rows, which hold no timings.
fn noise_rows(dir: &Path) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(dir.join("noise.csv")).unwrap();
    r.records()
        .map(|rec| rec.unwrap().iter().map(str::to_string).collect())
        .collect()
}

#[test]
fn noise_study_shards_merge_into_the_unsharded_report() {
    // 2 seeds x 2 cells x 2 scenes: 8 jobs, numbered across the cells.
    let whole = temp_dir("noise-whole");
    ok(noise_sweep(&whole, &[]).output().unwrap(), "unsharded");
    let sharded = temp_dir("noise-sharded");
    // Jobs 0..8 in 3 shards: 3, 3 and 2 of them.
    for (i, text) in shards_at_once(3, |extra| noise_sweep(&sharded, extra))
        .into_iter()
        .enumerate()
    {
        let want = if i == 2 { 2 } else { 3 };
        assert!(
            text.contains(&format!("shard {i}/3: ran {want} episodes")),
            "{text}"
        );
    }
    assert!(
        !sharded.join("noise.md").exists(),
        "a shard writes no report"
    );
    let text = ok(
        mpcvs(&["report", "--out", sharded.to_str().unwrap()])
            .output()
            .unwrap(),
        "report",
    );
    assert!(text.contains("8 episodes of a robustness study"), "{text}");
    assert!(!text.contains("not finished"), "{text}");
    assert_eq!(noise_rows(&sharded), noise_rows(&whole));
    assert!(sharded.join("noise.svg").exists());

    // One shard alone: the report names what the others would have run.
    let partial = temp_dir("noise-partial");
    ok(
        noise_sweep(&partial, &["--shard", "0/3"]).output().unwrap(),
        "one shard",
    );
    let text = ok(
        mpcvs(&["report", "--out", partial.to_str().unwrap()])
            .output()
            .unwrap(),
        "partial report",
    );
    assert!(text.contains("5 episode(s)"), "{text}");
    assert!(
        text.contains("latency-3/seed-0: dfvs on test-kitchen-b"),
        "{text}"
    );
}

/// A stand-in for Slurm's `sbatch`: runs an `--array=MIN-MAX` job's tasks
/// one after another with the variables Slurm sets, and any other job at
/// once; prints a job id as `--parsable` does.
const FAKE_SBATCH: &str = r#"#!/usr/bin/env bash
set -euo pipefail
array=""
while [[ $1 == --* ]]; do
  case $1 in
    --array=*) array=${1#--array=} ;;
  esac
  shift
done
script=$1; shift
if [[ -n $array ]]; then
  lo=${array%-*}; hi=${array#*-}
  for ((id = lo; id <= hi; id++)); do
    SLURM_ARRAY_TASK_ID=$id SLURM_ARRAY_TASK_MIN=$lo SLURM_ARRAY_TASK_MAX=$hi \
      SLURM_ARRAY_TASK_COUNT=$((hi - lo + 1)) bash "$script" "$@" >> "$SBATCH_LOG" 2>&1
  done
else
  bash "$script" "$@" >> "$SBATCH_LOG" 2>&1
fi
echo $RANDOM
"#;

#[test]
fn the_slurm_scripts_run_a_noise_study_and_its_report() {
    let dir = temp_dir("slurm");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let sbatch = bin.join("sbatch");
    std::fs::write(&sbatch, FAKE_SBATCH).unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/slurm");
    let out = dir.join("study");
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut c = Command::new("bash");
    c.arg(scripts.join("submit-noise-sweep.sh"))
        .args(["2", out.to_str().unwrap()])
        .args([
            "--seeds",
            "2",
            "--model",
            "latency",
            "--levels",
            "3",
            "--model",
            "gain-bias",
            "--levels",
            "0.3",
            "--quick",
            "--agents",
            "dfvs",
            "--scenes",
            "test-bedroom-a,test-kitchen-b",
        ])
        .env("PATH", path)
        .env("MPCVS", env!("CARGO_BIN_EXE_mpcvs"))
        .env("SBATCH_LOG", dir.join("sbatch.log"));
    let text = ok(c.output().unwrap(), "submit-noise-sweep.sh");
    assert!(text.contains("(2 shards)"), "{text}");
    let log = std::fs::read_to_string(dir.join("sbatch.log")).unwrap();
    assert!(log.contains("shard 0/2: ran 4 episodes"), "{log}");
    assert!(log.contains("shard 1/2: ran 4 episodes"), "{log}");
    assert!(log.contains("8 episodes of a robustness study"), "{log}");
    assert!(out.join("noise.md").exists() && out.join("noise.svg").exists());
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}
