//! The rapier camera body: exact free flight, contact, teleport, determinism, cost.

use std::time::Instant;

use mpcvs_env::EnvError;
use mpcvs_env::Twist;
use mpcvs_env::dynamics::{CameraBody, DynamicsConfig};
use mpcvs_env::se3::{exp_twist, pose_error, so3_left_jacobian};
use mpcvs_scenes::{Material, Mesh, Scene, TextureSource};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

const TOL_M: f64 = 1e-5;
const TOL_RAD: f64 = 1e-5;
const RADIUS_M: f64 = 0.05;

/// A tiny deterministic generator (splitmix64), so the test does not depend
/// on a particular `rand` API.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    fn sym(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn vec(&mut self, scale: f64) -> Vector3<f64> {
        Vector3::new(self.sym(), self.sym(), self.sym()) * scale
    }
    /// A vector of norm at most `max_norm`, uniform in direction.
    fn vec_norm(&mut self, max_norm: f64) -> Vector3<f64> {
        let v = self.vec(1.0);
        let n = v.norm().max(1e-12);
        v / n * (max_norm * (self.sym() * 0.5 + 0.5))
    }
    fn pose(&mut self, half_extent_m: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.vec(half_extent_m)),
            UnitQuaternion::from_scaled_axis(self.vec_norm(std::f64::consts::PI)),
        )
    }
}

/// A quad grid on the plane spanned by `u` and `v` from `origin`, with
/// `n x n` cells (2 n^2 triangles).
fn grid(origin: [f64; 3], u: [f64; 3], v: [f64; 3], n: u32) -> Mesh {
    let mut positions_m = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (a, b) = (i as f64 / n as f64, j as f64 / n as f64);
            let p: [f32; 3] = std::array::from_fn(|k| (origin[k] + a * u[k] + b * v[k]) as f32);
            positions_m.push(p);
            uvs.push([a as f32, b as f32]);
        }
    }
    let mut triangles = Vec::new();
    let idx = |i: u32, j: u32| j * (n + 1) + i;
    for j in 0..n {
        for i in 0..n {
            triangles.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            triangles.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
    Mesh {
        positions_m,
        uvs,
        triangles,
        material: 0,
    }
}

fn scene_of(name: &str, meshes: Vec<Mesh>) -> Scene {
    Scene {
        name: name.into(),
        meshes,
        materials: vec![Material {
            name: "grey".into(),
            texture: TextureSource::Solid { rgb: [128; 3] },
        }],
        solids: vec![],
        interior: None,
    }
}

/// A closed axis-aligned box room `[-h, h]^3`, each face an `n x n` grid.
fn box_room(h: f64, n: u32) -> Scene {
    let s = 2.0 * h;
    let meshes = vec![
        grid([-h, -h, -h], [s, 0.0, 0.0], [0.0, s, 0.0], n), // floor z = -h
        grid([-h, -h, h], [0.0, s, 0.0], [s, 0.0, 0.0], n),  // ceiling z = +h
        grid([-h, -h, -h], [0.0, s, 0.0], [0.0, 0.0, s], n), // wall x = -h
        grid([h, -h, -h], [0.0, 0.0, s], [0.0, s, 0.0], n),  // wall x = +h
        grid([-h, -h, -h], [0.0, 0.0, s], [s, 0.0, 0.0], n), // wall y = -h
        grid([-h, h, -h], [s, 0.0, 0.0], [0.0, 0.0, s], n),  // wall y = +h
    ];
    scene_of("box-room", meshes)
}

fn body_at(scene: &Scene, pose: Isometry3<f64>) -> CameraBody {
    CameraBody::new(scene, pose, &DynamicsConfig::default()).unwrap()
}

/// Translation and rotation (rad) distance between two poses.
fn err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let (t, r_deg) = pose_error(a, b);
    (t, r_deg.to_radians())
}

