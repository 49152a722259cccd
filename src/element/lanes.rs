//! The element phase four elements at a time (METHOD 10).
//!
//! [`element_records`] gives, element for element and to the bit, what [`element_record`] gives:
//! the same record, the same warm-start quaternion and the same flags. Each arithmetic operation
//! of the scalar kernel is done once for four elements, one per lane, in the scalar kernel's
//! order (the products of nalgebra's 3x3 matrices sum `k = 0, 1, 2` in turn, and so do the lanes
//! here), with no fused multiply-add, so every lane rounds as the scalar code does. The compiler
//! turns the lane operations into SIMD instructions; on x86-64 with AVX2 (checked at run time)
//! four lanes are one instruction, elsewhere two (SSE2) or one.
//!
//! The rotation's Newton iterations run while any lane still iterates: a lane that has converged
//! keeps its quaternion, and a lane whose Hessian is not safely positive definite, whose step is
//! too long or that has not converged after the last iteration takes the scalar kernel's
//! fallback (the cold Jacobi SVD), element by element. A chunk's last elements, fewer than four,
//! go through [`element_record`] itself.

use std::ops::{Add, Div, Mul, Sub};

use super::record::{ElementFlags, ElementState, StiffnessCoef, element_record};
use super::rotation::{MAX_NEWTON, NEWTON_STOP, Quaternion, rotation_cold};

/// Elements per group.
pub const LANES: usize = 4;

/// One value of each of the group's elements.
#[derive(Clone, Copy)]
struct V([f64; LANES]);

/// One flag of each of the group's elements.
type Mask = [bool; LANES];

macro_rules! lane_op {
    ($trait:ident, $fn:ident, $op:tt) => {
        impl $trait for V {
            type Output = V;
            #[inline(always)]
            fn $fn(self, o: V) -> V {
                let mut v = self.0;
                for l in 0..LANES {
                    v[l] $op o.0[l];
                }
                V(v)
            }
        }
    };
}
lane_op!(Add, add, +=);
lane_op!(Sub, sub, -=);
lane_op!(Mul, mul, *=);
lane_op!(Div, div, /=);

impl V {
    #[inline(always)]
    fn splat(x: f64) -> V {
        V([x; LANES])
    }

    #[inline(always)]
    fn from_fn(f: impl Fn(usize) -> f64) -> V {
        let mut v = [0.0; LANES];
        for l in 0..LANES {
            v[l] = f(l);
        }
        V(v)
    }

    #[inline(always)]
    fn sqrt(self) -> V {
        let mut v = self.0;
        for l in 0..LANES {
            v[l] = v[l].sqrt();
        }
        V(v)
    }

    #[inline(always)]
    fn max_abs(self, x: V) -> V {
        let mut v = self.0;
        for l in 0..LANES {
            v[l] = v[l].max(x.0[l].abs());
        }
        V(v)
    }

    #[inline(always)]
    fn gt(self, o: V) -> Mask {
        let mut m = [false; LANES];
        for l in 0..LANES {
            m[l] = self.0[l] > o.0[l];
        }
        m
    }

    /// `mask ? a : b`, lane by lane.
    #[inline(always)]
    fn select(mask: Mask, a: V, b: V) -> V {
        let mut v = b.0;
        for l in 0..LANES {
            if mask[l] {
                v[l] = a.0[l];
            }
        }
        V(v)
    }
}

/// A 3x3 matrix of lanes, row-major: `m[i][j]`.
type M3 = [[V; 3]; 3];

/// `a^T b`, summed `k = 0, 1, 2` in turn as nalgebra's `Matrix3 * Matrix3` (`r.transpose() * f`).
#[inline(always)]
fn mul_tn(a: &M3, b: &M3) -> M3 {
    let e = |i: usize, j: usize| a[0][i] * b[0][j] + a[1][i] * b[1][j] + a[2][i] * b[2][j];
    [[e(0, 0), e(0, 1), e(0, 2)], [e(1, 0), e(1, 1), e(1, 2)], [e(2, 0), e(2, 1), e(2, 2)]]
}

