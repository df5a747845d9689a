//! Random street scenes: a road with lane markings between raised
//! sidewalks, building facades, parked and moving cars, trucks and buses,
//! poles with signs and traffic lights, trees, hedges, grass, people, and sky
//! at infinity. Coordinates: X right, Y down, Z forward; the road surface is
//! the plane Y = camera height.

use tensor::Rng;

use super::geom::{Mat3, Shape, V3};
use super::material::{Line, Material, Patch, Pattern, Rgb, RoadMarks};
use super::SynthConfig;
use crate::data::labels::id;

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

/// Adds a material and gives its index. The material is built before the
/// builder is borrowed, so its fields may draw from `$b.rng`.
macro_rules! mat {
    ($b:expr, $m:expr) => {{
        let m = $m;
        $b.mat(m)
    }};
}

/// The street's cross-section and the camera's place on it, drawn before
/// anything stands on them.
#[derive(Debug, Clone, Copy)]
struct Street {
    lanes: usize,
    lane_w: f64,
    /// The road spans X in [−road_half, road_half].
    road_half: f64,
    /// X of the left camera.
    cam_x: f64,
    /// Y of the road surface (the camera height above it).
    ground: f64,
    /// Y of the sidewalks' top, a kerb's height above the road.
    side_y: f64,
    /// Smallest depth allowed (see [`SynthConfig::z_near`]).
    z_near: f64,
}

/// What drives on the road.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Vehicle {
    Car,
    Truck,
    Bus,
}

impl Vehicle {
    fn label(self) -> u8 {
        match self {
            Vehicle::Car => id::CAR,
            Vehicle::Truck => id::TRUCK,
            Vehicle::Bus => id::BUS,
        }
    }
}

/// A wheel's size and where it sits under a vehicle's body.
#[derive(Debug, Clone, Copy)]
struct Wheel {
    /// How far the wheel's outer face sits inside the body's side.
    inset: f64,
    thickness: f64,
    diameter: f64,
    /// Half its length along Z.
    half_len: f64,
}

const CAR_WHEEL: Wheel = Wheel {
    inset: 0.03,
    thickness: 0.22,
    diameter: 0.62,
    half_len: 0.32,
};

/// Trucks' and buses' wheels.
const LARGE_WHEEL: Wheel = Wheel {
    inset: 0.05,
    thickness: 0.35,
    diameter: 1.0,
    half_len: 0.5,
};

/// Road, sidewalks and grass reach this far along X and Z (metres).
const FAR: f64 = 3000.0;

/// Builds a random scene for `cfg`. The camera stands high enough that the
/// road is nowhere nearer than `cfg.z_near()`; other objects may come
/// nearer, and [`super::generate`] drops those. The draws from `rng` come in
/// a fixed order, so a seed gives the same scene.
pub fn build(cfg: &SynthConfig, rng: &mut Rng) -> Scene {
    let (cam, street) = camera_and_street(cfg, rng);
    let mut b = Builder {
        rng,
        street,
        objects: Vec::new(),
        materials: Vec::new(),
    };
    b.road();
    let zend = b.rng.range(120.0, 350.0);
    let terminal = b.rng.chance(0.4);
    for side in [-1.0f64, 1.0] {
        b.roadside(side, zend);
    }
    b.traffic();
    if terminal {
        b.terminal_building(zend);
    }
    b.sky_and_light(cam)
}

/// The camera's orientation and the street's cross-section: lanes, the
/// camera's lane, the kerb height and the camera height.
fn camera_and_street(cfg: &SynthConfig, rng: &mut Rng) -> (Camera, Street) {
    let (w, h) = (cfg.width, cfg.height);
    let f = cfg.focal();
    let z_near = cfg.z_near();
    let yaw = rng.range(-0.09, 0.09);
    let pitch = rng.range(-0.025, 0.035);
    let rot = Mat3::yaw_pitch(yaw, pitch);
    let cx = (w as f64 - 1.0) * 0.5;
    // Principal point at the image centre (the horizon moves with the pitch).
    let cy = (h as f64 - 1.0) * 0.5;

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
    let street = Street {
        lanes,
        lane_w,
        road_half,
        cam_x,
        ground,
        side_y: ground - curb,
        z_near,
    };
    (cam, street)
}

