//! The benchmark suite's episodes meet the protocol, and the renderer's exact
//! flow explains every initial-goal pair.

use mpcvs_env::episodes::{Clearance, MIN_CLEARANCE_M, builtin_episode};
use mpcvs_env::flow::warp_backward;
use mpcvs_env::se3::pose_error;
use mpcvs_env::{Intrinsics, Renderer, exact_flow};
use mpcvs_scenes::builtin::{self, Split};

#[test]
fn ten_test_episodes_match_the_papers_difficulty() {
    let k = Intrinsics::default();
    let tests: Vec<_> = builtin::suite()
        .into_iter()
        .filter(|s| s.split == Split::Test)
        .collect();
    assert_eq!(tests.len(), 10);
    let train = builtin::suite()
        .into_iter()
        .filter(|s| s.split == Split::Train)
        .count();
    assert!(train >= 20);
    let (mut sum_t, mut sum_r) = (0.0, 0.0);
    for s in &tests {
        let e = builtin_episode(&s.name, 0, &k).unwrap();
        let p = e.episode.poses;
        let (t, r) = pose_error(&p.world_from_initial, &p.world_from_goal);
        sum_t += t;
        sum_r += r;
        let clearance = Clearance::new(&e.scene);
        for pose in [p.world_from_initial, p.world_from_goal] {
            let c = clearance.clearance_m(&pose.translation.vector);
            assert!(c >= MIN_CLEARANCE_M, "{}: clearance {c}", s.name);
        }
        // Overlap, recomputed here from the renderer rather than trusted.
        let renderer = Renderer::new_geometry_only(&e.scene).unwrap();
        let goal = renderer.render_depth(&p.world_from_goal, &k);
        let init = renderer.render_depth(&p.world_from_initial, &k);
        let flow = exact_flow(&goal, &p.world_from_goal, &init, &p.world_from_initial, &k).unwrap();
        let overlap = flow.valid.iter().filter(|v| **v).count() as f64 / flow.valid.len() as f64;
        assert!(overlap >= 0.5, "{}: overlap {overlap}", s.name);
    }
    let (mean_t, mean_r) = (sum_t / 10.0, sum_r / 10.0);
    assert!(
        (mean_t - 1.66).abs() <= 0.10,
        "mean initial error {mean_t} m"
    );
    assert!(
        (mean_r - 21.4).abs() <= 2.0,
        "mean initial error {mean_r} deg"
    );
}

#[test]
fn exact_flow_warps_goal_onto_initial_on_every_benchmark_pair() {
    let k = Intrinsics::default();
    for s in builtin::suite()
        .into_iter()
        .filter(|s| s.split == Split::Test)
    {
        let e = builtin_episode(&s.name, 0, &k).unwrap();
        let p = e.episode.poses;
        let renderer = Renderer::new(&e.scene).unwrap();
        let a = renderer.render(&p.world_from_initial, &k);
        let b = renderer.render(&p.world_from_goal, &k);
        let flow = exact_flow(
            &a.depth,
            &p.world_from_initial,
            &b.depth,
            &p.world_from_goal,
            &k,
        )
        .unwrap();
        let (warped, mask) = warp_backward(&b.rgb, &flow);
        let ga = a.rgb.grey();
        let gw = warped.grey();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for i in 0..ga.len() {
            if mask[i] {
                sum += f64::from((ga[i] - gw[i]).abs());
                n += 1;
            }
        }
        let mad = sum / n.max(1) as f64;
        // Only the part of the initial view that the goal view also sees is checked.
        assert!(n > ga.len() / 10, "{}: only {n} valid pixels", s.name);
        assert!(mad < 6.0, "{}: warp MAD {mad:.2} grey levels", s.name);
        eprintln!("{}: warp MAD {mad:.2} over {n} px", s.name);
    }
}