#[test]
fn free_flight_matches_exp_per_step() {
    let scene = box_room(10.0, 1);
    let mut body = body_at(&scene, Isometry3::identity());
    let mut rng = Rng(7);
    let (mut max_dev_m, mut max_dev_rad) = (0.0f64, 0.0f64);
    let (mut max_pose_m, mut max_pose_rad) = (0.0f64, 0.0f64);
    let mut count = 0;
    for dt_s in [1.0 / 240.0, 0.01, 1.0 / 60.0, 0.05] {
        for case in 0..2000 {
            let (v, w) = match case % 5 {
                0 => (rng.vec_norm(1.8), rng.vec_norm(2.0)),
                1 => (Vector3::zeros(), rng.vec_norm(2.0)),
                2 => (rng.vec_norm(1.8), Vector3::zeros()),
                3 => (rng.vec_norm(1e-7), rng.vec_norm(1e-7)),
                _ => (rng.vec_norm(1.8), rng.vec_norm(1e-6)),
            };
            let twist = Twist {
                linear_mps: v,
                angular_radps: w,
            };
            let start = rng.pose(8.0);
            body.set_pose(start);
            let out = body.step(&twist, dt_s).unwrap();
            assert!(!out.collided, "free flight reported a contact: {twist:?}");
            let exact = start * exp_twist(&twist, dt_s);
            let (e_m, e_rad) = err(&out.world_from_camera, &exact);
            max_pose_m = max_pose_m.max(e_m);
            max_pose_rad = max_pose_rad.max(e_rad);
            max_dev_m = max_dev_m.max(out.rapier_deviation_m);
            max_dev_rad = max_dev_rad.max(out.rapier_deviation_rad);
            count += 1;
        }
    }
    println!(
        "{count} steps: rapier vs exp max {max_dev_m:.3e} m, {max_dev_rad:.3e} rad; \
         reported pose vs exp max {max_pose_m:.3e} m, {max_pose_rad:.3e} rad"
    );
    assert!(max_dev_m <= TOL_M && max_dev_rad <= TOL_RAD);
    assert!(max_pose_m <= TOL_M && max_pose_rad <= TOL_RAD);
}

#[test]
fn the_velocity_correction_is_needed() {
    // Why the body does not simply set linvel = R v, angvel = R w: over one
    // step at |v| = 1.8 m/s, |w| = 2 rad/s, dt = 0.05 s, the straight-line
    // translation misses the exponential's arc by |(V(w dt) - I) v dt|, far
    // beyond the tolerance; rapier's half-angle-tangent substeps (4 of them)
    // would also under-rotate, by a smaller amount.
    let (dt_s, substeps) = (0.05f64, 4.0f64);
    let v = Vector3::new(1.8, 0.0, 0.0);
    let w = Vector3::new(0.0, 0.0, 2.0);
    let translation_gap_m =
        ((so3_left_jacobian(&(w * dt_s)) - Matrix3::identity()) * v * dt_s).norm();
    let h = dt_s / substeps;
    let rotation_gap_rad = w.norm() * dt_s - substeps * 2.0 * (w.norm() * h / 2.0).atan();
    println!("naive velocities: {translation_gap_m:.3e} m, {rotation_gap_rad:.3e} rad per step");
    assert!(translation_gap_m > 100.0 * TOL_M);
    assert!(rotation_gap_rad > 1e-6);
}

#[test]
fn multi_step_trajectory_stays_exact() {
    let scene = box_room(10.0, 1);
    let start = Isometry3::from_parts(
        Translation3::new(-6.0, 3.0, 1.0),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
    );
    let mut body = body_at(&scene, start);
    let mut reference = start;
    let dt_s = 1.0 / 240.0;
    let (mut max_dev_m, mut max_dev_rad) = (0.0f64, 0.0f64);
    let mut path_m = 0.0;
    for k in 0..1500 {
        let s = k as f64 * dt_s;
        let twist = Twist::from_array([
            0.8 * (0.7 * s).cos(),
            0.5 * (1.3 * s).sin(),
            0.9,
            0.6 * (0.9 * s).sin(),
            -0.8,
            0.7 * (0.5 * s).cos(),
        ]);
        let before = body.pose();
        let out = body.step(&twist, dt_s).unwrap();
        assert!(!out.collided);
        reference *= exp_twist(&twist, dt_s);
        path_m += (out.world_from_camera.translation.vector - before.translation.vector).norm();
        max_dev_m = max_dev_m.max(out.rapier_deviation_m);
        max_dev_rad = max_dev_rad.max(out.rapier_deviation_rad);
    }
    let (e_m, e_rad) = err(&body.pose(), &reference);
    println!(
        "1500 steps, {path_m:.2} m flown: final error {e_m:.3e} m, {e_rad:.3e} rad; \
         per-step rapier deviation max {max_dev_m:.3e} m, {max_dev_rad:.3e} rad"
    );
    assert!(e_m < 1e-9 && e_rad < 1e-9);
    assert!(max_dev_m <= TOL_M && max_dev_rad <= TOL_RAD);
}

