//! Random street scenes: a road with lane markings between raised
//! sidewalks, building facades, parked and moving cars, trucks and buses,
//! poles with signs and traffic lights, trees, hedges, grass, people, and sky
//! at infinity. Coordinates: X right, Y down, Z forward; the road surface is
//! the plane Y = camera height.

use super::geom::{Mat3, Shape, V3};
use super::material::{Line, Material, Patch, Pattern, Rgb, RoadMarks};
use super::SynthConfig;
use crate::data::labels::id;
use crate::data::rng::Rng;

/// A rectified pinhole pair: the right camera sits `baseline` metres along
/// the left camera's X axis; both share the orientation `rot`.
#[derive(Debug, Clone, Copy)]
pub struct Camera {
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    pub baseline: f64,
    pub width: usize,
    pub height: usize,
    /// Camera → world rotation.
    pub rot: Mat3,
    /// Left camera centre (world).
    pub origin: V3,
}

impl Camera {
    /// Camera centre of view 0 (left) or 1 (right).
    #[inline]
    pub fn center(&self, view: usize) -> V3 {
        if view == 0 {
            self.origin
        } else {
            self.origin + self.rot.apply(V3::new(self.baseline, 0.0, 0.0))
        }
    }

    /// World direction of pixel (u, v) (pixel centres at integers), scaled so
    /// that the ray parameter is the camera depth Z.
    #[inline]
    pub fn dir(&self, u: f64, v: f64) -> V3 {
        self.rot
            .apply(V3::new((u - self.cx) / self.f, (v - self.cy) / self.f, 1.0))
    }

    /// Pixel coordinates and depth of a world point in a view.
    #[inline]
    pub fn project(&self, view: usize, p: V3) -> (f64, f64, f64) {
        let q = self.rot.apply_t(p - self.center(view));
        (
            self.f * q.x / q.z + self.cx,
            self.f * q.y / q.z + self.cy,
            q.z,
        )
    }
}

#[derive(Debug, Clone)]
pub struct Object {
    pub shape: Shape,
    pub mat: usize,
    /// Whether the near-range check may drop it (everything but the road).
    pub removable: bool,
}

#[derive(Debug, Clone)]
pub struct Scene {
    pub cam: Camera,
    pub objects: Vec<Object>,
    pub materials: Vec<Material>,
    /// Unit vector towards the sun.
    pub sun: V3,
    pub sky_horizon: Rgb,
    pub sky_zenith: Rgb,
    pub sky_seed: u32,
    pub ambient: f64,
}

macro_rules! mat {
    ($b:expr, $m:expr) => {{
        let m = $m;
        $b.mat(m)
    }};
}

struct Builder<'a> {
    rng: &'a mut Rng,
    objects: Vec<Object>,
    materials: Vec<Material>,
}