/// `a b^T` in the same order (`f * r.transpose()`).
#[inline(always)]
fn mul_nt(a: &M3, b: &M3) -> M3 {
    let e = |i: usize, j: usize| a[i][0] * b[j][0] + a[i][1] * b[j][1] + a[i][2] * b[j][2];
    [[e(0, 0), e(0, 1), e(0, 2)], [e(1, 0), e(1, 1), e(1, 2)], [e(2, 0), e(2, 1), e(2, 2)]]
}

/// nalgebra's trace: summed from zero.
#[inline(always)]
fn trace(m: &M3) -> V {
    V::splat(0.0) + m[0][0] + m[1][1] + m[2][2]
}

/// [`super::rotation::quat_to_matrix`] on lanes.
#[inline(always)]
fn quat_to_matrix(q: &[V; 4]) -> M3 {
    let [w, x, y, z] = *q;
    let (one, two) = (V::splat(1.0), V::splat(2.0));
    [
        [one - two * (y * y + z * z), two * (x * y - w * z), two * (x * z + w * y)],
        [two * (x * y + w * z), one - two * (x * x + z * z), two * (y * z - w * x)],
        [two * (x * z - w * y), two * (y * z + w * x), one - two * (x * x + y * y)],
    ]
}

/// [`super::rotation::newton`] on lanes, at most `max_newton` iterations: the rotation, with
/// the quaternions updated in place; lanes that did not converge (they need the cold SVD) are
/// flagged in the returned mask (their rotation and quaternion are the caller's to set).
#[inline(always)]
fn rotation_warm(f: &M3, q: &mut [V; 4], max_newton: u32) -> (M3, Mask) {
    let mut r = quat_to_matrix(q);
    // nalgebra iterates a matrix column by column.
    let mut scale = V::splat(0.0);
    for j in 0..3 {
        for i in 0..3 {
            scale = scale.max_abs(f[i][j]);
        }
    }
    let floor = V::splat(1e-6) * scale;
    let (floor2, floor3) = (floor * floor, floor * floor * floor);
    let mut live: Mask = [true; LANES];
    let mut cold: Mask = [false; LANES];
    for _ in 1..=max_newton {
        if !live.contains(&true) {
            break;
        }
        let m = mul_tn(&r, f);
        let a = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]];
        let tr = trace(&m);
        let half = V::splat(0.5);
        let h00 = tr - m[0][0];
        let h11 = tr - m[1][1];
        let h22 = tr - m[2][2];
        let h01 = V::splat(-0.5) * (m[0][1] + m[1][0]);
        let h02 = V::splat(-0.5) * (m[0][2] + m[2][0]);
        let h12 = V::splat(-0.5) * (m[1][2] + m[2][1]);
        let c00 = h11 * h22 - h12 * h12;
        let c01 = h02 * h12 - h01 * h22;
        let c02 = h01 * h12 - h02 * h11;
        let c11 = h00 * h22 - h02 * h02;
        let c12 = h01 * h02 - h00 * h12;
        let c22 = h00 * h11 - h01 * h01;
        let det = h00 * c00 + h01 * c01 + h02 * c02;
        let (p0, p1, p2) = (h00.gt(floor), c22.gt(floor2), det.gt(floor3));
        let inv = V::splat(1.0) / det;
        let w = [
            (c00 * a[0] + c01 * a[1] + c02 * a[2]) * inv,
            (c01 * a[0] + c11 * a[1] + c12 * a[2]) * inv,
            (c02 * a[0] + c12 * a[1] + c22 * a[2]) * inv,
        ];
        let w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        for l in 0..LANES {
            let definite = p0[l] && p1[l] && p2[l];
            let short = w2.0[l].is_finite() && !(w2.0[l] > 1.0);
            if live[l] && !(definite && short) {
                live[l] = false;
                cold[l] = true;
            }
        }
        let (hx, hy, hz) = (half * w[0], half * w[1], half * w[2]);
        let [qw, qx, qy, qz] = *q;
        let n = [
            qw - qx * hx - qy * hy - qz * hz,
            qx + qw * hx + qy * hz - qz * hy,
            qy + qw * hy + qz * hx - qx * hz,
            qz + qw * hz + qx * hy - qy * hx,
        ];
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2] + n[3] * n[3]).sqrt();
        for c in 0..4 {
            q[c] = V::select(live, n[c] / len, q[c]);
        }
        r = quat_to_matrix(q);
        for l in 0..LANES {
            if live[l] && w2.0[l] <= NEWTON_STOP {
                live[l] = false;
            }
        }
    }
    for l in 0..LANES {
        cold[l] |= live[l];
    }
    (r, cold)
}