struct Builder<'a> {
    rng: &'a mut Rng,
    street: Street,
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

    /// The road: one ground plane at the road's height with its markings
    /// and patches. Sidewalks and grass are boxes standing on it; it is the
    /// one object the near check may not drop.
    fn road(&mut self) {
        let mut marks = self.road_markings();
        let asphalt = {
            let c = [0.36, 0.36, 0.37];
            self.jitter(c, 0.2)
        };
        marks.patches = self.road_patches(asphalt);
        let s = self.seed();
        let road = mat!(
            self,
            Material {
                label: id::ROAD,
                base: asphalt,
                contrast: self.rng.range(0.45, 0.8),
                tint: 0.04,
                scale: 6.0,
                octaves: 12,
                seed: s,
                pattern: Pattern::Road(Box::new(marks)),
            }
        );
        self.objects.push(Object {
            shape: Shape::Ground {
                y: self.street.ground,
                x0: -FAR,
                x1: FAR,
                z0: -FAR,
                z1: FAR,
            },
            mat: road,
            removable: false,
        });
    }

    /// Lane dividers (mostly dashed), sometimes edge lines and a zebra
    /// crossing.
    fn road_markings(&mut self) -> RoadMarks {
        let Street {
            lanes,
            lane_w,
            road_half,
            ..
        } = self.street;
        let mut marks = RoadMarks {
            paint: {
                let c = [0.86, 0.86, 0.84];
                self.jitter(c, 0.05)
            },
            ..Default::default()
        };
        for k in 1..lanes {
            marks.lines.push(Line {
                x: -road_half + lane_w * k as f64,
                half_w: self.rng.range(0.06, 0.08),
                dash: if self.rng.chance(0.8) {
                    Some((self.rng.range(8.0, 12.0), self.rng.range(2.5, 4.0)))
                } else {
                    None
                },
            });
        }
        if self.rng.chance(0.7) {
            for s in [-1.0, 1.0] {
                marks.lines.push(Line {
                    x: s * (road_half - 0.3),
                    half_w: 0.07,
                    dash: None,
                });
            }
        }
        if self.rng.chance(0.3) {
            let z0 = self.rng.range(12.0, 45.0);
            marks.zebra = Some((
                z0,
                z0 + self.rng.range(3.0, 4.5),
                -road_half + 0.5,
                road_half - 0.5,
                1.0,
            ));
        }
        marks
    }

    /// Up to three repaired patches of darker or lighter asphalt with almost
    /// no texture (hard cases for stereo matching).
    fn road_patches(&mut self, asphalt: Rgb) -> Vec<Patch> {
        let road_half = self.street.road_half;
        let mut patches = Vec::new();
        for _ in 0..self.rng.below(4) {
            let xw = self.rng.range(1.5, 5.0);
            let x0 = self.rng.range(-road_half, road_half - xw * 0.5);
            let z0 = self.rng.range(self.street.z_near + 2.0, 50.0);
            let dark = self.rng.range(0.7, 1.25);
            patches.push(Patch {
                x0,
                x1: x0 + xw,
                z0,
                z1: z0 + self.rng.range(3.0, 15.0),
                base: [asphalt[0] * dark, asphalt[1] * dark, asphalt[2] * dark],
                contrast_mul: 0.04,
            });
        }
        patches
    }

    /// Everything on one side of the road (`side` −1: left, +1: right),
    /// from the kerb outwards: sidewalk, grass, buildings up to `zend`,
    /// poles, trees, hedge, low wall, people, parked cars.
    fn roadside(&mut self, side: f64, zend: f64) {
        let sw = self.sidewalk(side);
        let facade_x = self.grass_strip(side, self.street.road_half + sw);
        self.buildings(side, facade_x, zend);
        self.poles(side);
        self.trees(side, sw);
        self.hedge(side, facade_x);
        self.low_wall(side, facade_x);
        self.people(side, sw);
        self.parked_cars(side);
    }

    /// The raised sidewalk (its face to the road is the kerb); gives its
    /// width.
    fn sidewalk(&mut self, side: f64) -> f64 {
        let Street {
            road_half,
            ground,
            side_y,
            ..
        } = self.street;
        let sw = self.rng.range(2.0, 5.0);
        let pave = {
            let c = self.pick(&[[0.6, 0.58, 0.55], [0.55, 0.5, 0.48], [0.5, 0.52, 0.55]]);
            self.jitter(c, 0.1)
        };
        let s = self.seed();
        let side_m = mat!(
            self,
            Material {
                label: id::SIDEWALK,
                base: pave,
                contrast: 0.35,
                tint: 0.05,
                scale: 4.0,
                octaves: 11,
                seed: s,
                pattern: Pattern::Paving {
                    tile: self.rng.range(0.3, 0.6),
                    curb: [0.68, 0.68, 0.66],
                },
            }
        );
        let x_in = side * road_half;
        let x_out = side * (road_half + sw);
        self.aabb(
            V3::new(x_in, ground, -FAR),
            V3::new(x_out, side_y, FAR),
            side_m,
        );
        sw
    }

    /// Sometimes a grass strip between the sidewalk's outer edge
    /// `facade_x` (|X|) and the buildings; gives where the buildings start.
    fn grass_strip(&mut self, side: f64, facade_x: f64) -> f64 {
        if !self.rng.chance(0.3) {
            return facade_x;
        }
        let side_y = self.street.side_y;
        let gw = self.rng.range(1.0, 3.5);
        let s = self.seed();
        let grass = mat!(
            self,
            Material {
                label: id::TERRAIN,
                base: {
                    let c = [0.33, 0.45, 0.18];
                    self.jitter(c, 0.15)
                },
                contrast: 0.45,
                tint: 0.15,
                scale: 2.0,
                octaves: 11,
                seed: s,
                pattern: Pattern::Plain,
            }
        );
        self.aabb(
            V3::new(side * facade_x, side_y + 0.01, -FAR),
            V3::new(side * (facade_x + gw), side_y - 0.02, FAR),
            grass,
        );
        facade_x + gw
    }

    /// A row of buildings from Z = −40 to `zend`, their fronts at
    /// `facade_x` (|X|) or set back from it, with an occasional gap.
    fn buildings(&mut self, side: f64, facade_x: f64, zend: f64) {
        let side_y = self.street.side_y;
        let mut z = -40.0;
        while z < zend {
            let len = self.rng.range(8.0, 35.0);
            if self.rng.chance(0.1) {
                z += self.rng.range(4.0, 12.0);
                continue;
            }
            let height = self.rng.range(5.0, 30.0);
            let setback = if self.rng.chance(0.3) {
                self.rng.range(0.0, 2.0)
            } else {
                0.0
            };
            let facade = self.facade_material();
            let x0 = side * (facade_x + setback);
            let depth = self.rng.range(10.0, 25.0);
            self.aabb(
                V3::new(x0, side_y + 0.01, z),
                V3::new(x0 + side * depth, side_y - height, z + len),
                facade,
            );
            z += len;
        }
    }

    /// A building's wall: mostly a grid of windows over a shop floor, some
    /// plain, a quarter almost without texture.
    fn facade_material(&mut self) -> usize {
        let wall = {
            let c = self.pick(&[
                [0.7, 0.65, 0.55],
                [0.55, 0.45, 0.4],
                [0.75, 0.75, 0.72],
                [0.45, 0.42, 0.4],
                [0.6, 0.35, 0.28],
                [0.8, 0.72, 0.55],
            ]);
            self.jitter(c, 0.12)
        };
        let flat = self.rng.chance(0.25);
        let s = self.seed();
        let cell_s = self.rng.range(2.5, 4.5);
        let cell_h = self.rng.range(2.8, 3.6);
        mat!(
            self,
            Material {
                label: id::BUILDING,
                base: wall,
                contrast: if flat {
                    0.03
                } else {
                    self.rng.range(0.3, 0.65)
                },
                tint: 0.08,
                scale: self.rng.range(3.0, 10.0),
                octaves: 12,
                seed: s,
                pattern: if self.rng.chance(0.85) {
                    Pattern::Facade {
                        ground_y: self.street.side_y,
                        cell_s,
                        cell_h,
                        win_fs: self.rng.range(0.35, 0.7),
                        win_fh: self.rng.range(0.4, 0.65),
                        shop_h: self.rng.range(3.0, 4.5),
                        glass: {
                            let c = [0.18, 0.22, 0.28];
                            self.jitter(c, 0.3)
                        },
                    }
                } else {
                    Pattern::Plain
                },
            }
        )
    }

    /// Poles along the kerb up to Z = 120, some carrying a sign or a
    /// traffic light.
    fn poles(&mut self, side: f64) {
        let Street {
            road_half,
            side_y,
            z_near,
            ..
        } = self.street;
        let mut z = self.rng.range(z_near, 20.0);
        while z < 120.0 {
            let x = side * (road_half + self.rng.range(0.35, 0.8));
            let r = self.rng.range(0.04, 0.12);
            let top = side_y - self.rng.range(3.5, 8.0);
            let s = self.seed();
            let pm = mat!(
                self,
                Material::plain(
                    id::POLE,
                    {
                        let c =
                            self.pick(&[[0.45, 0.46, 0.48], [0.3, 0.32, 0.3], [0.6, 0.6, 0.58]]);
                        self.jitter(c, 0.1)
                    },
                    0.15,
                    1.0,
                    s
                )
            );
            self.add(
                Shape::Cyl {
                    cx: x,
                    cz: z,
                    r,
                    y0: top,
                    y1: side_y + 0.01,
                },
                pm,
            );
            if self.rng.chance(0.45) {
                self.sign(side, x, r, z);
            } else if self.rng.chance(0.25) {
                self.traffic_light(side, x, r, top, z);
            }
            z += self.rng.range(10.0, 35.0);
        }
    }

    /// A square or round sign on the road's side of the pole at (x, z) of
    /// radius r, facing the camera just in front of the pole.
    fn sign(&mut self, side: f64, x: f64, r: f64, z: f64) {
        let half = self.rng.range(0.25, 0.4);
        let sy = self.street.side_y - self.rng.range(2.0, 2.8);
        let sx = x - side * (half + r);
        let round = self.rng.chance(0.5);
        let (base, border) = self.pick(&[
            ([0.9, 0.9, 0.9], [0.75, 0.08, 0.08]),
            ([0.1, 0.25, 0.65], [0.9, 0.9, 0.9]),
            ([0.9, 0.75, 0.1], [0.1, 0.1, 0.1]),
        ]);
        let s = self.seed();
        let sm = mat!(
            self,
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
        self.aabb(
            V3::new(sx - half, sy - half, z - r - 0.04),
            V3::new(sx + half, sy + half, z - r - 0.01),
            sm,
        );
    }

    /// A traffic light (one of three lamps lit) hanging half a metre below
    /// the top of the pole at (x, z) of radius r.
    fn traffic_light(&mut self, side: f64, x: f64, r: f64, top: f64, z: f64) {
        let lx = x - side * 0.3;
        let ly = top + 0.5;
        let s = self.seed();
        let lit = self.rng.below(3);
        let lm = mat!(
            self,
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
        self.aabb(
            V3::new(lx - 0.16, ly - 0.42, z - r - 0.3),
            V3::new(lx + 0.16, ly + 0.42, z - r - 0.02),
            lm,
        );
    }

    /// Sometimes a row of trees (trunk and ellipsoid crown) on the
    /// sidewalk of width `sw`, up to Z = 150; all share one leaf and one
    /// bark material.
    fn trees(&mut self, side: f64, sw: f64) {
        if !self.rng.chance(0.6) {
            return;
        }
        let Street {
            road_half,
            side_y,
            z_near,
            ..
        } = self.street;
        let s = self.seed();
        let leaf = mat!(
            self,
            Material {
                label: id::VEGETATION,
                base: {
                    let c = [0.22, 0.36, 0.12];
                    self.jitter(c, 0.25)
                },
                contrast: 0.6,
                tint: 0.2,
                scale: 1.5,
                octaves: 10,
                seed: s,
                pattern: Pattern::Foliage,
            }
        );
        let s = self.seed();
        let bark = mat!(
            self,
            Material::plain(id::VEGETATION, [0.3, 0.22, 0.15], 0.35, 0.8, s)
        );
        let mut z = self.rng.range(z_near + 3.0, 25.0);
        while z < 150.0 {
            let x = side * (road_half + sw * self.rng.range(0.45, 0.8));
            let tr = self.rng.range(0.12, 0.25);
            let crown_y = side_y - self.rng.range(3.5, 6.0);
            let cr = V3::new(
                self.rng.range(1.4, 2.8),
                self.rng.range(1.4, 2.8),
                self.rng.range(1.4, 2.8),
            );
            self.add(
                Shape::Cyl {
                    cx: x,
                    cz: z,
                    r: tr,
                    y0: crown_y,
                    y1: side_y + 0.01,
                },
                bark,
            );
            self.add(
                Shape::Ellipsoid {
                    c: V3::new(x, crown_y, z),
                    r: cr,
                },
                leaf,
            );
            z += self.rng.range(7.0, 18.0);
        }
    }

    /// Sometimes a hedge 0.9 m deep in front of the facades at `facade_x`.
    fn hedge(&mut self, side: f64, facade_x: f64) {
        if !self.rng.chance(0.3) {
            return;
        }
        let Street { side_y, z_near, .. } = self.street;
        let s = self.seed();
        let hedge = mat!(
            self,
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
        let z0 = self.rng.range(z_near, 30.0);
        let x0 = side * (facade_x - 0.9);
        let (hh, ll) = (self.rng.range(0.7, 1.5), self.rng.range(5.0, 40.0));
        self.aabb(
            V3::new(x0, side_y + 0.01, z0),
            V3::new(side * facade_x, side_y - hh, z0 + ll),
            hedge,
        );
    }

    /// Sometimes a low wall 0.3 m deep in front of the facades at `facade_x`.
    fn low_wall(&mut self, side: f64, facade_x: f64) {
        if !self.rng.chance(0.15) {
            return;
        }
        let Street { side_y, z_near, .. } = self.street;
        let s = self.seed();
        let wm = mat!(
            self,
            Material::plain(id::WALL, [0.62, 0.6, 0.56], 0.2, 2.0, s)
        );
        let z0 = self.rng.range(z_near + 3.0, 40.0);
        let x0 = side * (facade_x - 0.3);
        let (hh, ll) = (self.rng.range(0.6, 1.2), self.rng.range(4.0, 20.0));
        self.aabb(
            V3::new(x0, side_y + 0.01, z0),
            V3::new(side * facade_x, side_y - hh, z0 + ll),
            wm,
        );
    }

    /// Up to three people (a body cylinder and a head) on the sidewalk of
    /// width `sw`.
    fn people(&mut self, side: f64, sw: f64) {
        let Street {
            road_half,
            side_y,
            z_near,
            ..
        } = self.street;
        for _ in 0..self.rng.below(4) {
            let z = self.rng.range(z_near + 1.0, 45.0);
            let x = side * (road_half + sw * self.rng.range(0.2, 0.9));
            let ph = self.rng.range(1.55, 1.9);
            let s = self.seed();
            let cloth = {
                let c = self.pick(&[
                    [0.15, 0.15, 0.2],
                    [0.6, 0.1, 0.1],
                    [0.3, 0.4, 0.6],
                    [0.7, 0.65, 0.5],
                ]);
                self.jitter(c, 0.2)
            };
            let body = mat!(self, Material::plain(id::PERSON, cloth, 0.2, 0.5, s));
            let s = self.seed();
            let skin = mat!(
                self,
                Material::plain(id::PERSON, [0.75, 0.55, 0.42], 0.1, 0.3, s)
            );
            let pr = self.rng.range(0.18, 0.25);
            self.add(
                Shape::Cyl {
                    cx: x,
                    cz: z,
                    r: pr,
                    y0: side_y - ph + 0.24,
                    y1: side_y + 0.01,
                },
                body,
            );
            self.add(
                Shape::Ellipsoid {
                    c: V3::new(x, side_y - ph + 0.12, z),
                    r: V3::new(0.1, 0.12, 0.1),
                },
                skin,
            );
        }
    }

    /// Usually a row of cars parked along the kerb, with gaps, up to
    /// Z = 90; none where the camera's own lane would run through them.
    fn parked_cars(&mut self, side: f64) {
        if !self.rng.chance(0.75) {
            return;
        }
        let Street {
            road_half, cam_x, ..
        } = self.street;
        let mut z = self.rng.range(-6.0, 12.0);
        while z < 90.0 {
            if self.rng.chance(0.25) {
                z += self.rng.range(3.0, 12.0);
                continue;
            }
            let xc = side * (road_half - 1.15);
            if (xc - cam_x).abs() < 2.2 {
                break;
            }
            let len = self.vehicle(Vehicle::Car, xc, z);
            z += len + self.rng.range(0.6, 3.0);
        }
    }

    /// Up to four cars, trucks or buses ahead in the lanes.
    fn traffic(&mut self) {
        let Street {
            lanes,
            lane_w,
            road_half,
            cam_x,
            z_near,
            ..
        } = self.street;
        for _ in 0..self.rng.below(5) {
            let lane = self.rng.below(lanes);
            let xc = -road_half + lane_w * (lane as f64 + 0.5) + self.rng.range(-0.3, 0.3);
            let z0 = self.rng.range(z_near + 4.0, 70.0);
            let r = self.rng.next_f64();
            let kind = if r < 0.7 {
                Vehicle::Car
            } else if r < 0.85 {
                Vehicle::Truck
            } else {
                Vehicle::Bus
            };
            // Keep clear of the camera's own position.
            if (xc - cam_x).abs() < 2.0 && z0 < z_near + 6.0 {
                continue;
            }
            self.vehicle(kind, xc, z0);
        }
    }

    /// A car, truck or bus with its rear at `z0`, centred on `xc`; gives
    /// its length.
    fn vehicle(&mut self, kind: Vehicle, xc: f64, z0: f64) -> f64 {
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
        // Drawn for every kind; a bus has its own liveries and ignores it.
        let paint = {
            let p = self.pick(&paints);
            self.jitter(p, 0.1)
        };
        let s = self.seed();
        let tyre = mat!(
            self,
            Material::plain(kind.label(), [0.06, 0.06, 0.06], 0.15, 0.3, s)
        );
        match kind {
            Vehicle::Car => self.car(xc, z0, paint, tyre),
            Vehicle::Truck => self.truck(xc, z0, paint, tyre),
            Vehicle::Bus => self.bus(xc, z0, tyre),
        }
    }

    /// A car: a painted body above the wheels, a glasshouse of windows with
    /// a roof in the body's paint, four wheels.
    fn car(&mut self, xc: f64, z0: f64, paint: Rgb, tyre: usize) -> f64 {
        let ground = self.street.ground;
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
                label: id::CAR,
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
                label: id::CAR,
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
        self.wheels(xc, w, &[z0 + 0.75, z0 + len - 0.8], CAR_WHEEL, tyre);
        len
    }

    /// A truck: a cargo box behind a cab in the paint drawn for it, six
    /// wheels.
    fn truck(&mut self, xc: f64, z0: f64, paint: Rgb, tyre: usize) -> f64 {
        let ground = self.street.ground;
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
        let cargo = mat!(self, Material::plain(id::TRUCK, cargo_c, 0.12, 3.0, s));
        let s = self.seed();
        let cab = mat!(
            self,
            Material {
                label: id::TRUCK,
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
        self.wheels(
            xc,
            w,
            &[z0 + 1.0, z0 + 2.2, z0 + len - 1.2],
            LARGE_WHEEL,
            tyre,
        );
        len
    }

    /// A bus: one body with a band of windows, in one of four liveries,
    /// four wheels.
    fn bus(&mut self, xc: f64, z0: f64, tyre: usize) -> f64 {
        let ground = self.street.ground;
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
                label: id::BUS,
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
        self.wheels(xc, w, &[z0 + 2.5, z0 + len - 2.5], LARGE_WHEEL, tyre);
        len
    }

    /// A pair of wheels (boxes) at each of the centres `zc`, under a body
    /// of width `w` centred on `xc`.
    fn wheels(&mut self, xc: f64, w: f64, zc: &[f64], wh: Wheel, tyre: usize) {
        let ground = self.street.ground;
        for &zc in zc {
            for sx in [-1.0, 1.0] {
                let x_out = xc + sx * (0.5 * w - wh.inset);
                self.aabb(
                    V3::new(x_out, ground, zc - wh.half_len),
                    V3::new(
                        x_out - sx * wh.thickness,
                        ground - wh.diameter,
                        zc + wh.half_len,
                    ),
                    tyre,
                );
            }
        }
    }

    /// Sometimes (`terminal`) a wide building closing the street at `zend`.
    fn terminal_building(&mut self, zend: f64) {
        let side_y = self.street.side_y;
        let s = self.seed();
        let m = mat!(
            self,
            Material {
                label: id::BUILDING,
                base: {
                    let c = [0.6, 0.58, 0.55];
                    self.jitter(c, 0.2)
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
        let height = self.rng.range(10.0, 40.0);
        self.aabb(
            V3::new(-200.0, side_y + 0.01, zend),
            V3::new(200.0, side_y - height, zend + 20.0),
            m,
        );
    }

    /// The sun's direction, the sky's colours and the ambient light; the
    /// scene is complete.
    fn sky_and_light(mut self, cam: Camera) -> Scene {
        let sun = V3::new(self.rng.range(-0.7, 0.7), -1.0, self.rng.range(-0.6, 0.6)).normalized();
        let sky_seed = self.seed();
        let haze = self.rng.range(0.0, 0.15);
        Scene {
            cam,
            objects: self.objects,
            materials: self.materials,
            sun,
            sky_horizon: [0.82 + haze, 0.86 + haze, 0.92],
            sky_zenith: [0.35 + haze, 0.52 + haze, 0.82],
            sky_seed,
            ambient: self.rng.range(0.45, 0.6),
        }
    }
}
