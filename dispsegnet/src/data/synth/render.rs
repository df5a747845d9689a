//! Ray casting both views. Each pixel centre casts one ray; the nearest hit
//! gives depth, label and colour. Disparity is exact: d = f·B/Z at the hit.
//! A left pixel is non-occluded when the ray from the right camera to its
//! point meets nothing in front of it and lands inside the right image.

use rayon::prelude::*;

use super::geom::{Hit, V3};
use super::material::Rgb;
use super::noise::{perlin3, smoothstep, Footprint};
use super::scene::Scene;
use crate::data::labels::id;

const TILE: usize = 16;

/// Object lists per 16×16 tile of one view.
struct Tiles {
    nx: usize,
    lists: Vec<Vec<u32>>,
}

impl Tiles {
    fn build(scene: &Scene, view: usize) -> Tiles {
        let cam = &scene.cam;
        let nx = cam.width.div_ceil(TILE);
        let ny = cam.height.div_ceil(TILE);
        let mut lists = vec![Vec::new(); nx * ny];
        for (k, obj) in scene.objects.iter().enumerate() {
            let (lo, hi) = obj.shape.bounds();
            let mut any_front = false;
            let mut straddles = false;
            let (mut u0, mut u1, mut v0, mut v1) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            for c in 0..8 {
                let p = V3::new(
                    if c & 1 == 0 { lo.x } else { hi.x },
                    if c & 2 == 0 { lo.y } else { hi.y },
                    if c & 4 == 0 { lo.z } else { hi.z },
                );
                let (u, v, z) = cam.project(view, p);
                if z > 1e-2 {
                    any_front = true;
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    v0 = v0.min(v);
                    v1 = v1.max(v);
                } else {
                    straddles = true;
                }
            }
            if !any_front {
                continue;
            }
            let (tx0, tx1, ty0, ty1) = if straddles {
                (0, nx - 1, 0, ny - 1)
            } else {
                let m = 2.0;
                if u1 < -m || v1 < -m || u0 > cam.width as f64 + m || v0 > cam.height as f64 + m {
                    continue;
                }
                let cl = |x: f64, n: usize| ((x.max(0.0) as usize) / TILE).min(n - 1);
                (
                    cl(u0 - m, nx),
                    cl(u1 + m, nx),
                    cl(v0 - m, ny),
                    cl(v1 + m, ny),
                )
            };
            for ty in ty0..=ty1 {
                for tx in tx0..=tx1 {
                    lists[ty * nx + tx].push(k as u32);
                }
            }
        }
        Tiles { nx, lists }
    }

    #[inline]
    fn at(&self, u: usize, v: usize) -> &[u32] {
        &self.lists[(v / TILE) * self.nx + u / TILE]
    }
}

#[inline]
fn cast(scene: &Scene, list: &[u32], o: V3, d: V3, tmax: f64) -> Option<(Hit, usize)> {
    let mut best: Option<(Hit, usize)> = None;
    let mut tm = tmax;
    for &k in list {
        if let Some(h) = scene.objects[k as usize].shape.intersect(o, d, 1e-6, tm) {
            tm = h.t;
            best = Some((h, k as usize));
        }
    }
    best
}

fn sky(scene: &Scene, d: V3) -> Rgb {
    let dn = d.normalized();
    let e = (-dn.y).max(0.0);
    let t = smoothstep(0.0, 0.5, e);
    let (a, b) = (scene.sky_horizon, scene.sky_zenith);
    let c = [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ];
    let cl = perlin3(dn * 2.5, scene.sky_seed) + 0.5 * perlin3(dn * 5.0, scene.sky_seed ^ 1);
    let w = 0.55 * smoothstep(0.05, 0.5, cl);
    [
        c[0] + (0.95 - c[0]) * w,
        c[1] + (0.95 - c[1]) * w,
        c[2] + (0.96 - c[2]) * w,
    ]
}

fn shade(scene: &Scene, obj: usize, hit: &Hit, o: V3, d: V3) -> Rgb {
    let cam = &scene.cam;
    let p = o + d * hit.t;
    let n = hit.n;
    let mut nd = n.dot(d);
    let lim = 1e-3 * d.len();
    if nd.abs() < lim {
        nd = if nd < 0.0 { -lim } else { lim };
    }
    let du = cam.rot.apply(V3::new(1.0 / cam.f, 0.0, 0.0));
    let dv = cam.rot.apply(V3::new(0.0, 1.0 / cam.f, 0.0));
    let fx = (du - d * (n.dot(du) / nd)).len() * hit.t;
    let fy = (dv - d * (n.dot(dv) / nd)).len() * hit.t;
    let mat = &scene.materials[scene.objects[obj].mat];
    let c = mat.color(p, n, Footprint { x: fx, y: fy });
    let lit = scene.ambient + (1.0 - scene.ambient) * n.dot(scene.sun).max(0.0);
    [c[0] * lit, c[1] * lit, c[2] * lit]
}

