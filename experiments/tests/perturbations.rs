//! The robustness sweep's perturbation models in closed loop: level 0 of
//! each is the unperturbed episode bit for bit; a nonzero level changes the
//! episode and repeats it exactly, on one thread or two; the environment's
//! convergence test stays on the clean images; the command line refuses bad
//! models and levels with messages that name them.

use std::process::Command;

use mpcvs_env::episodes::builtin_episode;
use mpcvs_env::{Env, Intrinsics, Twist};
use mpcvs_experiments::commands::noise_sweep::Model;
use mpcvs_experiments::config::ExperimentConfig;
use mpcvs_experiments::runner::run_episode;

const SCENE: &str = "test-kitchen-b";
const STEPS: usize = 30;
const SEED: u64 = 4;

/// A nonzero level of every model, strong enough to show within `STEPS`.
const LEVELS: [(Model, f64); 6] = [
    (Model::Iid, 0.2),
    (Model::Ou, 0.2),
    (Model::GainBias, 0.3),
    (Model::Latency, 3.0),
    (Model::Image, 10.0),
    (Model::Calibration, 0.1),
];

/// Per step: pose, limited command, photometric error.
type Trajectory = Vec<[f64; 14]>;

fn small_config() -> ExperimentConfig {
    let mut c = ExperimentConfig::default();
    c.env.intrinsics = Intrinsics::from_hfov(128, 96, 90.0).unwrap();
    c.env.max_steps = STEPS;
    c
}

/// A dfvs episode with `c`'s environment and pipeline on `threads` threads.
fn episode(c: &ExperimentConfig, threads: usize) -> Trajectory {
    let table = c.agent_table(&c.agents["dfvs"]);
    let mut agent = mpcvs_agents::build_agent("dfvs", &table).unwrap();
    let k = c.env.intrinsics;
    let e = builtin_episode(SCENE, 0, &k).unwrap();
    let config = c.env.clone().for_inputs(agent.privileged_inputs());
    let mut env = Env::new(&e.scene, e.episode.poses, config).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let r = pool.install(|| run_episode(&mut agent, &mut env, SCENE, SEED).unwrap());
    r.steps
        .iter()
        .map(|s| {
            [
                s.x_m,
                s.y_m,
                s.z_m,
                s.qw,
                s.qx,
                s.qy,
                s.qz,
                s.vx_mps,
                s.vy_mps,
                s.vz_mps,
                s.wx_radps,
                s.wy_radps,
                s.wz_radps,
                s.photometric_error,
            ]
        })
        .collect()
}

/// The configuration of `model` at `level`.
fn perturbed(model: Model, level: f64) -> ExperimentConfig {
    let mut c = small_config();
    model.apply(level, &mut c).unwrap();
    c
}

/// The unperturbed episode with the pipeline `model` runs with.
fn unperturbed(model: Model) -> ExperimentConfig {
    let mut c = small_config();
    if let Some((flow, depth)) = model.pipeline() {
        c.flow = flow.into();
        c.depth = depth.into();
    }
    c
}

#[test]
fn level_zero_of_every_model_is_the_unperturbed_episode() {
    for model in Model::ALL {
        let base = episode(&unperturbed(model), 2);
        assert!(base.len() > 10, "{}: {} steps", model.name(), base.len());
        let zero = episode(&perturbed(model, 0.0), 2);
        assert!(
            zero == base,
            "{}: level 0 changed the episode",
            model.name()
        );
    }
}

#[test]
fn every_model_changes_the_episode_and_repeats_it_bit_for_bit() {
    for (model, level) in LEVELS {
        let c = perturbed(model, level);
        let one = episode(&c, 1);
        let two = episode(&c, 2);
        let again = episode(&c, 2);
        let name = model.name();
        assert!(one == two, "{name}: 1 and 2 threads differ");
        assert!(two == again, "{name}: two runs differ");
        let base = episode(&unperturbed(model), 2);
        let poses = |t: &Trajectory| -> Vec<[f64; 7]> {
            t.iter().map(|s| s[..7].try_into().unwrap()).collect()
        };
        assert!(
            poses(&one) != poses(&base),
            "{name} at {level} left the trajectory unchanged"
        );
    }
}

