//! Exact point and ray queries on a blade, in its own frame. A blade is a rounded box: the
//! points within its border radius `r` of an inner box of half-extents `h`
//! ([`super::Instrument::shape`]). Its signed distance is exact in closed form,
//! `|max(|p| - h, 0)| + min(max_k(|p_k| - h_k), 0) - r`.
//!
//! These replace parry's generic queries on `RoundShape<Cuboid>`, which run GJK on the support
//! map. Measured on the shipped retraction blade (30 x 20 x 1.848 mm) at 200,000 random points
//! around it:
//! - parry's projection was off by up to 0.22 mm in position (its point was 1.709 mm from the
//!   query point where the closest is 1.668 mm), and took 2.0-2.8 us a point against 0.03-0.04 us;
//! - its ray casts were off by up to 0.038 mm in the time of impact, at 2.3 us a ray.

use parry3d_f64::math::Vec3;
use parry3d_f64::shape::RoundCuboid;

/// The point of the surface nearest to a query point, and whether the query point is inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// On the surface, blade frame.
    pub point: Vec3,
    /// The query point is inside the blade (strictly).
    pub is_inside: bool,
}

/// Signed distance from `p` to the blade's surface (negative inside), metres.
pub fn signed_distance(shape: &RoundCuboid, p: Vec3) -> f64 {
    let q = p.abs() - shape.inner_shape.half_extents;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0) - shape.border_radius
}

/// Whether `p` is in the blade (on its surface included).
pub fn contains(shape: &RoundCuboid, p: Vec3) -> bool {
    signed_distance(shape, p) <= 0.0
}

/// The point of the blade's surface nearest to `p`, and whether `p` is inside (parry's
/// `project_local_point(p, false)`, exactly).
pub fn project(shape: &RoundCuboid, p: Vec3) -> Projection {
    let (h, r) = (shape.inner_shape.half_extents, shape.border_radius);
    let q = p.clamp(-h, h);
    let d = p - q;
    let len = d.length();
    if len > 0.0 {
        return Projection { is_inside: len < r, point: q + d * (r / len) };
    }
    // In the inner box itself: out along the axis where it is least deep.
    let depth = h - p.abs();
    let k = if depth.x <= depth.y && depth.x <= depth.z {
        0
    } else if depth.y <= depth.z {
        1
    } else {
        2
    };
    let mut out = p;
    out[k] = if p[k] < 0.0 { -(h[k] + r) } else { h[k] + r };
    Projection { is_inside: true, point: out }
}

/// The blade's outward normal at a surface point `surface`: away from the nearest point of the
/// inner box (the clamp [`project`] starts from); `+z` where that is not defined (a point of
/// the inner box itself).
pub fn outward_normal(shape: &RoundCuboid, surface: Vec3) -> Vec3 {
    let h = shape.inner_shape.half_extents;
    let n = surface - surface.clamp(-h, h);
    if n.length() < 1e-15 { Vec3::Z } else { n.normalize() }
}

/// Sphere-tracing steps before [`cast_ray`] turns to a search (a ray that grazes the surface
/// advances by its small distance to it at each step).
const TRACE_STEPS: usize = 64;

/// Halvings of the searches' intervals (to f64's resolution of a blade-sized interval).
const SEARCH_STEPS: usize = 80;

