//! The viewport camera: orbit about a target, pan, zoom, frame-all; rays for picking.

/// 4x4 column-major matrix.
pub type Mat4 = [[f32; 4]; 4];

/// An orbit camera (z up).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// Point orbited about, metres.
    pub target: [f64; 3],
    /// Azimuth about z, radians.
    pub yaw: f64,
    /// Elevation, radians (clamped short of the poles).
    pub pitch: f64,
    /// Distance from the target, metres.
    pub distance: f64,
    /// Vertical field of view, radians.
    pub fov_y: f64,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self { target: [0.0; 3], yaw: -0.9, pitch: 0.45, distance: 0.1, fov_y: 0.8 }
    }
}

use crate::geometry::{cross, dot, normalize, sub};

impl OrbitCamera {
    /// Eye position.
    pub fn eye(&self) -> [f64; 3] {
        let (cp, sp) = (self.pitch.cos(), self.pitch.sin());
        let d = [cp * self.yaw.cos(), cp * self.yaw.sin(), sp];
        [0, 1, 2].map(|k| self.target[k] + self.distance * d[k])
    }

    /// Right, up and forward unit vectors.
    pub fn basis(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let f = normalize(sub(self.target, self.eye()));
        let r = normalize(cross(f, [0.0, 0.0, 1.0]));
        let u = cross(r, f);
        (r, u, f)
    }

