//! Geometry: vectors, primitives and ray intersection. World axes follow the
//! camera: X right, Y down, Z forward.

use std::ops::{Add, Mul, Neg, Sub};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct V3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl V3 {
    pub const fn new(x: f64, y: f64, z: f64) -> V3 {
        V3 { x, y, z }
    }
    #[inline]
    pub fn dot(self, o: V3) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline]
    pub fn len(self) -> f64 {
        self.dot(self).sqrt()
    }
    #[inline]
    pub fn normalized(self) -> V3 {
        let l = self.len();
        if l > 0.0 {
            self * (1.0 / l)
        } else {
            self
        }
    }
    #[inline]
    pub fn div_elem(self, o: V3) -> V3 {
        V3::new(self.x / o.x, self.y / o.y, self.z / o.z)
    }
    #[inline]
    pub fn min(self, o: V3) -> V3 {
        V3::new(self.x.min(o.x), self.y.min(o.y), self.z.min(o.z))
    }
    #[inline]
    pub fn max(self, o: V3) -> V3 {
        V3::new(self.x.max(o.x), self.y.max(o.y), self.z.max(o.z))
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        V3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        V3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Mul<f64> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f64) -> V3 {
        V3::new(self.x * s, self.y * s, self.z * s)
    }
}
impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        V3::new(-self.x, -self.y, -self.z)
    }
}

/// A 3×3 rotation, rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mat3(pub [[f64; 3]; 3]);

impl Mat3 {
    /// Yaw about Y (positive turns the camera to the right), then pitch about
    /// X (positive looks down).
    pub fn yaw_pitch(yaw: f64, pitch: f64) -> Mat3 {
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        // R = Ry(yaw) · Rx(pitch); camera → world.
        let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
        let rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]];
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| ry[i][k] * rx[k][j]).sum();
            }
        }
        Mat3(m)
    }
    #[inline]
    pub fn apply(&self, v: V3) -> V3 {
        let m = &self.0;
        V3::new(
            m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z,
            m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z,
        )
    }
    #[inline]
    pub fn apply_t(&self, v: V3) -> V3 {
        let m = &self.0;
        V3::new(
            m[0][0] * v.x + m[1][0] * v.y + m[2][0] * v.z,
            m[0][1] * v.x + m[1][1] * v.y + m[2][1] * v.z,
            m[0][2] * v.x + m[1][2] * v.y + m[2][2] * v.z,
        )
    }
}

/// Scene primitives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Axis-aligned box.
    Aabb { lo: V3, hi: V3 },
    /// Vertical cylinder (axis along Y) between `y0` (top) and `y1` (bottom),
    /// with a top cap.
    Cyl {
        cx: f64,
        cz: f64,
        r: f64,
        y0: f64,
        y1: f64,
    },
    /// Axis-aligned ellipsoid.
    Ellipsoid { c: V3, r: V3 },
    /// Horizontal rectangle at height `y`, seen from above (normal −Y).
    Ground {
        y: f64,
        x0: f64,
        x1: f64,
        z0: f64,
        z1: f64,
    },
}

/// Nearest intersection: parameter t (the camera depth for camera rays) and
/// the outward unit normal.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t: f64,
    pub n: V3,
}

impl Shape {
    /// The world-space bounding box.
    pub fn bounds(&self) -> (V3, V3) {
        match *self {
            Shape::Aabb { lo, hi } => (lo, hi),
            Shape::Cyl { cx, cz, r, y0, y1 } => {
                (V3::new(cx - r, y0, cz - r), V3::new(cx + r, y1, cz + r))
            }
            Shape::Ellipsoid { c, r } => (c - r, c + r),
            Shape::Ground { y, x0, x1, z0, z1 } => (V3::new(x0, y, z0), V3::new(x1, y, z1)),
        }
    }