#[test]
fn the_convergence_test_stays_on_the_clean_images() {
    // A constant command flies the same path, so the environment's own error
    // must not change, while the agent sees other images and intrinsics.
    let run = |model: Model, level: f64| {
        let c = perturbed(model, level);
        let e = builtin_episode(SCENE, 0, &c.env.intrinsics).unwrap();
        let mut env = Env::new(&e.scene, e.episode.poses, c.env.clone()).unwrap();
        let (first, info) = env.reset(SEED);
        let cmd = Twist::from_array([0.1, 0.0, 0.2, 0.0, 0.1, 0.0]);
        let mut errors = vec![info.photometric_error];
        let mut last = first.clone();
        for _ in 0..5 {
            let s = env.step(&cmd).unwrap();
            errors.push(s.info.photometric_error);
            last = s.observation;
        }
        (errors, first, last)
    };
    let (clean_errors, clean_first, clean_last) = run(Model::Image, 0.0);
    let (errors, first, last) = run(Model::Image, 20.0);
    assert_eq!(errors, clean_errors);
    assert_ne!(last.rgb, clean_last.rgb);
    assert_ne!(
        *first.goal_rgb, *clean_first.goal_rgb,
        "the goal has sensor noise"
    );
    let (errors, first, _) = run(Model::Calibration, 0.2);
    assert_eq!(errors, clean_errors);
    assert_ne!(first.intrinsics, clean_first.intrinsics);
    assert_eq!(clean_first.intrinsics, small_config().env.intrinsics);
}

fn mpcvs_fails(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_mpcvs"))
        .args(args)
        .output()
        .unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).to_string()
}

#[test]
fn bad_models_and_levels_are_refused_before_anything_runs() {
    let dir = std::env::temp_dir().join(format!("mpcvs-perturb-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let base = ["noise-sweep", "--quick", "--no-progress", "--out", d];
    let with = |extra: &[&str]| {
        let mut v = base.to_vec();
        v.extend_from_slice(extra);
        mpcvs_fails(&v)
    };
    let e = with(&["--model", "drift", "--levels", "1"]);
    assert!(
        e.contains("unknown model `drift`") && e.contains("calibration"),
        "{e}"
    );
    let e = with(&["--model", "latency", "--levels", "0,2.5"]);
    assert!(
        e.contains("`latency` level 2.5") && e.contains("whole number"),
        "{e}"
    );
    let e = with(&["--model", "calibration", "--levels", "0.1,0.95"]);
    assert!(
        e.contains("perturb.calibration_error") && e.contains("0.95"),
        "{e}"
    );
    let e = with(&["--model", "ou", "--levels", "0.1,-1"]);
    assert!(e.contains("`ou` level -1") && e.contains(">= 0"), "{e}");
    let e = with(&["--model", "image", "--levels", "5,x"]);
    assert!(e.contains("`x`") && e.contains("not a number"), "{e}");
    let e = with(&["--model", "ou", "--levels", "0.1", "--model", "iid"]);
    assert!(e.contains("every --model needs its own --levels"), "{e}");
    let e = with(&["--sigmas", "0.1", "--model", "ou"]);
    assert!(e.contains("--sigmas"), "{e}");
    // Nothing ran: no cell directory was made.
    assert!(
        std::fs::read_dir(&dir).map_or(true, |mut d| d.next().is_none()),
        "a refused sweep left files in {d}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn scenes_of_one_run_meet_independent_noise_and_agents_the_same() {
    use mpcvs_experiments::runner::env_seed;
    let scenes = ["test-kitchen-b", "test-office-a", "test-bedroom-a"];
    let seeds: Vec<u64> = scenes.iter().map(|s| env_seed(SEED, s)).collect();
    assert!(seeds[0] != seeds[1] && seeds[1] != seeds[2] && seeds[0] != seeds[2]);
    assert_eq!(
        env_seed(SEED, scenes[0]),
        seeds[0],
        "a function of its inputs"
    );
    assert_ne!(env_seed(SEED + 1, scenes[0]), seeds[0]);
    // The environment is reset with it, and the summary records it.
    let mut c = small_config();
    Model::Iid.apply(0.2, &mut c).unwrap();
    let table = c.agent_table(&c.agents["dfvs"]);
    let mut agent = mpcvs_agents::build_agent("dfvs", &table).unwrap();
    let k = c.env.intrinsics;
    let e = builtin_episode(SCENE, 0, &k).unwrap();
    let config = c.env.clone().for_inputs(agent.privileged_inputs());
    let mut env = Env::new(&e.scene, e.episode.poses, config.clone()).unwrap();
    let r = run_episode(&mut agent, &mut env, SCENE, SEED).unwrap();
    assert_eq!(r.summary.env_seed, env_seed(SEED, SCENE));
    // Replaying the first commands with that seed flies the same poses.
    let mut replay = Env::new(&e.scene, e.episode.poses, config).unwrap();
    replay.reset(env_seed(SEED, SCENE));
    for s in r.steps.iter().take(5) {
        let cmd = Twist::from_array([
            s.vx_mps, s.vy_mps, s.vz_mps, s.wx_radps, s.wy_radps, s.wz_radps,
        ]);
        let out = replay.step(&cmd).unwrap();
        let p = out.info.world_from_camera.translation.vector;
        assert_eq!([p.x, p.y, p.z], [s.x_m, s.y_m, s.z_m]);
    }
}