/// The element phase of four elements (see [`element_record`]); `x` the nodes' positions.
#[inline(always)]
fn record_group(
    x: &[[[f64; 3]; 4]; LANES],
    grads: &[[[f64; 3]; 4]; LANES],
    coef: &[StiffnessCoef; LANES],
    active: &[f64; LANES],
    frames: &mut [Quaternion; LANES],
    out: &mut [ElementState; LANES],
) -> (usize, usize) {
    let z = V::splat(0.0);
    let mut g = [[z; 3]; 4];
    let mut xa = [[z; 3]; 4];
    for a in 0..4 {
        for j in 0..3 {
            g[a][j] = V::from_fn(|l| grads[l][a][j]);
            xa[a][j] = V::from_fn(|l| x[l][a][j]);
        }
    }
    // F = sum_a x_a g_a^T, summed from zero in node order as `deformation_gradient`.
    let mut f: M3 = [[z; 3]; 3];
    for a in 0..4 {
        for i in 0..3 {
            for j in 0..3 {
                f[i][j] = f[i][j] + xa[a][i] * g[a][j];
            }
        }
    }
    // nalgebra's 3x3 determinant.
    let det = {
        let minor_12_23 = f[1][1] * f[2][2] - f[2][1] * f[1][2];
        let minor_11_23 = f[1][0] * f[2][2] - f[2][0] * f[1][2];
        let minor_11_22 = f[1][0] * f[2][1] - f[2][0] * f[1][1];
        f[0][0] * minor_12_23 - f[0][1] * minor_11_23 + f[0][2] * minor_11_22
    };
    let mut q = [z; 4];
    for c in 0..4 {
        q[c] = V::from_fn(|l| frames[l][c]);
    }
    let (mut r, cold) = rotation_warm(&f, &mut q, MAX_NEWTON);
    for l in 0..LANES {
        if cold[l] {
            let fl = nalgebra::Matrix3::from_fn(|i, j| f[i][j].0[l]);
            let (rl, ql) = rotation_cold(&fl);
            for i in 0..3 {
                for j in 0..3 {
                    r[i][j].0[l] = rl[(i, j)];
                }
            }
            for c in 0..4 {
                q[c].0[l] = ql[c];
            }
        }
    }
    // h_a = R g_a, and S = V R sigma R^T as `rotated_stress`.
    let mut h = [[z; 3]; 4];
    for a in 0..4 {
        for i in 0..3 {
            h[a][i] = r[i][0] * g[a][0] + r[i][1] * g[a][1] + r[i][2] * g[a][2];
        }
    }
    let frt = mul_nt(&f, &r);
    let tr = trace(&frt) - V::splat(3.0);
    let vl = V::from_fn(|l| coef[l].vl);
    let vm = V::from_fn(|l| coef[l].vm);
    let (one, two, half) = (V::splat(1.0), V::splat(2.0), V::splat(0.5));
    let sym = |i: usize, j: usize| half * (frt[i][j] + frt[j][i]);
    let s = [
        two * vm * (sym(0, 0) - one) + vl * tr,
        two * vm * (sym(1, 1) - one) + vl * tr,
        two * vm * (sym(2, 2) - one) + vl * tr,
        two * vm * sym(0, 1),
        two * vm * sym(0, 2),
        two * vm * sym(1, 2),
    ];
    let mut counts = (0, 0);
    for l in 0..LANES {
        frames[l] = [q[0].0[l], q[1].0[l], q[2].0[l], q[3].0[l]];
        let mut rec = ElementState { w: active[l], pad: 0.0, ..ElementState::default() };
        for a in 0..4 {
            for i in 0..3 {
                rec.h[a][i] = h[a][i].0[l];
            }
        }
        for k in 0..6 {
            rec.s[k] = s[k].0[l];
        }
        let finite = det.0[l].is_finite() && rec.s.iter().all(|v| v.is_finite());
        let flags = ElementFlags { inverted: det.0[l] <= 0.0, non_finite: !finite };
        out[l] = rec;
        counts.0 += usize::from(flags.inverted);
        counts.1 += usize::from(flags.non_finite);
    }
    counts
}