/// Fly along +x toward the wall `x = h` and return (first contact step, max x).
fn fly_into_wall(scene: &Scene, h: f64, speed_mps: f64, dt_s: f64, steps: usize) -> (usize, f64) {
    // Camera z (optical axis) along world +x.
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &Vector3::x()).unwrap();
    let start = Isometry3::from_parts(Translation3::new(0.0, 0.3, -0.2), rotation);
    let mut body = body_at(scene, start);
    let twist = Twist::from_array([0.0, 0.0, speed_mps, 0.0, 0.0, 0.0]);
    let mut first = None;
    let mut max_x = f64::NEG_INFINITY;
    for k in 1..=steps {
        let out = body.step(&twist, dt_s).unwrap();
        let x = out.world_from_camera.translation.x;
        max_x = max_x.max(x);
        if out.collided && first.is_none() {
            first = Some(k);
        }
        if first.is_none() {
            assert!(
                x + RADIUS_M <= h + 1e-6,
                "step {k}: penetrated without reporting a contact, x = {x}"
            );
        }
        assert!(
            x < h,
            "step {k}: the camera centre passed the wall, x = {x}"
        );
    }
    let first = first.expect("the camera never touched the wall");
    (first, max_x)
}

#[test]
fn flying_into_a_wall_collides_and_stops() {
    let h = 2.0;
    let room = box_room(h, 4);
    // A lone quad wall at x = h (no room around it).
    let quad = scene_of(
        "quad",
        vec![grid([h, -1.0, -1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0], 1)],
    );
    for (name, scene) in [("room", &room), ("quad", &quad)] {
        // The last case moves 0.5 m per step: rapier's continuous collision
        // detection must stop it at a 2-triangle wall.
        for (speed, dt_s) in [(1.0, 1.0 / 240.0), (1.0, 0.05), (10.0, 0.05)] {
            let expected = ((h - RADIUS_M) / (speed * dt_s)).ceil() as usize;
            let steps = expected + (0.5 / dt_s) as usize;
            let (first, max_x) = fly_into_wall(scene, h, speed, dt_s, steps);
            println!(
                "{name}, {speed} m/s, dt {dt_s:.4} s: first contact at step {first} (expected ~{expected}), \
                 max centre x {max_x:.5} (wall at {h}, radius {RADIUS_M})"
            );
            assert!(
                first + 2 >= expected && first <= expected + 1,
                "{name}: contact at {first}, expected ~{expected}"
            );
            assert!(max_x <= h - RADIUS_M + 0.01, "{name}: max x {max_x}");
        }
    }
}

#[test]
fn free_flight_in_a_room_reports_no_contact() {
    let scene = box_room(2.0, 4);
    let mut body = body_at(&scene, Isometry3::identity());
    let mut rng = Rng(11);
    let dt_s = 1.0 / 240.0;
    for _ in 0..2000 {
        let twist = Twist {
            linear_mps: rng.vec(1.0),
            angular_radps: rng.vec(1.0),
        };
        let out = body.step(&twist, dt_s).unwrap();
        assert!(!out.collided);
        // Stay near the centre: re-centre when drifting away.
        if out.world_from_camera.translation.vector.norm() > 1.0 {
            body.set_pose(Isometry3::identity());
        }
    }
    assert!(body.clearance_m() > 0.9);
}

#[test]
fn clearance_is_distance_to_nearest_surface() {
    let scene = box_room(2.0, 4);
    let body = body_at(
        &scene,
        Isometry3::translation(0.5, -1.2, 0.3), // nearest: wall y = -2
    );
    assert!(
        (body.clearance_m() - 0.8).abs() < 1e-5,
        "{}",
        body.clearance_m()
    );
}

#[test]
fn set_pose_teleports_and_resets_contact() {
    let h = 2.0;
    let scene = box_room(h, 4);
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &Vector3::x()).unwrap();
    let centre = Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.0), rotation);
    let mut body = body_at(&scene, centre);
    let push = Twist::from_array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    let dt_s = 1.0 / 60.0;
    let mut collided = false;
    for _ in 0..200 {
        collided |= body.step(&push, dt_s).unwrap().collided;
    }
    assert!(collided);
    // Teleport back: pose is exactly what was set, no residual velocity or contact.
    body.set_pose(centre);
    assert_eq!(body.pose(), centre);
    let out = body.step(&Twist::ZERO, dt_s).unwrap();
    assert!(!out.collided);
    assert_eq!(out.world_from_camera, centre);
    // And the next command behaves as in a fresh body, bit for bit.
    let twist = Twist::from_array([0.2, -0.1, 0.5, 0.3, 0.1, -0.4]);
    let mut fresh = body_at(&scene, centre);
    fresh.step(&Twist::ZERO, dt_s).unwrap();
    for _ in 0..100 {
        let a = body.step(&twist, dt_s).unwrap();
        let b = fresh.step(&twist, dt_s).unwrap();
        assert_eq!(a, b);
    }
}