#[inline]
fn to_u8(c: f64) -> u8 {
    (c * 255.0).round().clamp(0.0, 255.0) as u8
}

/// Both views of a scene with exact ground truth.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    /// Cityscapes label ids.
    pub labels_left: Vec<u8>,
    pub labels_right: Vec<u8>,
    /// Disparity of every left pixel that sees a surface (0: sky).
    pub disp_occ: Vec<f32>,
    /// Disparity of left pixels also visible in the right image (0 elsewhere).
    pub disp_noc: Vec<f32>,
    /// Objects seen nearer than `z_near` (their disparity would reach the
    /// maximum).
    pub too_near: Vec<usize>,
}

struct Row {
    left: Vec<u8>,
    right: Vec<u8>,
    ll: Vec<u8>,
    lr: Vec<u8>,
    occ: Vec<f32>,
    noc: Vec<f32>,
    near: Vec<usize>,
}

pub fn render(scene: &Scene, z_near: f64) -> Rendered {
    let cam = scene.cam;
    let (w, h) = (cam.width, cam.height);
    let tiles = [Tiles::build(scene, 0), Tiles::build(scene, 1)];
    let o = [cam.center(0), cam.center(1)];
    let fb = cam.f * cam.baseline;
    let rows: Vec<Row> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut r = Row {
                left: Vec::with_capacity(3 * w),
                right: Vec::with_capacity(3 * w),
                ll: Vec::with_capacity(w),
                lr: Vec::with_capacity(w),
                occ: vec![0.0; w],
                noc: vec![0.0; w],
                near: Vec::new(),
            };
            for view in 0..2 {
                for u in 0..w {
                    let d = cam.dir(u as f64, v as f64);
                    let hit = cast(scene, tiles[view].at(u, v), o[view], d, f64::INFINITY);
                    let (c, label) = match &hit {
                        None => (sky(scene, d), id::SKY),
                        Some((hh, k)) => {
                            if hh.t < z_near && !r.near.contains(k) {
                                r.near.push(*k);
                            }
                            (
                                shade(scene, *k, hh, o[view], d),
                                scene.materials[scene.objects[*k].mat].label,
                            )
                        }
                    };
                    let (img, lab) = if view == 0 {
                        (&mut r.left, &mut r.ll)
                    } else {
                        (&mut r.right, &mut r.lr)
                    };
                    img.extend(c.iter().map(|&x| to_u8(x)));
                    lab.push(label);
                    if view == 0 {
                        if let Some((hh, _)) = hit {
                            let disp = fb / hh.t;
                            r.occ[u] = disp as f32;
                            let p = o[0] + d * hh.t;
                            let (ur, _, zr) = cam.project(1, p);
                            if ur >= 0.0 && ur <= (w - 1) as f64 && zr > 0.0 {
                                let dr = (p - o[1]) * (1.0 / zr);
                                let list = tiles[1].at(ur.floor() as usize, v);
                                if cast(scene, list, o[1], dr, zr * (1.0 - 1e-7)).is_none() {
                                    r.noc[u] = disp as f32;
                                }
                            }
                        }
                    }
                }
            }
            r
        })
        .collect();
    let mut out = Rendered {
        left: Vec::with_capacity(3 * w * h),
        right: Vec::with_capacity(3 * w * h),
        labels_left: Vec::with_capacity(w * h),
        labels_right: Vec::with_capacity(w * h),
        disp_occ: Vec::with_capacity(w * h),
        disp_noc: Vec::with_capacity(w * h),
        too_near: Vec::new(),
    };
    for r in rows {
        out.left.extend(r.left);
        out.right.extend(r.right);
        out.labels_left.extend(r.ll);
        out.labels_right.extend(r.lr);
        out.disp_occ.extend(r.occ);
        out.disp_noc.extend(r.noc);
        for k in r.near {
            if !out.too_near.contains(&k) {
                out.too_near.push(k);
            }
        }
    }
    out.too_near.sort_unstable();
    out
}
