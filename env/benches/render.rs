//! Renderer and exact-flow timings at the benchmark resolution (512x384) in a
//! furnished stand-in room. Run single-threaded for the acceptance numbers:
//! `RAYON_NUM_THREADS=1 cargo bench -p mpcvs-env --bench render`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use mpcvs_env::se3::exp_twist;
use mpcvs_env::{Intrinsics, Renderer, Twist, exact_flow};

fn bench(c: &mut Criterion) {
    let scene = common::bench_room();
    let renderer = match Renderer::new(&scene) {
        Ok(r) => r,
        Err(e) => panic!("bench scene: {e}"),
    };
    let k = Intrinsics::default();
    let a = common::room_pose();
    let b = a * exp_twist(&Twist::from_array([0.3, -0.2, 0.1, 0.1, 0.2, -0.1]), 0.2);
    eprintln!(
        "bench room: {} triangles, {} threads",
        renderer.triangle_count(),
        rayon::current_num_threads()
    );
    c.bench_function("render", |bch| {
        bch.iter(|| renderer.render(black_box(&a), black_box(&k)))
    });
    c.bench_function("render_depth", |bch| {
        bch.iter(|| renderer.render_depth(black_box(&a), black_box(&k)))
    });
    let da = renderer.render_depth(&a, &k);
    let db = renderer.render_depth(&b, &k);
    c.bench_function("exact_flow", |bch| {
        bch.iter(|| exact_flow(black_box(&da), &a, black_box(&db), &b, &k))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