    /// Nearest intersection with t in (tmin, tmax).
    #[inline]
    pub fn intersect(&self, o: V3, d: V3, tmin: f64, tmax: f64) -> Option<Hit> {
        match *self {
            Shape::Aabb { lo, hi } => {
                let mut tn = f64::NEG_INFINITY;
                let mut tf = f64::INFINITY;
                let mut axis = 0usize;
                let os = [o.x, o.y, o.z];
                let ds = [d.x, d.y, d.z];
                let los = [lo.x, lo.y, lo.z];
                let his = [hi.x, hi.y, hi.z];
                for a in 0..3 {
                    if ds[a] == 0.0 {
                        if os[a] < los[a] || os[a] > his[a] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ds[a];
                    let mut t0 = (los[a] - os[a]) * inv;
                    let mut t1 = (his[a] - os[a]) * inv;
                    if t0 > t1 {
                        std::mem::swap(&mut t0, &mut t1);
                    }
                    if t0 > tn {
                        tn = t0;
                        axis = a;
                    }
                    tf = tf.min(t1);
                    if tn > tf {
                        return None;
                    }
                }
                if tn <= tmin || tn >= tmax {
                    return None;
                }
                let mut n = [0.0; 3];
                n[axis] = if ds[axis] > 0.0 { -1.0 } else { 1.0 };
                Some(Hit {
                    t: tn,
                    n: V3::new(n[0], n[1], n[2]),
                })
            }
            Shape::Cyl { cx, cz, r, y0, y1 } => {
                let mut best: Option<Hit> = None;
                let (dx, dz) = (o.x - cx, o.z - cz);
                let a = d.x * d.x + d.z * d.z;
                if a > 1e-18 {
                    let b = 2.0 * (dx * d.x + dz * d.z);
                    let c = dx * dx + dz * dz - r * r;
                    let disc = b * b - 4.0 * a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / (2.0 * a);
                        if t > tmin && t < tmax {
                            let y = o.y + t * d.y;
                            if y >= y0 && y <= y1 {
                                best = Some(Hit {
                                    t,
                                    n: V3::new((dx + t * d.x) / r, 0.0, (dz + t * d.z) / r),
                                });
                            }
                        }
                    }
                }
                if d.y > 0.0 && o.y < y0 {
                    let t = (y0 - o.y) / d.y;
                    if t > tmin && t < tmax && best.is_none_or(|h| t < h.t) {
                        let (px, pz) = (dx + t * d.x, dz + t * d.z);
                        if px * px + pz * pz <= r * r {
                            best = Some(Hit {
                                t,
                                n: V3::new(0.0, -1.0, 0.0),
                            });
                        }
                    }
                }
                best
            }
            Shape::Ellipsoid { c, r } => {
                let oc = (o - c).div_elem(r);
                let dd = d.div_elem(r);
                let a = dd.dot(dd);
                let b = 2.0 * oc.dot(dd);
                let cc = oc.dot(oc) - 1.0;
                let disc = b * b - 4.0 * a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                if t <= tmin || t >= tmax {
                    return None;
                }
                let p = o + d * t - c;
                let n =
                    V3::new(p.x / (r.x * r.x), p.y / (r.y * r.y), p.z / (r.z * r.z)).normalized();
                Some(Hit { t, n })
            }
            Shape::Ground { y, x0, x1, z0, z1 } => {
                if d.y <= 0.0 || o.y >= y {
                    return None;
                }
                let t = (y - o.y) / d.y;
                if t <= tmin || t >= tmax {
                    return None;
                }
                let px = o.x + t * d.x;
                let pz = o.z + t * d.z;
                if px < x0 || px > x1 || pz < z0 || pz > z1 {
                    return None;
                }
                Some(Hit {
                    t,
                    n: V3::new(0.0, -1.0, 0.0),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_and_cylinder_hits() {
        let b = Shape::Aabb {
            lo: V3::new(-1.0, -1.0, 5.0),
            hi: V3::new(1.0, 1.0, 7.0),
        };
        let h = b
            .intersect(V3::new(0.0, 0.0, 0.0), V3::new(0.0, 0.0, 1.0), 1e-9, 1e9)
            .unwrap();
        assert!((h.t - 5.0).abs() < 1e-12);
        assert_eq!(h.n, V3::new(0.0, 0.0, -1.0));
        let c = Shape::Cyl {
            cx: 0.0,
            cz: 10.0,
            r: 0.5,
            y0: -3.0,
            y1: 2.0,
        };
        let h = c
            .intersect(V3::new(0.0, 0.0, 0.0), V3::new(0.0, 0.0, 1.0), 1e-9, 1e9)
            .unwrap();
        assert!((h.t - 9.5).abs() < 1e-12);
        let e = Shape::Ellipsoid {
            c: V3::new(0.0, 0.0, 10.0),
            r: V3::new(1.0, 2.0, 3.0),
        };
        let h = e
            .intersect(V3::new(0.0, 0.0, 0.0), V3::new(0.0, 0.0, 1.0), 1e-9, 1e9)
            .unwrap();
        assert!((h.t - 7.0).abs() < 1e-12);
        let g = Shape::Ground {
            y: 1.5,
            x0: -5.0,
            x1: 5.0,
            z0: 0.0,
            z1: 100.0,
        };
        let h = g
            .intersect(V3::new(0.0, 0.0, 0.0), V3::new(0.0, 0.1, 1.0), 1e-9, 1e9)
            .unwrap();
        assert!((h.t - 15.0).abs() < 1e-12);
        let r = Mat3::yaw_pitch(0.3, -0.1);
        let v = V3::new(0.3, -0.2, 1.0);
        let back = r.apply_t(r.apply(v));
        assert!((back - v).len() < 1e-12);
    }
}
