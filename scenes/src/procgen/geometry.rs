//! Mesh building: boxes, frusta and quads in local item frames.

use crate::{Mesh, Solid};

/// How a face's texture coordinates are computed.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Uv {
    /// Texture tiles in world units: one texture covers `span_m` metres along
    /// u and v; `offset` shifts it (so equal items do not look identical).
    World { span_m: [f32; 2], offset: [f32; 2] },
    /// Every face shows the rectangle `[u0, v0, u1, v1]` of the texture once.
    Rect([f32; 4]),
}

/// A horizontal placement: local `x` runs along `t`, local `y` along `n`
/// (both unit, axis-aligned, `t x n = +z`), local `z` is world `z`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Frame {
    pub origin: [f32; 2],
    pub t: [f32; 2],
    pub n: [f32; 2],
}

impl Frame {
    /// The world frame.
    pub(crate) const WORLD: Frame = Frame {
        origin: [0.0, 0.0],
        t: [1.0, 0.0],
        n: [0.0, 1.0],
    };

    /// Local point to world.
    pub(crate) fn map(&self, p: [f32; 3]) -> [f32; 3] {
        [
            self.origin[0] + self.t[0] * p[0] + self.n[0] * p[1],
            self.origin[1] + self.t[1] * p[0] + self.n[1] * p[1],
            p[2],
        ]
    }

    /// A child frame at local `(x, y)`, turned by `quarter_turns` x 90 degrees
    /// counter-clockwise about z.
    pub(crate) fn child(&self, x: f32, y: f32, quarter_turns: u32) -> Frame {
        let o = self.map([x, y, 0.0]);
        let neg = |v: [f32; 2]| [-v[0], -v[1]];
        let (t, n) = match quarter_turns % 4 {
            0 => (self.t, self.n),
            1 => (self.n, neg(self.t)),
            2 => (neg(self.t), neg(self.n)),
            _ => (neg(self.n), self.t),
        };
        Frame {
            origin: [o[0], o[1]],
            t,
            n,
        }
    }

    /// World-space axis-aligned footprint `[xmin, ymin, xmax, ymax]` of the
    /// local rectangle `[x0, y0] .. [x1, y1]`.
    pub(crate) fn footprint(&self, min: [f32; 2], max: [f32; 2]) -> [f32; 4] {
        let mut r = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
        for &(x, y) in &[
            (min[0], min[1]),
            (max[0], min[1]),
            (min[0], max[1]),
            (max[0], max[1]),
        ] {
            let p = self.map([x, y, 0.0]);
            r[0] = r[0].min(p[0]);
            r[1] = r[1].min(p[1]);
            r[2] = r[2].max(p[0]);
            r[3] = r[3].max(p[1]);
        }
        r
    }

    /// The solid box occupied by the local box `min .. max` (axis-aligned in
    /// the world because frames only turn by quarter turns).
    pub(crate) fn solid_box(&self, min: [f32; 3], max: [f32; 3]) -> Solid {
        let f = self.footprint([min[0], min[1]], [max[0], max[1]]);
        Solid::Box {
            center_m: [
                0.5 * (f[0] + f[2]),
                0.5 * (f[1] + f[3]),
                0.5 * (min[2] + max[2]),
            ],
            half_extents_m: [
                0.5 * (f[2] - f[0]),
                0.5 * (f[3] - f[1]),
                0.5 * (max[2] - min[2]),
            ],
            yaw_rad: 0.0,
        }
    }
}

/// Height below which a box's bottom face is skipped (it rests on the floor).
const ON_FLOOR_M: f32 = 1e-3;

/// Accumulates triangles, one mesh per material.
#[derive(Debug, Default)]
pub(crate) struct Builder {
    pub meshes: Vec<Mesh>,
}

impl Builder {
    pub(crate) fn new(materials: usize) -> Self {
        Builder {
            meshes: (0..materials)
                .map(|material| Mesh {
                    positions_m: Vec::new(),
                    uvs: Vec::new(),
                    triangles: Vec::new(),
                    material,
                })
                .collect(),
        }
    }

    /// A quad with corners in counter-clockwise order (seen from its front).
    pub(crate) fn quad(&mut self, mat: usize, p: [[f32; 3]; 4], uv: [[f32; 2]; 4]) {
        let Some(mesh) = self.meshes.get_mut(mat) else {
            return;
        };
        let base = mesh.positions_m.len() as u32;
        mesh.positions_m.extend_from_slice(&p);
        mesh.uvs.extend_from_slice(&uv);
        mesh.triangles.push([base, base + 1, base + 2]);
        mesh.triangles.push([base, base + 2, base + 3]);
    }

    /// The parallelogram `o + a e_s + b e_t`, `a, b` in `[0, 1]`, seen from the
    /// side `e_s x e_t` points to. For `Uv::World`, u grows along `e_s` and v
    /// shrinks along `e_t` (so on a wall with `e_t` up, images stand upright).
    pub(crate) fn face(
        &mut self,
        frame: &Frame,
        mat: usize,
        o: [f32; 3],
        e_s: [f32; 3],
        e_t: [f32; 3],
        uv: Uv,
    ) {
        let at = |a: f32, b: f32| {
            frame.map([
                o[0] + a * e_s[0] + b * e_t[0],
                o[1] + a * e_s[1] + b * e_t[1],
                o[2] + a * e_s[2] + b * e_t[2],
            ])
        };
        let len = |e: [f32; 3]| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        let tex = |a: f32, b: f32| match uv {
            Uv::World { span_m, offset } => [
                offset[0] + a * len(e_s) / span_m[0],
                offset[1] - b * len(e_t) / span_m[1],
            ],
            Uv::Rect([u0, v0, u1, v1]) => [u0 + a * (u1 - u0), v1 - b * (v1 - v0)],
        };
        self.quad(
            mat,
            [at(0.0, 0.0), at(1.0, 0.0), at(1.0, 1.0), at(0.0, 1.0)],
            [tex(0.0, 0.0), tex(1.0, 0.0), tex(1.0, 1.0), tex(0.0, 1.0)],
        );
    }

