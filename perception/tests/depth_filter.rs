//! The inverse-depth filter against the geometry of a camera translating in
//! front of a tilted plane: flows by exact projection plus seeded noise.

use mpcvs_env::{FlowField, Intrinsics, Twist};
use mpcvs_perception::depth::{DepthConfig, flow_depth};
use mpcvs_perception::depth_filter::{FusedDepth, fuse_flow_depth};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution, Normal};

const DT_S: f64 = 1.0 / 30.0;

/// Depth of the plane `z = z0 + 0.3 y_world` along the ray of normalized
/// coordinates (x, y), for a camera whose centre is `c` (no rotation).
fn plane_depth(y: f64, c: Vector3<f64>, z0: f64) -> f64 {
    // Point c + Z (x, y, 1) on the plane: c.z + Z = z0 + 0.3 (c.y + Z y).
    (z0 + 0.3 * c.y - c.z) / (1.0 - 0.3 * y)
}

/// `F(I_t, I_{t-1})` when the camera translated by `v dt` from `c_prev`,
/// with Gaussian noise of `sigma_px`.
fn flow_to_previous(
    k: &Intrinsics,
    c_prev: Vector3<f64>,
    v: Vector3<f64>,
    z0: f64,
    sigma_px: f64,
    rng: &mut ChaCha12Rng,
) -> FlowField {
    let c_now = c_prev + v * DT_S;
    let noise = Normal::new(0.0, sigma_px).unwrap();
    let w = k.width as usize;
    let flow_px = (0..k.pixel_count())
        .map(|idx| {
            let (x, y) = k.normalized_from_pixel(idx % w, idx / w);
            let z = plane_depth(y, c_now, z0);
            let p = c_now + Vector3::new(x, y, 1.0) * z - c_prev;
            let (u, vv) = (p.x / p.z, p.y / p.z);
            [
                (k.fx * (u - x) + noise.sample(rng)) as f32,
                (k.fy * (vv - y) + noise.sample(rng)) as f32,
            ]
        })
        .collect();
    FlowField {
        width: k.width,
        height: k.height,
        flow_px,
        valid: vec![true; k.pixel_count()],
    }
}

/// Median relative depth error against the plane seen from `c`.
fn median_error(
    est: &mpcvs_perception::depth::DepthEstimate,
    k: &Intrinsics,
    c: Vector3<f64>,
    z0: f64,
) -> f64 {
    let w = k.width as usize;
    let z = est.depth_m();
    let mut e: Vec<f64> = (0..k.pixel_count())
        .filter(|&i| est.valid[i])
        .map(|i| {
            let y = k.normalized_from_pixel(i % w, i / w).1;
            let truth = plane_depth(y, c, z0);
            (f64::from(z[i]) - truth).abs() / truth
        })
        .collect();
    assert!(
        e.len() > k.pixel_count() * 9 / 10,
        "{} valid pixels",
        e.len()
    );
    e.sort_by(f64::total_cmp);
    e[e.len() / 2]
}

#[test]
fn fusing_frames_beats_one_frame_against_the_true_plane() {
    let k = Intrinsics::from_hfov(96, 72, 90.0).unwrap();
    let config = DepthConfig {
        flow_noise_px: 0.3,
        fusion_retention: 0.9,
        ..DepthConfig::default()
    };
    let mut rng = ChaCha12Rng::seed_from_u64(3);
    // About 0.4 px of parallax per frame against 0.3 px of flow noise, as a
    // servo loop sees in its last approach.
    let v = Vector3::new(0.5, -0.3, 0.4);
    let twist = Twist {
        linear_mps: v,
        angular_radps: Vector3::zeros(),
    };
    let z0 = 2.5;
    let mut c = Vector3::zeros();
    let mut fused: Option<FusedDepth> = None;
    let mut single_errors = Vec::new();
    for _ in 0..30 {
        let flow = flow_to_previous(&k, c, v, z0, 0.3, &mut rng);
        c += v * DT_S;
        let single = flow_depth(&flow, &twist, DT_S, &k, &config, None).unwrap();
        single_errors.push(median_error(&single, &k, c, z0));
        fused = Some(fuse_flow_depth(&flow, &twist, DT_S, &k, &config, fused.as_ref()).unwrap());
    }
    let fused = fused.unwrap();
    let fused_error = median_error(&fused.estimate, &k, c, z0);
    let single_error = single_errors.iter().sum::<f64>() / single_errors.len() as f64;
    // Ten frames of memory: about sqrt(10) less noise, and no bias from the
    // forward motion (the prediction moves the depth with the camera).
    assert!(
        single_error > 0.1,
        "one frame is already precise: {single_error}"
    );
    assert!(
        fused_error < single_error / 2.5,
        "fused {fused_error} vs one frame {single_error}"
    );
}