/// What the element phase reads for a run of elements: the positions of every node (3 per
/// node) and, one entry per element of the run, its nodes, shape-function gradients, stiffness
/// constants and mask value.
#[derive(Clone, Copy, Debug)]
pub struct ElementInputs<'a> {
    /// Every node's position, 3 per node.
    pub x: &'a [f64],
    /// The run's tetrahedra.
    pub tets: &'a [[u32; 4]],
    /// Their shape-function gradients.
    pub grads: &'a [[[f64; 3]; 4]],
    /// Their stiffness constants.
    pub coef: &'a [StiffnessCoef],
    /// Their mask values.
    pub active: &'a [f64],
}

/// The element phase over a run of elements: `out[e]` and `frames[e]` as
/// [`element_record`]`(x of tets[e], grads[e], coef[e], active[e], frames[e])` leaves them, to
/// the bit (`frames` and `out` one entry per element of the run). Returns the counts of
/// inverted and of non-finite elements.
pub fn element_records(
    inputs: ElementInputs<'_>,
    frames: &mut [Quaternion],
    out: &mut [ElementState],
) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2, checked just above.
        return unsafe { records_avx2(inputs, frames, out) };
    }
    records_portable(inputs, frames, out)
}

/// [`element_records`] compiled for the baseline of the target (SSE2 on x86-64).
pub(crate) fn records_portable(
    inputs: ElementInputs<'_>,
    frames: &mut [Quaternion],
    out: &mut [ElementState],
) -> (usize, usize) {
    records(inputs, frames, out)
}

/// [`element_records`] compiled with AVX2 (four lanes in one instruction; no FMA, so the same
/// bits). Callable only where the CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) fn records_avx2(
    inputs: ElementInputs<'_>,
    frames: &mut [Quaternion],
    out: &mut [ElementState],
) -> (usize, usize) {
    records(inputs, frames, out)
}