    /// An axis-aligned box `min .. max` in `frame`. Side faces are upright
    /// images; the bottom is skipped when the box rests on the floor.
    pub(crate) fn cuboid(
        &mut self,
        frame: &Frame,
        mat: usize,
        min: [f32; 3],
        max: [f32; 3],
        uv: Uv,
    ) {
        let [x0, y0, z0] = min;
        let [x1, y1, z1] = max;
        let (dx, dy, dz) = (x1 - x0, y1 - y0, z1 - z0);
        // Front (+y), back (-y), right (+x), left (-x), top, bottom.
        self.face(
            frame,
            mat,
            [x1, y1, z0],
            [-dx, 0.0, 0.0],
            [0.0, 0.0, dz],
            uv,
        );
        self.face(frame, mat, [x0, y0, z0], [dx, 0.0, 0.0], [0.0, 0.0, dz], uv);
        self.face(frame, mat, [x1, y0, z0], [0.0, dy, 0.0], [0.0, 0.0, dz], uv);
        self.face(
            frame,
            mat,
            [x0, y1, z0],
            [0.0, -dy, 0.0],
            [0.0, 0.0, dz],
            uv,
        );
        self.face(frame, mat, [x0, y0, z1], [dx, 0.0, 0.0], [0.0, dy, 0.0], uv);
        if z0 > ON_FLOOR_M {
            self.face(
                frame,
                mat,
                [x0, y1, z0],
                [dx, 0.0, 0.0],
                [0.0, -dy, 0.0],
                uv,
            );
        }
    }

    /// An upright frustum centred at local `(c[0], c[1])` from `z0` to `z1`
    /// with bottom radius `r0` and top radius `r1`, `segments` sides, capped.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn frustum(
        &mut self,
        frame: &Frame,
        mat: usize,
        c: [f32; 2],
        z: [f32; 2],
        r: [f32; 2],
        segments: u32,
        span_m: f32,
    ) {
        let n = segments.max(3);
        let Some(mesh) = self.meshes.get_mut(mat) else {
            return;
        };
        let tau = std::f32::consts::TAU;
        let circumference = tau * r[0].max(r[1]);
        let base = mesh.positions_m.len() as u32;
        // Side: a ring of n + 1 columns so u does not wrap inside a triangle.
        for i in 0..=n {
            let a = tau * i as f32 / n as f32;
            let (s, co) = a.sin_cos();
            let u = i as f32 / n as f32 * circumference / span_m;
            for k in 0..2 {
                mesh.positions_m
                    .push(frame.map([c[0] + r[k] * co, c[1] + r[k] * s, z[k]]));
                mesh.uvs.push([u, -z[k] / span_m]);
            }
        }
        for i in 0..n {
            let b0 = base + 2 * i;
            let b1 = b0 + 2;
            mesh.triangles.push([b0, b1, b1 + 1]);
            mesh.triangles.push([b0, b1 + 1, b0 + 1]);
        }
        // Caps as fans (the bottom only when lifted off the floor).
        for k in 0..2 {
            if r[k] <= 0.0 || (k == 0 && z[0] <= ON_FLOOR_M) {
                continue;
            }
            let centre = mesh.positions_m.len() as u32;
            mesh.positions_m.push(frame.map([c[0], c[1], z[k]]));
            mesh.uvs.push([0.5, 0.5]);
            for i in 0..n {
                let a = tau * i as f32 / n as f32;
                let (s, co) = a.sin_cos();
                mesh.positions_m
                    .push(frame.map([c[0] + r[k] * co, c[1] + r[k] * s, z[k]]));
                mesh.uvs
                    .push([0.5 + r[k] * co / span_m, 0.5 + r[k] * s / span_m]);
            }
            for i in 0..n {
                let a = centre + 1 + i;
                let b = centre + 1 + (i + 1) % n;
                // Top faces up (counter-clockwise seen from above), bottom down.
                if k == 1 {
                    mesh.triangles.push([centre, a, b]);
                } else {
                    mesh.triangles.push([centre, b, a]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normal(m: &Mesh, t: [u32; 3]) -> [f32; 3] {
        let p = |i: u32| m.positions_m[i as usize];
        let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ]
    }

    #[test]
    fn box_faces_point_outwards_in_any_frame() {
        for turns in 0..4 {
            let f = Frame::WORLD.child(2.0, 1.0, turns);
            let mut b = Builder::new(1);
            let (min, max) = ([0.0, 0.0, 0.5], [1.0, 0.5, 1.0]);
            b.cuboid(&f, 0, min, max, Uv::Rect([0.0, 0.0, 1.0, 1.0]));
            let m = &b.meshes[0];
            assert_eq!(m.triangles.len(), 12);
            let centre = f.map([0.5, 0.25, 0.75]);
            for &t in &m.triangles {
                let n = normal(m, t);
                let a = m.positions_m[t[0] as usize];
                let out = [a[0] - centre[0], a[1] - centre[1], a[2] - centre[2]];
                assert!(n[0] * out[0] + n[1] * out[1] + n[2] * out[2] > 0.0);
            }
        }
    }

    #[test]
    fn child_frames_stay_right_handed() {
        for turns in 0..4 {
            let f = Frame::WORLD.child(0.0, 0.0, turns);
            assert!((f.t[0] * f.n[1] - f.t[1] * f.n[0] - 1.0).abs() < 1e-6);
        }
    }
}