#[test]
fn without_retention_the_filter_is_one_frame_flow_depth() {
    let k = Intrinsics::from_hfov(64, 48, 90.0).unwrap();
    let config = DepthConfig {
        fusion_retention: 0.0,
        ..DepthConfig::default()
    };
    let mut rng = ChaCha12Rng::seed_from_u64(5);
    let v = Vector3::new(-0.1, 0.02, 0.2);
    let twist = Twist {
        linear_mps: v,
        angular_radps: Vector3::zeros(),
    };
    let f1 = flow_to_previous(&k, Vector3::zeros(), v, 2.0, 0.2, &mut rng);
    let f2 = flow_to_previous(&k, v * DT_S, v, 2.0, 0.2, &mut rng);
    let a = fuse_flow_depth(&f1, &twist, DT_S, &k, &config, None).unwrap();
    let b = fuse_flow_depth(&f2, &twist, DT_S, &k, &config, Some(&a)).unwrap();
    let single = flow_depth(&f2, &twist, DT_S, &k, &config, Some(&a.estimate)).unwrap();
    assert_eq!(b.estimate, single);
}

#[test]
fn a_jump_in_depth_restarts_the_pixel_from_the_measurement() {
    let k = Intrinsics::from_hfov(64, 48, 90.0).unwrap();
    let config = DepthConfig {
        flow_noise_px: 0.1,
        fusion_retention: 0.9,
        ..DepthConfig::default()
    };
    let mut rng = ChaCha12Rng::seed_from_u64(9);
    let v = Vector3::new(0.9, 0.0, 0.0);
    let twist = Twist {
        linear_mps: v,
        angular_radps: Vector3::zeros(),
    };
    let mut c = Vector3::zeros();
    let mut fused = None;
    for _ in 0..20 {
        let flow = flow_to_previous(&k, c, v, 4.0, 0.1, &mut rng);
        c += v * DT_S;
        fused = Some(fuse_flow_depth(&flow, &twist, DT_S, &k, &config, fused.as_ref()).unwrap());
    }
    // An object appears at 1 m: the plane's old estimate must not hold on.
    let flow = flow_to_previous(&k, c, v, 1.0, 0.1, &mut rng);
    c += v * DT_S;
    let after = fuse_flow_depth(&flow, &twist, DT_S, &k, &config, fused.as_ref()).unwrap();
    let err = median_error(&after.estimate, &k, c, 1.0);
    assert!(err < 0.1, "median error {err} after the jump");
}

#[test]
fn out_of_range_fusion_settings_are_refused_by_name() {
    for (config, field) in [
        (
            DepthConfig {
                fusion_retention: 1.5,
                ..DepthConfig::default()
            },
            "fusion_retention",
        ),
        (
            DepthConfig {
                flow_noise_px: 0.0,
                ..DepthConfig::default()
            },
            "flow_noise_px",
        ),
        (
            DepthConfig {
                flow_noise_px: f64::NAN,
                ..DepthConfig::default()
            },
            "flow_noise_px",
        ),
    ] {
        let e = config.validate().unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
}