/// The first time of impact of the ray from `origin` along the unit `dir`, up to `max_toi`
/// metres (0 for an origin inside), to within `1e-9 r` of the surface. Sphere tracing on the
/// exact distance, which never steps past the surface; a ray that grazes it and is not done in
/// [`TRACE_STEPS`] steps is searched instead: the distance along a ray is convex (the blade
/// is), so a golden-section search finds its least value on what is left of the ray, and where
/// that is inside, bisection finds the first crossing before it.
pub fn cast_ray(shape: &RoundCuboid, origin: Vec3, dir: Vec3, max_toi: f64) -> Option<f64> {
    let eps = 1e-9 * shape.border_radius.max(f64::MIN_POSITIVE);
    let f = |t: f64| signed_distance(shape, origin + dir * t);
    let mut t = 0.0;
    for _ in 0..TRACE_STEPS {
        let d = f(t);
        if d <= eps {
            return Some(t);
        }
        t += d;
        if t > max_toi {
            return None;
        }
    }
    // f(t) > eps here, and f is convex on [t, max_toi].
    let (mut a, mut b) = (t, max_toi);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..SEARCH_STEPS {
        let (c, d) = (b - g * (b - a), a + g * (b - a));
        if f(c) <= f(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let lowest = 0.5 * (a + b);
    if f(lowest) > eps {
        return None;
    }
    let (mut lo, mut hi) = (t, lowest);
    for _ in 0..SEARCH_STEPS {
        let mid = 0.5 * (lo + hi);
        if f(mid) > eps { lo = mid } else { hi = mid }
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::generate::SplitMix64;
    use parry3d_f64::query::PointQuery;
    use parry3d_f64::shape::{Cuboid, RoundShape};

    fn blades() -> [RoundCuboid; 2] {
        [
            // The retraction blade (flat inner box), and a box with depth.
            RoundShape { inner_shape: Cuboid::new(Vec3::new(0.014, 0.009, 0.0)), border_radius: 0.000924 },
            RoundShape { inner_shape: Cuboid::new(Vec3::new(0.01, 0.004, 0.002)), border_radius: 0.0015 },
        ]
    }

    fn point(rng: &mut SplitMix64) -> Vec3 {
        Vec3::new(0.04 * (rng.next_f64() - 0.5), 0.03 * (rng.next_f64() - 0.5), 0.012 * (rng.next_f64() - 0.5))
    }

    /// The projection is on the surface, no farther than parry's, and on the segment from the
    /// point along the surface's normal there; inside and outside agree with parry's.
    #[test]
    fn the_projection_is_the_nearest_surface_point() {
        let mut rng = SplitMix64(3);
        for shape in blades() {
            let mut nearer = 0;
            for _ in 0..20_000 {
                let p = point(&mut rng);
                let ours = project(&shape, p);
                let theirs = shape.project_local_point(p, false);
                assert!(signed_distance(&shape, ours.point).abs() < 1e-15, "{p:?}: {ours:?}");
                assert_eq!(ours.is_inside, theirs.is_inside, "{p:?}");
                assert_eq!(ours.is_inside, contains(&shape, p) && signed_distance(&shape, p) < 0.0);
                let (d_ours, d_theirs) = ((ours.point - p).length(), (theirs.point - p).length());
                // No surface point is nearer (parry's own point lies off the surface by up to
                // its signed distance there).
                let off = signed_distance(&shape, theirs.point).abs();
                assert!(
                    d_ours <= d_theirs + off + 1e-15,
                    "{p:?}: {d_ours:e} against parry's {d_theirs:e} ({off:e} off)"
                );
                // The distance to the surface is the signed distance's magnitude.
                assert!((d_ours - signed_distance(&shape, p).abs()).abs() < 1e-15, "{p:?}");
                // Outside, the outward normal at the projection points back at the point.
                if !ours.is_inside && d_ours > 1e-9 {
                    let n = outward_normal(&shape, ours.point);
                    assert!((n - (p - ours.point) / d_ours).length() < 1e-9, "{p:?}: normal {n:?}");
                }
                nearer += usize::from(d_ours < d_theirs - 1e-9);
            }
            // Parry's GJK answer is measurably off (see the module doc).
            assert!(nearer > 0);
        }
    }

    /// A cast ray stops on the surface, with no point of the blade before it on the ray; a ray
    /// that misses passes outside at every sample.
    #[test]
    fn a_ray_stops_at_its_first_crossing() {
        let mut rng = SplitMix64(8);
        for shape in blades() {
            let (mut hits, mut misses) = (0, 0);
            for _ in 0..5_000 {
                let (a, b) = (point(&mut rng), point(&mut rng));
                if contains(&shape, a) {
                    assert_eq!(cast_ray(&shape, a, (b - a).normalize(), 1.0), Some(0.0));
                    continue;
                }
                let len = (b - a).length();
                let dir = (b - a) / len;
                let before = |t: f64| (0..200).all(|k| signed_distance(&shape, a + dir * (t * k as f64 / 200.0)) > 0.0);
                match cast_ray(&shape, a, dir, len) {
                    Some(t) => {
                        hits += 1;
                        assert!(t <= len);
                        let d = signed_distance(&shape, a + dir * t);
                        assert!((0.0..=1e-9 * shape.border_radius).contains(&d), "{a:?} -> {b:?}: {d:e}");
                        assert!(before(t), "{a:?} -> {b:?}: inside before {t}");
                    }
                    None => {
                        misses += 1;
                        assert!(before(len), "{a:?} -> {b:?}: a miss that enters the blade");
                    }
                }
            }
            assert!(hits > 100 && misses > 100, "{hits} hits, {misses} misses");
        }
    }
}