impl Builder<'_> {
    fn seed(&mut self) -> u32 {
        (self.rng.next_u64() >> 32) as u32
    }
    fn mat(&mut self, m: Material) -> usize {
        self.materials.push(m);
        self.materials.len() - 1
    }
    fn add(&mut self, shape: Shape, mat: usize) {
        self.objects.push(Object {
            shape,
            mat,
            removable: true,
        });
    }
    fn aabb(&mut self, lo: V3, hi: V3, mat: usize) {
        self.add(
            Shape::Aabb {
                lo: lo.min(hi),
                hi: lo.max(hi),
            },
            mat,
        );
    }
    fn jitter(&mut self, c: Rgb, amount: f64) -> Rgb {
        let s = 1.0 + self.rng.range(-amount, amount);
        [
            (c[0] * s * (1.0 + self.rng.range(-0.5, 0.5) * amount)).clamp(0.0, 1.0),
            (c[1] * s * (1.0 + self.rng.range(-0.5, 0.5) * amount)).clamp(0.0, 1.0),
            (c[2] * s * (1.0 + self.rng.range(-0.5, 0.5) * amount)).clamp(0.0, 1.0),
        ]
    }
    fn pick<T: Copy>(&mut self, v: &[T]) -> T {
        v[self.rng.below(v.len())]
    }

    /// A car, truck or bus with its rear at `z0`, centred on `xc`.
    fn vehicle(&mut self, kind: u8, xc: f64, z0: f64, ground: f64) -> f64 {
        let paints: [Rgb; 9] = [
            [0.75, 0.1, 0.08],
            [0.08, 0.15, 0.45],
            [0.85, 0.85, 0.85],
            [0.1, 0.1, 0.1],
            [0.45, 0.47, 0.5],
            [0.65, 0.66, 0.68],
            [0.2, 0.35, 0.2],
            [0.85, 0.75, 0.2],
            [0.35, 0.2, 0.12],
        ];
        let paint = {
            let p = self.pick(&paints);
            self.jitter(p, 0.1)
        };
        let s = self.seed();
        let tyre = mat!(
            self,
            Material::plain(kind, [0.06, 0.06, 0.06], 0.15, 0.3, s)
        );
        match kind {
            id::CAR => {
                let (len, w, hgt) = (
                    self.rng.range(3.8, 4.9),
                    self.rng.range(1.65, 1.9),
                    self.rng.range(1.35, 1.65),
                );
                let clear = 0.22;
                let body_top = ground - self.rng.range(0.85, 1.0);
                let s = self.seed();
                let body = mat!(
                    self,
                    Material {
                        label: kind,
                        base: paint,
                        contrast: 0.03,
                        tint: 0.0,
                        scale: 1.0,
                        octaves: 6,
                        seed: s,
                        pattern: Pattern::CarPaint {
                            ground_y: ground,
                            xc,
                            half_w: 0.5 * w,
                            hl_h: ground - body_top - 0.12,
                        },
                    }
                );
                let s = self.seed();
                let glass = mat!(
                    self,
                    Material {
                        label: kind,
                        base: [0.07, 0.08, 0.1],
                        contrast: 0.05,
                        tint: 0.0,
                        scale: 1.0,
                        octaves: 4,
                        seed: s,
                        pattern: Pattern::Glass { roof: paint },
                    }
                );
                self.aabb(
                    V3::new(xc - 0.5 * w, ground - clear, z0),
                    V3::new(xc + 0.5 * w, body_top, z0 + len),
                    body,
                );
                let (c0, c1) = (self.rng.range(0.15, 0.3), self.rng.range(0.6, 0.8));
                self.aabb(
                    V3::new(xc - 0.5 * w + 0.12, body_top, z0 + c0 * len),
                    V3::new(xc + 0.5 * w - 0.12, ground - hgt, z0 + c1 * len),
                    glass,
                );
                for zc in [z0 + 0.75, z0 + len - 0.8] {
                    for sx in [-1.0, 1.0] {
                        let x_out = xc + sx * (0.5 * w - 0.03);
                        self.aabb(
                            V3::new(x_out, ground, zc - 0.32),
                            V3::new(x_out - sx * 0.22, ground - 0.62, zc + 0.32),
                            tyre,
                        );
                    }
                }
                len
            }
            id::TRUCK => {
                let (len, w) = (self.rng.range(6.5, 10.0), self.rng.range(2.3, 2.55));
                let hgt = self.rng.range(3.0, 3.9);
                let cargo_c = {
                    let c = self.pick(&[
                        [0.9, 0.9, 0.88],
                        [0.7, 0.15, 0.1],
                        [0.2, 0.3, 0.55],
                        [0.55, 0.55, 0.5],
                    ]);
                    self.jitter(c, 0.1)
                };
                let s = self.seed();
                let cargo = mat!(self, Material::plain(kind, cargo_c, 0.12, 3.0, s));
                let s = self.seed();
                let cab = mat!(
                    self,
                    Material {
                        label: kind,
                        base: paint,
                        contrast: 0.04,
                        tint: 0.0,
                        scale: 1.0,
                        octaves: 6,
                        seed: s,
                        pattern: Pattern::CarPaint {
                            ground_y: ground,
                            xc,
                            half_w: 0.5 * w,
                            hl_h: 1.3,
                        },
                    }
                );
                let cab_len = 2.2;
                self.aabb(
                    V3::new(xc - 0.5 * w, ground - 0.5, z0),
                    V3::new(xc + 0.5 * w, ground - hgt, z0 + len - cab_len),
                    cargo,
                );
                self.aabb(
                    V3::new(xc - 0.5 * w + 0.05, ground - 0.45, z0 + len - cab_len),
                    V3::new(xc + 0.5 * w - 0.05, ground - 2.8, z0 + len),
                    cab,
                );
                for zc in [z0 + 1.0, z0 + 2.2, z0 + len - 1.2] {
                    for sx in [-1.0, 1.0] {
                        let x_out = xc + sx * (0.5 * w - 0.05);
                        self.aabb(
                            V3::new(x_out, ground, zc - 0.5),
                            V3::new(x_out - sx * 0.35, ground - 1.0, zc + 0.5),
                            tyre,
                        );
                    }
                }
                len
            }
            _ => {
                let (len, w, hgt) = (self.rng.range(10.5, 13.0), 2.5, self.rng.range(3.0, 3.3));
                let bus_c = {
                    let c = self.pick(&[
                        [0.85, 0.75, 0.15],
                        [0.8, 0.15, 0.1],
                        [0.15, 0.45, 0.25],
                        [0.9, 0.9, 0.9],
                    ]);
                    self.jitter(c, 0.08)
                };
                let s = self.seed();
                let body = mat!(
                    self,
                    Material {
                        label: kind,
                        base: bus_c,
                        contrast: 0.05,
                        tint: 0.0,
                        scale: 2.0,
                        octaves: 6,
                        seed: s,
                        pattern: Pattern::BusBody {
                            ground_y: ground,
                            win_h0: 1.25,
                            win_h1: hgt - 0.45,
                            glass: [0.1, 0.12, 0.15],
                        },
                    }
                );
                self.aabb(
                    V3::new(xc - 0.5 * w, ground - 0.3, z0),
                    V3::new(xc + 0.5 * w, ground - hgt, z0 + len),
                    body,
                );
                for zc in [z0 + 2.5, z0 + len - 2.5] {
                    for sx in [-1.0, 1.0] {
                        let x_out = xc + sx * (0.5 * w - 0.05);
                        self.aabb(
                            V3::new(x_out, ground, zc - 0.5),
                            V3::new(x_out - sx * 0.35, ground - 1.0, zc + 0.5),
                            tyre,
                        );
                    }
                }
                len
            }
        }
    }
}

