//! A timing probe that reports CPU time per call (from the kernel's per-thread
//! scheduler statistics), so that numbers stay meaningful on a loaded machine.
//! Run: `cargo test -p mpcvs-env --release --test render_timing -- --ignored --nocapture`.

mod common;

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

#[test]
#[ignore = "timing probe"]
fn cpu_time_per_call() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let r = Renderer::new(&common::bench_room()).unwrap();
    let k = Intrinsics::default();
    let a = common::room_pose();
    let b = a * exp_twist(&Twist::from_array([0.3, -0.2, 0.1, 0.1, 0.2, -0.1]), 0.2);
    pool.install(|| {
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
            "{} triangles, one thread, median CPU ms: render {render:.2}, render_depth {depth:.2}, exact_flow {flow:.2}",
            r.triangle_count()
        );
    });
}