    /// Rotates by a mouse drag (pixels).
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw -= f64::from(dx) * 0.01;
        self.pitch = (self.pitch + f64::from(dy) * 0.01).clamp(-1.55, 1.55);
    }

    /// Moves the target in the view plane by a drag of `dx, dy` pixels in a view `height` high.
    pub fn pan(&mut self, dx: f32, dy: f32, height: f32) {
        let (r, u, _) = self.basis();
        let per_px = 2.0 * self.distance * (self.fov_y / 2.0).tan() / f64::from(height.max(1.0));
        for k in 0..3 {
            self.target[k] += (-f64::from(dx) * r[k] + f64::from(dy) * u[k]) * per_px;
        }
    }

    /// Zooms by `steps` (positive: closer).
    pub fn zoom(&mut self, steps: f32) {
        self.distance = (self.distance * (-f64::from(steps) * 0.1).exp()).clamp(1e-5, 1e3);
    }

    /// Frames the box `lo..hi`.
    pub fn frame(&mut self, lo: [f64; 3], hi: [f64; 3]) {
        self.target = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let radius = 0.5 * dot(sub(hi, lo), sub(hi, lo)).sqrt();
        self.distance = (radius / (self.fov_y / 2.0).sin() * 1.1).max(1e-4);
    }

    /// Frames the box `lo..hi` facing its largest extent: the view looks along the box's
    /// shortest axis (turned a little off it, so the view still reads as 3D), from the side
    /// away from `centroid` (a hemisphere is seen from its convex, lateral side), at the
    /// distance where the box's corners fill the view of `aspect` (width / height).
    pub fn frame_facing(&mut self, lo: [f64; 3], hi: [f64; 3], centroid: [f64; 3], aspect: f32) {
        let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
        let ext = [0, 1, 2].map(|k| hi[k] - lo[k]);
        let k = (0..3).min_by(|&a, &b| ext[a].total_cmp(&ext[b])).unwrap_or(2);
        // The eye is on the side of the centre away from the centroid (the negative side when
        // they coincide).
        let side = if centre[k] - centroid[k] > 1e-9 * ext[k].max(1e-300) { 1.0 } else { -1.0 };
        const TILT: f64 = 0.3;
        let (yaw, pitch) = match k {
            0 => (if side > 0.0 { 0.0 } else { std::f64::consts::PI } - TILT, TILT),
            1 => (side * std::f64::consts::FRAC_PI_2 - TILT, TILT),
            // Seen from above or below, with +y up the screen.
            _ => (-std::f64::consts::FRAC_PI_2, side * (std::f64::consts::FRAC_PI_2 - TILT)),
        };
        self.yaw = yaw;
        self.pitch = pitch.clamp(-1.55, 1.55);
        self.target = centre;
        let (r, u, f) = self.basis();
        let ty = (self.fov_y / 2.0).tan();
        let tx = ty * f64::from(aspect.max(1e-3));
        let corners: Vec<[f64; 3]> =
            (0..8).map(|i| [0, 1, 2].map(|j| if i & (1 << j) == 0 { lo[j] } else { hi[j] })).collect();
        // Perspective makes the near corners spread further than the far ones, so the box is
        // not centred on screen about its centre: the target moves across the view to centre
        // it, and the distance is fitted again (a few rounds settle it).
        for _ in 0..4 {
            let mut distance: f64 = 1e-4;
            for &c in &corners {
                let d = sub(c, self.target);
                let (x, y, z) = (dot(d, r), dot(d, u), dot(d, f));
                // The corner's depth from the eye is distance + z.
                distance = distance.max(x.abs() / tx - z).max(y.abs() / ty - z);
            }
            self.distance = distance * 1.04;
            let (mut lo_s, mut hi_s) = ([f64::MAX; 2], [f64::MIN; 2]);
            for &c in &corners {
                let d = sub(c, self.target);
                let depth = self.distance + dot(d, f);
                let s = [dot(d, r) / (depth * tx), dot(d, u) / (depth * ty)];
                for k in 0..2 {
                    lo_s[k] = lo_s[k].min(s[k]);
                    hi_s[k] = hi_s[k].max(s[k]);
                }
            }
            let shift =
                [0.5 * (lo_s[0] + hi_s[0]) * tx * self.distance, 0.5 * (lo_s[1] + hi_s[1]) * ty * self.distance];
            self.target = [0, 1, 2].map(|k| self.target[k] + shift[0] * r[k] + shift[1] * u[k]);
        }
    }

    fn near_far(&self) -> (f64, f64) {
        (self.distance * 0.01, self.distance * 10.0)
    }

    /// View-projection matrix (wgpu clip space, depth 0..1).
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let (r, u, f) = self.basis();
        let e = self.eye();
        let (n, fa) = self.near_far();
        let t = 1.0 / (self.fov_y / 2.0).tan();
        let a = f64::from(aspect.max(1e-3));
        // Rows of view (camera looks down -z) times perspective, written out.
        let view = [
            [r[0], r[1], r[2], -dot(r, e)],
            [u[0], u[1], u[2], -dot(u, e)],
            [-f[0], -f[1], -f[2], dot(f, e)],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let proj = [
            [t / a, 0.0, 0.0, 0.0],
            [0.0, t, 0.0, 0.0],
            [0.0, 0.0, fa / (n - fa), n * fa / (n - fa)],
            [0.0, 0.0, -1.0, 0.0],
        ];
        let mut m = [[0.0f32; 4]; 4];
        for (col, m_col) in m.iter_mut().enumerate() {
            for (row, v) in m_col.iter_mut().enumerate() {
                *v = (0..4).map(|k| proj[row][k] * view[k][col]).sum::<f64>() as f32;
            }
        }
        m
    }

    /// The ray through a pixel (`x, y` from the top left of a `w x h` view): origin and unit
    /// direction.
    pub fn ray(&self, x: f32, y: f32, w: f32, h: f32) -> ([f64; 3], [f64; 3]) {
        let (r, u, f) = self.basis();
        let t = (self.fov_y / 2.0).tan();
        let sx = (2.0 * f64::from(x) / f64::from(w.max(1.0)) - 1.0) * t * f64::from(w / h.max(1.0));
        let sy = (1.0 - 2.0 * f64::from(y) / f64::from(h.max(1.0))) * t;
        (self.eye(), normalize([0, 1, 2].map(|k| f[k] + sx * r[k] + sy * u[k])))
    }

    /// Projects a world point to pixels (none behind the camera).
    pub fn project(&self, p: [f64; 3], w: f32, h: f32) -> Option<[f32; 2]> {
        let (r, u, f) = self.basis();
        let d = sub(p, self.eye());
        let z = dot(d, f);
        if z <= 0.0 {
            return None;
        }
        let t = (self.fov_y / 2.0).tan();
        let x = dot(d, r) / (z * t * f64::from(w / h.max(1.0)));
        let y = dot(d, u) / (z * t);
        Some([((x + 1.0) * 0.5 * f64::from(w)) as f32, ((1.0 - y) * 0.5 * f64::from(h)) as f32])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_through_a_projected_point_passes_through_it() {
        let cam = OrbitCamera { target: [0.01, 0.02, 0.0], yaw: 0.3, pitch: 0.2, distance: 0.2, fov_y: 0.8 };
        let p = [0.03, -0.01, 0.02];
        let [x, y] = cam.project(p, 640.0, 480.0).expect("in front");
        let (o, d) = cam.ray(x, y, 640.0, 480.0);
        let v = sub(p, o);
        let along = dot(v, d);
        let off = [0, 1, 2].map(|k| v[k] - along * d[k]);
        assert!(dot(off, off).sqrt() < 1e-6, "{off:?}");
        // And the matrix agrees with `project`.
        let m = cam.view_proj(640.0 / 480.0);
        let c: Vec<f64> =
            (0..4).map(|row| (0..3).map(|k| f64::from(m[k][row]) * p[k]).sum::<f64>() + f64::from(m[3][row])).collect();
        let (nx, ny) = (c[0] / c[3], c[1] / c[3]);
        assert!((((nx + 1.0) * 320.0) as f32 - x).abs() < 0.01 && (((1.0 - ny) * 240.0) as f32 - y).abs() < 0.01);
        assert!((0.0..=1.0).contains(&(c[2] / c[3])));
    }
}