#[test]
fn same_commands_give_bit_identical_poses() {
    let scene = box_room(1.0, 8);
    let run = |body: &mut CameraBody| -> Vec<Isometry3<f64>> {
        let mut rng = Rng(3);
        let mut poses = Vec::new();
        let mut collisions = 0;
        for _ in 0..1500 {
            // Biased toward +x so the run includes wall contacts.
            let mut v = rng.vec(1.0);
            v.z += 0.8;
            let twist = Twist {
                linear_mps: v,
                angular_radps: rng.vec(1.0),
            };
            let out = body.step(&twist, 1.0 / 240.0).unwrap();
            collisions += usize::from(out.collided);
            poses.push(out.world_from_camera);
        }
        assert!(collisions > 0, "the run should include contacts");
        poses
    };
    let start = Isometry3::identity();
    let mut a = body_at(&scene, start);
    let first = run(&mut a);
    let mut b = body_at(&scene, start);
    assert_eq!(first, run(&mut b));
    a.set_pose(start);
    assert_eq!(first, run(&mut a));
}

#[test]
fn invalid_input_is_an_error() {
    let mut empty = box_room(1.0, 1);
    empty.meshes.clear();
    assert!(CameraBody::new(&empty, Isometry3::identity(), &DynamicsConfig::default()).is_err());

    let mut degenerate = box_room(1.0, 1);
    for m in &mut degenerate.meshes {
        for t in &mut m.triangles {
            t[2] = t[1];
        }
    }
    let e = CameraBody::new(
        &degenerate,
        Isometry3::identity(),
        &DynamicsConfig::default(),
    );
    assert!(matches!(e, Err(EnvError::Physics(_))));

    // A few degenerate triangles among good ones are dropped, not fatal.
    let mut partly = box_room(1.0, 2);
    partly.meshes[0].triangles[0] = [0, 0, 1];
    let body = body_at(&partly, Isometry3::identity());
    assert_eq!(body.triangle_count(), 6 * 8 - 1);

    let bad_cfg = DynamicsConfig {
        collider_radius_m: -1.0,
        ..DynamicsConfig::default()
    };
    assert!(CameraBody::new(&partly, Isometry3::identity(), &bad_cfg).is_err());

    let mut body = body_at(&partly, Isometry3::identity());
    let nan = Twist::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(matches!(
        body.step(&nan, 0.01),
        Err(EnvError::NonFiniteCommand(_))
    ));
    assert!(body.step(&Twist::ZERO, 0.0).is_err());
    assert!(body.step(&Twist::ZERO, f64::NAN).is_err());
    let mut nan_pose = Isometry3::identity();
    nan_pose.translation.x = f64::NAN;
    assert!(body.try_set_pose(nan_pose).is_err());
    body.set_pose(nan_pose);
    assert_eq!(body.pose(), Isometry3::identity());
}

#[test]
fn step_cost_with_20k_triangles() {
    // 6 faces of 41 x 41 cells: 20172 triangles.
    let scene = box_room(3.0, 41);
    let mut body = body_at(&scene, Isometry3::identity());
    assert_eq!(body.triangle_count(), 6 * 2 * 41 * 41);
    let mut rng = Rng(5);
    let steps = 1500;
    let t0 = Instant::now();
    for _ in 0..steps {
        let twist = Twist {
            linear_mps: rng.vec(1.0),
            angular_radps: rng.vec(1.0),
        };
        body.step(&twist, 1.0 / 240.0).unwrap();
    }
    let per_step_ms = t0.elapsed().as_secs_f64() * 1e3 / steps as f64;
    // Near a wall (contacts with many small triangles).
    let rotation = UnitQuaternion::rotation_between(&Vector3::z(), &Vector3::x()).unwrap();
    body.set_pose(Isometry3::from_parts(
        Translation3::new(2.9, 0.1, 0.2),
        rotation,
    ));
    let push = Twist::from_array([0.3, 0.2, 1.0, 0.0, 0.0, 0.5]);
    let t1 = Instant::now();
    let mut collided = 0;
    for _ in 0..steps {
        collided += usize::from(body.step(&push, 1.0 / 240.0).unwrap().collided);
    }
    let contact_ms = t1.elapsed().as_secs_f64() * 1e3 / steps as f64;
    println!(
        "step cost, 20172 triangles: {per_step_ms:.4} ms free flight, \
         {contact_ms:.4} ms pressed against a wall ({collided} contact steps)"
    );
    assert!(collided > 0);
    assert!(per_step_ms < 1.0 && contact_ms < 1.0);
}