#[inline(always)]
fn records(inputs: ElementInputs<'_>, frames: &mut [Quaternion], out: &mut [ElementState]) -> (usize, usize) {
    let ElementInputs { x, tets, grads, coef, active } = inputs;
    let n = tets.len();
    assert!(
        grads.len() == n && coef.len() == n && active.len() == n && frames.len() == n && out.len() == n,
        "one entry per element in every slice"
    );
    let node = |v: u32| {
        let k = 3 * v as usize;
        [x[k], x[k + 1], x[k + 2]]
    };
    let mut counts = (0, 0);
    let (t4, t_rest) = tets.as_chunks::<LANES>();
    let (g4, g_rest) = grads.as_chunks::<LANES>();
    let (c4, c_rest) = coef.as_chunks::<LANES>();
    let (a4, a_rest) = active.as_chunks::<LANES>();
    let (f4, f_rest) = frames.as_chunks_mut::<LANES>();
    let (o4, o_rest) = out.as_chunks_mut::<LANES>();
    let groups = t4.iter().zip(g4).zip(c4).zip(a4).zip(f4).zip(o4);
    for (((((t, g), c), a), f), o) in groups {
        let mut xe = [[[0.0; 3]; 4]; LANES];
        for l in 0..LANES {
            for k in 0..4 {
                xe[l][k] = node(t[l][k]);
            }
        }
        let (i, b) = record_group(&xe, g, c, a, f, o);
        counts.0 += i;
        counts.1 += b;
    }
    let rest = t_rest.iter().zip(g_rest).zip(c_rest).zip(a_rest).zip(f_rest).zip(o_rest);
    for (((((t, g), c), &a), f), o) in rest {
        let (rec, flags) = element_record(&t.map(node), g, c, a, f);
        *o = rec;
        counts.0 += usize::from(flags.inverted);
        counts.1 += usize::from(flags.non_finite);
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::element::rotation::{NewtonEnd, newton};
    use crate::element::{PAIRS, rest_element};
    use crate::mesh::generate::SplitMix64;

    /// A run of elements, each with nodes of its own.
    struct Cases {
        x: Vec<f64>,
        tets: Vec<[u32; 4]>,
        grads: Vec<[[f64; 3]; 4]>,
        coef: Vec<StiffnessCoef>,
        active: Vec<f64>,
        frames: Vec<Quaternion>,
    }

    /// A kernel over a run of elements, with the arguments of [`element_records`].
    type Kernel = fn(ElementInputs<'_>, &mut [Quaternion], &mut [ElementState]) -> (usize, usize);

    /// Elements of every kind the scalar kernel branches on: near rest, stretched, rotated far
    /// from their warm start, inverted, flat, collapsed to a point, and not finite.
    fn cases(n: usize) -> Cases {
        let mut rng = SplitMix64(17);
        let mut c = Cases {
            x: Vec::new(),
            tets: Vec::new(),
            grads: Vec::new(),
            coef: Vec::new(),
            active: Vec::new(),
            frames: Vec::new(),
        };
        let rest = [[0.0, 0.0, 0.0], [1.0, 0.1, 0.0], [0.2, 1.1, 0.1], [0.1, 0.2, 0.9]];
        let re = rest_element(rest).expect("regular");
        for e in 0..n {
            let kind = e % 9;
            let noise = [0.0, 0.01, 0.3, 0.05, 0.05, 0.05, 0.0, 0.02, 0.0][kind];
            let mut p = rest.map(|v| v.map(|c| 1.1 * c + noise * (rng.next_f64() - 0.5)));
            match kind {
                3 => p[3] = [0.1, 0.2, -0.9],                              // inverted
                4 => p[3] = [0.6, 0.6, 0.05],                              // nearly flat
                5 => p[3] = [0.5 * p[1][0], 0.5 * p[1][1], 0.5 * p[1][2]], // collinear-ish
                6 => p = [[0.3, 0.3, 0.3]; 4],                             // collapsed: F = 0
                8 if e % 18 == 8 => p[2][1] = f64::NAN,                    // not finite
                _ => {}
            }
            // Rotate some elements far from their warm start.
            if kind == 7 {
                p = p.map(|v| [v[1], -v[0], v[2]]);
            }
            let base = (c.x.len() / 3) as u32;
            c.x.extend(p.iter().flatten());
            c.tets.push([base, base + 1, base + 2, base + 3]);
            c.grads.push(re.grads);
            let (lambda, mu) = (300.0 + rng.next_f64(), 200.0);
            let g = &re.grads;
            c.coef.push(StiffnessCoef {
                vl: re.volume * lambda,
                vm: re.volume * mu,
                gg: PAIRS.map(|(a, b)| re.volume * mu * (g[a][0] * g[b][0] + g[a][1] * g[b][1] + g[a][2] * g[b][2])),
            });
            c.active.push(if e % 5 == 4 { 0.0 } else { 1.0 });
            let t = 0.02 * rng.next_f64();
            // Kind 0 starts at its answer (F = 1.1 I, the identity): one Newton iteration.
            c.frames.push(match kind {
                0 => [1.0, 0.0, 0.0, 0.0],
                2 => [0.0, 1.0, 0.0, 0.0],
                _ => [(1.0 - t * t).sqrt(), t, 0.0, 0.0],
            });
        }
        c
    }

    fn element_x(c: &Cases, e: usize) -> [[f64; 3]; 4] {
        c.tets[e].map(|v| [c.x[3 * v as usize], c.x[3 * v as usize + 1], c.x[3 * v as usize + 2]])
    }

    /// The bits of a value, every NaN as one (Rust does not fix a NaN's sign or payload, and
    /// the lanes may add a NaN's operands the other way round).
    fn bit(v: f64) -> u64 {
        if v.is_nan() { f64::NAN.to_bits() } else { v.to_bits() }
    }

    fn bits(r: &[ElementState]) -> Vec<u64> {
        r.iter().flat_map(|s| s.h.iter().flatten().chain(&s.s).chain([&s.w]).map(|&v| bit(v))).collect()
    }

    fn frame_bits(f: &[Quaternion]) -> Vec<u64> {
        f.iter().flatten().map(|&v| bit(v)).collect()
    }

    #[test]
    fn four_lanes_give_the_scalar_kernels_bits_for_every_kind_of_element() {
        // 103 elements: 25 groups of four and a remainder of three.
        let c = cases(103);
        let mut frames = c.frames.clone();
        let mut counts = (0, 0);
        let want: Vec<ElementState> = (0..c.tets.len())
            .map(|e| {
                let (rec, flags) =
                    element_record(&element_x(&c, e), &c.grads[e], &c.coef[e], c.active[e], &mut frames[e]);
                counts.0 += usize::from(flags.inverted);
                counts.1 += usize::from(flags.non_finite);
                rec
            })
            .collect();
        assert!(counts.0 > 0 && counts.1 > 0, "the cases hold inverted and non-finite elements");
        let mut runs: Vec<(&str, Kernel)> = vec![("portable", records_portable), ("dispatched", element_records)];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            runs.push(("avx2", |i, f, o| unsafe { records_avx2(i, f, o) }));
        }
        for (name, run) in runs {
            let mut got_frames = c.frames.clone();
            let mut got = vec![ElementState::default(); c.tets.len()];
            let inputs = ElementInputs { x: &c.x, tets: &c.tets, grads: &c.grads, coef: &c.coef, active: &c.active };
            let got_counts = run(inputs, &mut got_frames, &mut got);
            assert_eq!(got_counts, counts, "{name}: counts");
            assert_eq!(bits(&got), bits(&want), "{name}: records");
            assert_eq!(frame_bits(&got_frames), frame_bits(&frames), "{name}: warm starts");
        }
    }

    #[test]
    fn the_cases_reach_every_way_the_newton_iterations_end() {
        // Converged at the first iteration, at a later one, not positive definite, a step too
        // long (the last two fall back to the SVD).
        let mut c = cases(103);
        let mut ends = std::collections::BTreeMap::new();
        for e in 0..c.tets.len() {
            let f = crate::element::deformation_gradient(&element_x(&c, e), &c.grads[e]);
            let end = match newton(&f, &mut c.frames[e], MAX_NEWTON).1 {
                NewtonEnd::Converged(1) => "first",
                NewtonEnd::Converged(_) => "later",
                other => {
                    if other == NewtonEnd::NotDefinite {
                        "not definite"
                    } else {
                        "too long"
                    }
                }
            };
            *ends.entry(end).or_insert(0) += 1;
        }
        assert_eq!(ends.len(), 4, "{ends:?}");
    }

    #[test]
    fn newton_on_lanes_stops_as_the_scalar_iterations_at_every_cap() {
        // With a cap below the iterations some elements need, those run out (the fallback the
        // natural cap never reaches); at every cap, lanes that converge at different
        // iterations share groups, and each lane keeps the scalar iterations' rotation and
        // quaternion to the bit, or falls back exactly where they do.
        let c = cases(103);
        for cap in 1..=MAX_NEWTON {
            let (mut exhausted, mut mixed) = (0, 0);
            for g in 0..c.tets.len() / LANES {
                let fs: [nalgebra::Matrix3<f64>; LANES] = std::array::from_fn(|l| {
                    crate::element::deformation_gradient(&element_x(&c, LANES * g + l), &c.grads[LANES * g + l])
                });
                let f: M3 = std::array::from_fn(|i| std::array::from_fn(|j| V::from_fn(|l| fs[l][(i, j)])));
                let mut q: [V; 4] = std::array::from_fn(|k| V::from_fn(|l| c.frames[LANES * g + l][k]));
                let (r, cold) = rotation_warm(&f, &mut q, cap);
                let mut converged_at = std::collections::BTreeSet::new();
                for l in 0..LANES {
                    let mut ql = c.frames[LANES * g + l];
                    let (rl, end) = newton(&fs[l], &mut ql, cap);
                    assert_eq!(
                        cold[l],
                        !matches!(end, NewtonEnd::Converged(_)),
                        "cap {cap}, group {g}, lane {l}: {end:?}"
                    );
                    match end {
                        NewtonEnd::Converged(it) => {
                            converged_at.insert(it);
                            for i in 0..3 {
                                for j in 0..3 {
                                    assert_eq!(bit(r[i][j].0[l]), bit(rl[(i, j)]), "cap {cap}, group {g}, lane {l}");
                                }
                            }
                            for k in 0..4 {
                                assert_eq!(bit(q[k].0[l]), bit(ql[k]), "cap {cap}, group {g}, lane {l}");
                            }
                        }
                        NewtonEnd::Exhausted => exhausted += 1,
                        _ => {}
                    }
                }
                mixed += usize::from(converged_at.len() > 1);
            }
            assert!(mixed > 0 || cap == 1, "cap {cap}: no group converges at two different iterations");
            assert!(exhausted > 0 || cap >= 4, "cap {cap}: no element ran out of iterations");
        }
    }
}