#[cfg(test)]
mod framing_tests {
    use super::*;

    #[test]
    fn the_scale_bar_is_a_round_length_near_its_target() {
        use crate::app::view::scale_bar;
        // 3.7 points per mm: 120 points is 32.4 mm, so 20 mm (74 points).
        let (l, px) = scale_bar(3.7, 120.0);
        assert_eq!(l, 20.0);
        assert!((px - 74.0).abs() < 1e-9);
        // 1,000 points per m (a file in metres): 0.1 m.
        assert_eq!(scale_bar(1000.0, 120.0).0, 0.1);
        // 0.9 points per unit: 100 units.
        assert_eq!(scale_bar(0.9, 120.0).0, 100.0);
    }

    #[test]
    fn framing_facing_fits_the_box_corners_to_the_view() {
        for (lo, hi, aspect) in [
            ([-0.04, -0.025, -0.03], [0.04, 0.025, 0.03], 1.6f32),
            ([0.0, 0.0, 0.0], [0.07, 0.17, 0.11], 1.2),
            ([0.0, 0.0, 0.0], [0.05, 0.05, 0.01], 0.8),
        ] {
            let mut cam = OrbitCamera::default();
            cam.frame_facing(lo, hi, [0.0; 3], aspect);
            let (w, h) = (1000.0 * aspect, 1000.0);
            let (mut min, mut max) = ([f32::MAX; 2], [f32::MIN; 2]);
            for i in 0..8 {
                let c = [0, 1, 2].map(|j| if i & (1 << j) == 0 { lo[j] } else { hi[j] });
                let [x, y] = cam.project(c, w, h).expect("in front");
                min = [min[0].min(x), min[1].min(y)];
                max = [max[0].max(x), max[1].max(y)];
            }
            // In view, and filling it in one direction but for the margin.
            assert!(min[0] >= 0.0 && min[1] >= 0.0 && max[0] <= w && max[1] <= h, "{min:?}..{max:?} in {w} x {h}");
            let fill = ((max[0] - min[0]) / w).max((max[1] - min[1]) / h);
            assert!(fill > 0.9, "fills {fill} for {lo:?}..{hi:?}");
        }
    }
}
