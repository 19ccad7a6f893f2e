//! A timing probe that reports CPU time per call (from the kernel's per-thread
//! scheduler statistics), so that numbers stay meaningful on a loaded machine.
//! Run: `cargo test -p mpcvs-env --release --test render_timing -- --ignored --nocapture`.

mod common;

use mpcvs_env::episodes::builtin_episode;
use mpcvs_env::se3::exp_twist;
use mpcvs_env::{Intrinsics, Renderer, Twist, exact_flow};

/// This thread's CPU time so far, nanoseconds (Linux only; 0 elsewhere).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Median over `reps` samples of the CPU time per call; each sample runs
/// `CALLS_PER_SAMPLE` calls because the kernel updates the counter per tick.
fn median_cpu_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    const CALLS_PER_SAMPLE: usize = 25;
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let t0 = thread_cpu_ns();
            for _ in 0..CALLS_PER_SAMPLE {
                f();
            }
            (thread_cpu_ns() - t0) as f64 * 1e-6 / CALLS_PER_SAMPLE as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

/// The heaviest benchmark scene and its initial/goal poses.
const BENCH_SCENE: &str = "test-library-a";

#[test]
#[ignore = "timing probe"]
fn cpu_time_per_call() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let k = Intrinsics::default();
    let room = Renderer::new(&common::bench_room()).unwrap();
    let a = common::room_pose();
    let b = a * exp_twist(&Twist::from_array([0.3, -0.2, 0.1, 0.1, 0.2, -0.1]), 0.2);
    let e = builtin_episode(BENCH_SCENE, 0, &k).unwrap();
    let lib = Renderer::new(&e.scene).unwrap();
    let (goal, init) = (
        e.episode.poses.world_from_goal,
        e.episode.poses.world_from_initial,
    );
    pool.install(|| {
        for (name, r, a, b) in [("stand-in room", &room, a, b), (BENCH_SCENE, &lib, goal, init)] {
            let reps = 7;
            let render = median_cpu_ms(reps, || {
                std::hint::black_box(r.render(&a, &k));
            });
            let depth = median_cpu_ms(reps, || {
                std::hint::black_box(r.render_depth(&a, &k));
            });
            let da = r.render_depth(&a, &k);
            let db = r.render_depth(&b, &k);
            let flow = median_cpu_ms(reps, || {
                std::hint::black_box(exact_flow(&da, &a, &db, &b, &k).unwrap());
            });
            println!(
                "{name}: {} triangles, one thread, median CPU ms: render {render:.2}, render_depth {depth:.2}, exact_flow {flow:.2}",
                r.triangle_count()
            );
        }
    });
}

/// One call of each on the benchmark scene, for instruction-level profiling:
/// `valgrind --tool=callgrind <test binary> --ignored --exact profile_once`.
#[test]
#[ignore = "profiling probe"]
fn profile_once() {
    let k = Intrinsics::default();
    let e = builtin_episode(BENCH_SCENE, 0, &k).unwrap();
    let r = Renderer::new(&e.scene).unwrap();
    let (goal, init) = (
        e.episode.poses.world_from_goal,
        e.episode.poses.world_from_initial,
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| {
        let fa = std::hint::black_box(r.render(&goal, &k));
        let db = std::hint::black_box(r.render_depth(&init, &k));
        std::hint::black_box(exact_flow(&fa.depth, &goal, &db, &init, &k).unwrap());
    });
}