/// Builds a random scene for `cfg`. `z_near` is the smallest depth allowed
/// (so that no disparity reaches `max_disp`).
pub fn build(cfg: &SynthConfig, rng: &mut Rng) -> Scene {
    let (w, h) = (cfg.width, cfg.height);
    let f = cfg.focal();
    let z_near = cfg.z_near();
    let yaw = rng.range(-0.09, 0.09);
    let pitch = rng.range(-0.025, 0.035);
    let rot = Mat3::yaw_pitch(yaw, pitch);
    let cx = (w as f64 - 1.0) * 0.5;
    // Principal point at the image centre (the horizon moves with the pitch).
    let cy = (h as f64 - 1.0) * 0.5;

    // Street cross-section.
    let lanes = 2 + rng.below(3);
    let lane_w = rng.range(3.0, 3.6);
    let road_half = 0.5 * lanes as f64 * lane_w;
    let cam_lane = rng.below(lanes);
    let cam_x = -road_half + lane_w * (cam_lane as f64 + 0.5) + rng.range(-0.4, 0.4);
    let curb = rng.range(0.1, 0.18);
    // Camera height: the bottom row must not see the road nearer than z_near.
    let bottom = rot.apply(V3::new(0.0, (h as f64 - cy) / f, 1.0));
    let h_needed = z_near * 1.08 * bottom.y.max(0.0) + curb + 0.05;
    let cam_h = rng.range(1.5, 1.8).max(h_needed);
    let ground = cam_h;
    let side_y = ground - curb;

    let cam = Camera {
        f,
        cx,
        cy,
        baseline: cfg.baseline,
        width: w,
        height: h,
        rot,
        origin: V3::new(cam_x, 0.0, 0.0),
    };

    let mut b = Builder {
        rng,
        objects: Vec::new(),
        materials: Vec::new(),
    };

    // Road with markings and texture-less patches.
    let far = 3000.0;
    let mut marks = RoadMarks {
        paint: {
            let c = [0.86, 0.86, 0.84];
            b.jitter(c, 0.05)
        },
        ..Default::default()
    };
    for k in 1..lanes {
        marks.lines.push(Line {
            x: -road_half + lane_w * k as f64,
            half_w: b.rng.range(0.06, 0.08),
            dash: if b.rng.chance(0.8) {
                Some((b.rng.range(8.0, 12.0), b.rng.range(2.5, 4.0)))
            } else {
                None
            },
        });
    }
    if b.rng.chance(0.7) {
        for s in [-1.0, 1.0] {
            marks.lines.push(Line {
                x: s * (road_half - 0.3),
                half_w: 0.07,
                dash: None,
            });
        }
    }
    if b.rng.chance(0.3) {
        let z0 = b.rng.range(12.0, 45.0);
        marks.zebra = Some((
            z0,
            z0 + b.rng.range(3.0, 4.5),
            -road_half + 0.5,
            road_half - 0.5,
            1.0,
        ));
    }
    let asphalt = {
        let c = [0.36, 0.36, 0.37];
        b.jitter(c, 0.2)
    };
    for _ in 0..b.rng.below(4) {
        let xw = b.rng.range(1.5, 5.0);
        let x0 = b.rng.range(-road_half, road_half - xw * 0.5);
        let z0 = b.rng.range(z_near + 2.0, 50.0);
        let dark = b.rng.range(0.7, 1.25);
        marks.patches.push(Patch {
            x0,
            x1: x0 + xw,
            z0,
            z1: z0 + b.rng.range(3.0, 15.0),
            base: [asphalt[0] * dark, asphalt[1] * dark, asphalt[2] * dark],
            contrast_mul: 0.04,
        });
    }
    let s = b.seed();
    let road = mat!(
        b,
        Material {
            label: id::ROAD,
            base: asphalt,
            contrast: b.rng.range(0.45, 0.8),
            tint: 0.04,
            scale: 6.0,
            octaves: 12,
            seed: s,
            pattern: Pattern::Road(Box::new(marks)),
        }
    );
    b.objects.push(Object {
        shape: Shape::Ground {
            y: ground,
            x0: -far,
            x1: far,
            z0: -far,
            z1: far,
        },
        mat: road,
        removable: false,
    });

    let zend = b.rng.range(120.0, 350.0);
    let terminal = b.rng.chance(0.4);
    for side in [-1.0f64, 1.0] {
        let sw = b.rng.range(2.0, 5.0);
        let pave = {
            let c = b.pick(&[[0.6, 0.58, 0.55], [0.55, 0.5, 0.48], [0.5, 0.52, 0.55]]);
            b.jitter(c, 0.1)
        };
        let s = b.seed();
        let side_m = mat!(
            b,
            Material {
                label: id::SIDEWALK,
                base: pave,
                contrast: 0.35,
                tint: 0.05,
                scale: 4.0,
                octaves: 11,
                seed: s,
                pattern: Pattern::Paving {
                    tile: b.rng.range(0.3, 0.6),
                    curb: [0.68, 0.68, 0.66],
                },
            }
        );
        let x_in = side * road_half;
        let x_out = side * (road_half + sw);
        b.aabb(
            V3::new(x_in, ground, -far),
            V3::new(x_out, side_y, far),
            side_m,
        );
        let mut facade_x = road_half + sw;
        // Grass strip.
        if b.rng.chance(0.3) {
            let gw = b.rng.range(1.0, 3.5);
            let s = b.seed();
            let grass = mat!(
                b,
                Material {
                    label: id::TERRAIN,
                    base: {
                        let c = [0.33, 0.45, 0.18];
                        b.jitter(c, 0.15)
                    },
                    contrast: 0.45,
                    tint: 0.15,
                    scale: 2.0,
                    octaves: 11,
                    seed: s,
                    pattern: Pattern::Plain,
                }
            );
            b.aabb(
                V3::new(side * facade_x, side_y + 0.01, -far),
                V3::new(side * (facade_x + gw), side_y - 0.02, far),
                grass,
            );
            facade_x += gw;
        }
        // Buildings.
        let mut z = -40.0;
        while z < zend {
            let len = b.rng.range(8.0, 35.0);
            if b.rng.chance(0.1) {
                z += b.rng.range(4.0, 12.0);
                continue;
            }
            let height = b.rng.range(5.0, 30.0);
            let setback = if b.rng.chance(0.3) {
                b.rng.range(0.0, 2.0)
            } else {
                0.0
            };
            let wall = {
                let c = b.pick(&[
                    [0.7, 0.65, 0.55],
                    [0.55, 0.45, 0.4],
                    [0.75, 0.75, 0.72],
                    [0.45, 0.42, 0.4],
                    [0.6, 0.35, 0.28],
                    [0.8, 0.72, 0.55],
                ]);
                b.jitter(c, 0.12)
            };
            let flat = b.rng.chance(0.25);
            let s = b.seed();
            let cell_s = b.rng.range(2.5, 4.5);
            let cell_h = b.rng.range(2.8, 3.6);
            let facade = mat!(
                b,
                Material {
                    label: id::BUILDING,
                    base: wall,
                    contrast: if flat { 0.03 } else { b.rng.range(0.3, 0.65) },
                    tint: 0.08,
                    scale: b.rng.range(3.0, 10.0),
                    octaves: 12,
                    seed: s,
                    pattern: if b.rng.chance(0.85) {
                        Pattern::Facade {
                            ground_y: side_y,
                            cell_s,
                            cell_h,
                            win_fs: b.rng.range(0.35, 0.7),
                            win_fh: b.rng.range(0.4, 0.65),
                            shop_h: b.rng.range(3.0, 4.5),
                            glass: {
                                let c = [0.18, 0.22, 0.28];
                                b.jitter(c, 0.3)
                            },
                        }
                    } else {
                        Pattern::Plain
                    },
                }
            );
            let x0 = side * (facade_x + setback);
            let depth = b.rng.range(10.0, 25.0);
            b.aabb(
                V3::new(x0, side_y + 0.01, z),
                V3::new(x0 + side * depth, side_y - height, z + len),
                facade,
            );
            z += len;
        }
        // Poles, signs, traffic lights.
        let mut z = b.rng.range(z_near, 20.0);
        while z < 120.0 {
            let x = side * (road_half + b.rng.range(0.35, 0.8));
            let r = b.rng.range(0.04, 0.12);
            let top = side_y - b.rng.range(3.5, 8.0);
            let s = b.seed();
            let pm = mat!(
                b,
                Material::plain(
                    id::POLE,
                    {
                        let c = b.pick(&[[0.45, 0.46, 0.48], [0.3, 0.32, 0.3], [0.6, 0.6, 0.58]]);
                        b.jitter(c, 0.1)
                    },
                    0.15,
                    1.0,
                    s
                )
            );
            b.add(
                Shape::Cyl {
                    cx: x,
                    cz: z,
                    r,
                    y0: top,
                    y1: side_y + 0.01,
                },
                pm,
            );
            if b.rng.chance(0.45) {
                let half = b.rng.range(0.25, 0.4);
                let sy = side_y - b.rng.range(2.0, 2.8);
                let sx = x - side * (half + r);
                let round = b.rng.chance(0.5);
                let (base, border) = b.pick(&[
                    ([0.9, 0.9, 0.9], [0.75, 0.08, 0.08]),
                    ([0.1, 0.25, 0.65], [0.9, 0.9, 0.9]),
                    ([0.9, 0.75, 0.1], [0.1, 0.1, 0.1]),
                ]);
                let s = b.seed();
                let sm = mat!(
                    b,
                    Material {
                        label: id::TRAFFIC_SIGN,
                        base,
                        contrast: 0.05,
                        tint: 0.0,
                        scale: 0.5,
                        octaves: 4,
                        seed: s,
                        pattern: Pattern::Sign {
                            cx: sx,
                            cy: sy,
                            half,
                            round,
                            border,
                        },
                    }
                );
                b.aabb(
                    V3::new(sx - half, sy - half, z - r - 0.04),
                    V3::new(sx + half, sy + half, z - r - 0.01),
                    sm,
                );
            } else if b.rng.chance(0.25) {
                let lx = x - side * 0.3;
                let ly = top + 0.5;
                let s = b.seed();
                let lit = b.rng.below(3);
                let lm = mat!(
                    b,
                    Material {
                        label: id::TRAFFIC_LIGHT,
                        base: [0.12, 0.12, 0.1],
                        contrast: 0.1,
                        tint: 0.0,
                        scale: 0.5,
                        octaves: 4,
                        seed: s,
                        pattern: Pattern::TrafficLight {
                            cx: lx,
                            cy: ly,
                            lit
                        },
                    }
                );
                b.aabb(
                    V3::new(lx - 0.16, ly - 0.42, z - r - 0.3),
                    V3::new(lx + 0.16, ly + 0.42, z - r - 0.02),
                    lm,
                );
            }
            z += b.rng.range(10.0, 35.0);
        }
        // Trees.
        if b.rng.chance(0.6) {
            let s = b.seed();
            let leaf = mat!(
                b,
                Material {
                    label: id::VEGETATION,
                    base: {
                        let c = [0.22, 0.36, 0.12];
                        b.jitter(c, 0.25)
                    },
                    contrast: 0.6,
                    tint: 0.2,
                    scale: 1.5,
                    octaves: 10,
                    seed: s,
                    pattern: Pattern::Foliage,
                }
            );
            let s = b.seed();
            let bark = mat!(
                b,
                Material::plain(id::VEGETATION, [0.3, 0.22, 0.15], 0.35, 0.8, s)
            );
            let mut z = b.rng.range(z_near + 3.0, 25.0);
            while z < 150.0 {
                let x = side * (road_half + sw * b.rng.range(0.45, 0.8));
                let tr = b.rng.range(0.12, 0.25);
                let crown_y = side_y - b.rng.range(3.5, 6.0);
                let cr = V3::new(
                    b.rng.range(1.4, 2.8),
                    b.rng.range(1.4, 2.8),
                    b.rng.range(1.4, 2.8),
                );
                b.add(
                    Shape::Cyl {
                        cx: x,
                        cz: z,
                        r: tr,
                        y0: crown_y,
                        y1: side_y + 0.01,
                    },
                    bark,
                );
                b.add(
                    Shape::Ellipsoid {
                        c: V3::new(x, crown_y, z),
                        r: cr,
                    },
                    leaf,
                );
                z += b.rng.range(7.0, 18.0);
            }
        }
        // Hedge along the facades.
        if b.rng.chance(0.3) {
            let s = b.seed();
            let hedge = mat!(
                b,
                Material {
                    label: id::VEGETATION,
                    base: [0.18, 0.32, 0.12],
                    contrast: 0.55,
                    tint: 0.15,
                    scale: 1.0,
                    octaves: 10,
                    seed: s,
                    pattern: Pattern::Foliage,
                }
            );
            let z0 = b.rng.range(z_near, 30.0);
            let x0 = side * (facade_x - 0.9);
            let (hh, ll) = (b.rng.range(0.7, 1.5), b.rng.range(5.0, 40.0));
            b.aabb(
                V3::new(x0, side_y + 0.01, z0),
                V3::new(side * facade_x, side_y - hh, z0 + ll),
                hedge,
            );
        }
        // Low wall.
        if b.rng.chance(0.15) {
            let s = b.seed();
            let wm = mat!(b, Material::plain(id::WALL, [0.62, 0.6, 0.56], 0.2, 2.0, s));
            let z0 = b.rng.range(z_near + 3.0, 40.0);
            let x0 = side * (facade_x - 0.3);
            let (hh, ll) = (b.rng.range(0.6, 1.2), b.rng.range(4.0, 20.0));
            b.aabb(
                V3::new(x0, side_y + 0.01, z0),
                V3::new(side * facade_x, side_y - hh, z0 + ll),
                wm,
            );
        }
        // People.
        for _ in 0..b.rng.below(4) {
            let z = b.rng.range(z_near + 1.0, 45.0);
            let x = side * (road_half + sw * b.rng.range(0.2, 0.9));
            let ph = b.rng.range(1.55, 1.9);
            let s = b.seed();
            let cloth = {
                let c = b.pick(&[
                    [0.15, 0.15, 0.2],
                    [0.6, 0.1, 0.1],
                    [0.3, 0.4, 0.6],
                    [0.7, 0.65, 0.5],
                ]);
                b.jitter(c, 0.2)
            };
            let body = mat!(b, Material::plain(id::PERSON, cloth, 0.2, 0.5, s));
            let s = b.seed();
            let skin = mat!(
                b,
                Material::plain(id::PERSON, [0.75, 0.55, 0.42], 0.1, 0.3, s)
            );
            let pr = b.rng.range(0.18, 0.25);
            b.add(
                Shape::Cyl {
                    cx: x,
                    cz: z,
                    r: pr,
                    y0: side_y - ph + 0.24,
                    y1: side_y + 0.01,
                },
                body,
            );
            b.add(
                Shape::Ellipsoid {
                    c: V3::new(x, side_y - ph + 0.12, z),
                    r: V3::new(0.1, 0.12, 0.1),
                },
                skin,
            );
        }
        // Parked cars along the curb.
        if b.rng.chance(0.75) {
            let mut z = b.rng.range(-6.0, 12.0);
            while z < 90.0 {
                if b.rng.chance(0.25) {
                    z += b.rng.range(3.0, 12.0);
                    continue;
                }
                let xc = side * (road_half - 1.15);
                if (xc - cam_x).abs() < 2.2 {
                    break;
                }
                let len = b.vehicle(id::CAR, xc, z, ground);
                z += len + b.rng.range(0.6, 3.0);
            }
        }
    }
    // Traffic ahead in the lanes.
    for _ in 0..b.rng.below(5) {
        let lane = b.rng.below(lanes);
        let xc = -road_half + lane_w * (lane as f64 + 0.5) + b.rng.range(-0.3, 0.3);
        let z0 = b.rng.range(z_near + 4.0, 70.0);
        let r = b.rng.f64();
        let kind = if r < 0.7 {
            id::CAR
        } else if r < 0.85 {
            id::TRUCK
        } else {
            id::BUS
        };
        // Keep clear of the camera's own position.
        if (xc - cam_x).abs() < 2.0 && z0 < z_near + 6.0 {
            continue;
        }
        b.vehicle(kind, xc, z0, ground);
    }
    if terminal {
        let s = b.seed();
        let m = mat!(
            b,
            Material {
                label: id::BUILDING,
                base: {
                    let c = [0.6, 0.58, 0.55];
                    b.jitter(c, 0.2)
                },
                contrast: 0.25,
                tint: 0.08,
                scale: 8.0,
                octaves: 12,
                seed: s,
                pattern: Pattern::Facade {
                    ground_y: side_y,
                    cell_s: 3.5,
                    cell_h: 3.2,
                    win_fs: 0.5,
                    win_fh: 0.5,
                    shop_h: 4.0,
                    glass: [0.2, 0.24, 0.3],
                },
            }
        );
        let height = b.rng.range(10.0, 40.0);
        b.aabb(
            V3::new(-200.0, side_y + 0.01, zend),
            V3::new(200.0, side_y - height, zend + 20.0),
            m,
        );
    }

    let sun = V3::new(b.rng.range(-0.7, 0.7), -1.0, b.rng.range(-0.6, 0.6)).normalized();
    let sky_seed = b.seed();
    let haze = b.rng.range(0.0, 0.15);
    Scene {
        cam,
        objects: b.objects,
        materials: b.materials,
        sun,
        sky_horizon: [0.82 + haze, 0.86 + haze, 0.92],
        sky_zenith: [0.35 + haze, 0.52 + haze, 0.82],
        sky_seed,
        ambient: b.rng.range(0.45, 0.6),
    }
}
