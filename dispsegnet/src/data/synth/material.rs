//! Surface appearance. Every colour is a function of the world point, the
//! surface normal and the pixel footprint only (no view-dependent terms), so
//! both views see the same colour at the same point; "specular" car paint is
//! a fixed highlight band and smooth reflections painted in object space.

use super::geom::V3;
use super::noise::{fbm, perlin3, Footprint};

pub type Rgb = [f64; 3];

#[derive(Debug, Clone, Copy)]
pub struct Line {
    pub x: f64,
    pub half_w: f64,
    /// (period, painted length) along Z; `None` = solid.
    pub dash: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Copy)]
pub struct Patch {
    pub x0: f64,
    pub x1: f64,
    pub z0: f64,
    pub z1: f64,
    pub base: Rgb,
    /// Texture contrast inside the patch relative to the asphalt (≈0:
    /// texture-less).
    pub contrast_mul: f64,
}

#[derive(Debug, Clone, Default)]
pub struct RoadMarks {
    pub lines: Vec<Line>,
    /// Zebra crossing: z0, z1, x0, x1, stripe period.
    pub zebra: Option<(f64, f64, f64, f64, f64)>,
    pub patches: Vec<Patch>,
    pub paint: Rgb,
}

#[derive(Debug, Clone)]
pub enum Pattern {
    Plain,
    Road(Box<RoadMarks>),
    /// Square paving slabs with joints; vertical faces are curb stone.
    Paving {
        tile: f64,
        curb: Rgb,
    },
    /// Windows in a grid above a shop floor.
    Facade {
        ground_y: f64,
        cell_s: f64,
        cell_h: f64,
        win_fs: f64,
        win_fh: f64,
        shop_h: f64,
        glass: Rgb,
    },
    /// Smooth paint, highlight band, lights and plate on the ends.
    CarPaint {
        ground_y: f64,
        xc: f64,
        half_w: f64,
        hl_h: f64,
    },
    /// Dark reflective glass; the roof (upward faces) in `roof` colour.
    Glass {
        roof: Rgb,
    },
    /// Bus: paint with a window band.
    BusBody {
        ground_y: f64,
        win_h0: f64,
        win_h1: f64,
        glass: Rgb,
    },
    /// Sign plate facing ±Z.
    Sign {
        cx: f64,
        cy: f64,
        half: f64,
        round: bool,
        border: Rgb,
    },
    /// Traffic light housing facing ±Z.
    TrafficLight {
        cx: f64,
        cy: f64,
        lit: usize,
    },
    Foliage,
}

#[derive(Debug, Clone)]
pub struct Material {
    /// Cityscapes label id.
    pub label: u8,
    pub base: Rgb,
    /// Amplitude of the fractal luminance texture.
    pub contrast: f64,
    /// Amplitude of the coarse colour variation.
    pub tint: f64,
    /// Largest texture wavelength (lattice spacing), metres.
    pub scale: f64,
    pub octaves: usize,
    pub seed: u32,
    pub pattern: Pattern,
}

/// Box-filtered coverage of the band |dist| ≤ half_w by a footprint `aa`.
#[inline]
pub fn box1(dist: f64, half_w: f64, aa: f64) -> f64 {
    let a = (dist + 0.5 * aa).min(half_w);
    let b = (dist - 0.5 * aa).max(-half_w);
    ((a - b) / aa).clamp(0.0, 1.0)
}

/// Distance to the nearest multiple of `period` shifted by `phase`.
#[inline]
fn wrap(v: f64, period: f64, phase: f64) -> f64 {
    let q = (v - phase) / period;
    (q - q.round()) * period
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn scale(a: Rgb, s: f64) -> Rgb {
    [a[0] * s, a[1] * s, a[2] * s]
}

impl Material {
    pub fn plain(label: u8, base: Rgb, contrast: f64, scale: f64, seed: u32) -> Material {
        Material {
            label,
            base,
            contrast,
            tint: 0.08,
            scale,
            octaves: 10,
            seed,
            pattern: Pattern::Plain,
        }
    }

    fn texture(&self, base: Rgb, contrast: f64, p: V3, fp: Footprint) -> Rgb {
        let l = 1.0 + contrast * fbm(p, self.seed, self.scale, fp, self.octaves);
        let w = if self.tint > 0.0 {
            self.tint
                * fp.weight(2.0 * self.scale)
                * perlin3(p * (0.5 / self.scale), self.seed ^ 0xabcd)
        } else {
            0.0
        };
        [
            base[0] * l * (1.0 + w),
            base[1] * l * (1.0 + 0.2 * w),
            base[2] * l * (1.0 - 0.8 * w),
        ]
    }

    /// Unlit colour at world point `p` with outward normal `n`.
    pub fn color(&self, p: V3, n: V3, fp: Footprint) -> Rgb {
        let aa = fp.aa();
        match &self.pattern {
            Pattern::Plain => self.texture(self.base, self.contrast, p, fp),
            Pattern::Foliage => {
                let c = self.texture(self.base, self.contrast, p, fp);
                // Clumps: darker gaps between leaf masses.
                let clump = perlin3(p * (1.0 / 0.7), self.seed ^ 0x77) * fp.weight(0.7);
                scale(c, (1.0 + 0.5 * clump).max(0.2))
            }
            Pattern::Road(m) => {
                let mut base = self.base;
                let mut contrast = self.contrast;
                for q in &m.patches {
                    let cx = box1(p.x - 0.5 * (q.x0 + q.x1), 0.5 * (q.x1 - q.x0), aa.max(0.3));
                    let cz = box1(
                        p.z - 0.5 * (q.z0 + q.z1),
                        0.5 * (q.z1 - q.z0),
                        fp.y.max(0.3),
                    );
                    let c = cx * cz;
                    if c > 0.0 {
                        base = mix(base, q.base, c);
                        contrast += (contrast * q.contrast_mul - contrast) * c;
                    }
                }
                let asphalt = self.texture(base, contrast, p, fp);
                let mut paint = 0.0f64;
                for l in &m.lines {
                    let mut c = box1(p.x - l.x, l.half_w, aa);
                    if c > 0.0 {
                        if let Some((period, on)) = l.dash {
                            c *= box1(wrap(p.z, period, 0.5 * on), 0.5 * on, fp.y.max(1e-3));
                        }
                        paint = paint.max(c);
                    }
                }
                if let Some((z0, z1, x0, x1, period)) = m.zebra {
                    let cz = box1(p.z - 0.5 * (z0 + z1), 0.5 * (z1 - z0), fp.y.max(1e-3));
                    let cx = box1(p.x - 0.5 * (x0 + x1), 0.5 * (x1 - x0), aa);
                    if cz * cx > 0.0 {
                        let s = box1(wrap(p.x, period, 0.0), 0.25 * period, aa);
                        paint = paint.max(cz * cx * s);
                    }
                }
                if paint > 0.0 {
                    let pc = self.texture(m.paint, 0.08, p, fp);
                    mix(asphalt, pc, paint)
                } else {
                    asphalt
                }
            }
            Pattern::Paving { tile, curb } => {
                if n.y.abs() < 0.5 {
                    return self.texture(*curb, self.contrast, p, fp);
                }
                let c = self.texture(self.base, self.contrast, p, fp);
                let jx = box1(wrap(p.x, *tile, 0.0), 0.008, aa);
                let jz = box1(wrap(p.z, *tile, 0.0), 0.008, fp.y.max(1e-3));
                let joint = jx.max(jz);
                scale(c, 1.0 - 0.45 * joint)
            }
            Pattern::Facade {
                ground_y,
                cell_s,
                cell_h,
                win_fs,
                win_fh,
                shop_h,
                glass,
            } => {
                let wall = self.texture(self.base, self.contrast, p, fp);
                if n.y.abs() > 0.5 {
                    return wall;
                }
                let s = if n.x.abs() > 0.5 { p.z } else { p.x };
                let h = ground_y - p.y;
                let cov = if h > *shop_h {
                    let ds = wrap(s, *cell_s, 0.5 * cell_s);
                    let dh = wrap(h - shop_h, *cell_h, 0.5 * cell_h);
                    box1(ds, 0.5 * win_fs * cell_s, aa)
                        * box1(dh, 0.5 * win_fh * cell_h, fp.y.max(1e-3))
                } else {
                    let ds = wrap(s, 2.0 * cell_s, *cell_s);
                    let hm = 0.5 * (0.5 + shop_h - 0.4);
                    box1(ds, 0.8 * cell_s, aa) * box1(h - hm, 0.5 * (shop_h - 0.9), fp.y.max(1e-3))
                };
                if cov > 0.0 {
                    let refl = 1.0 + 0.5 * fbm(p, self.seed ^ 0x5151, 4.0, fp, 3);
                    mix(wall, scale(*glass, refl), cov)
                } else {
                    wall
                }
            }
            Pattern::CarPaint {
                ground_y,
                xc,
                half_w,
                hl_h,
            } => {
                let mut c = self.texture(self.base, self.contrast, p, fp);
                let h = ground_y - p.y;
                // Smooth "reflections", fixed in object space.
                let refl = 0.18 * perlin3(p * (1.0 / 0.9), self.seed ^ 0x3131) * fp.weight(0.9);
                c = scale(c, 1.0 + refl);
                if n.y < -0.5 {
                    c = mix(c, [0.9, 0.92, 0.95], 0.3);
                } else {
                    let band = (-((h - hl_h) / 0.07).powi(2)).exp() * fp.weight(0.25);
                    c = mix(c, [0.97, 0.97, 0.97], 0.65 * band);
                    if n.z.abs() > 0.5 {
                        let dx = (p.x - xc).abs();
                        let light = box1(dx - (half_w - 0.18), 0.13, aa)
                            * box1(h - 0.75, 0.09, fp.y.max(1e-3));
                        c = mix(c, [0.75, 0.06, 0.05], light);
                        let plate = box1(p.x - xc, 0.26, aa) * box1(h - 0.42, 0.06, fp.y.max(1e-3));
                        c = mix(c, [0.85, 0.85, 0.8], plate);
                    }
                }
                c
            }
            Pattern::Glass { roof } => {
                if n.y < -0.5 {
                    return self.texture(*roof, 0.03, p, fp);
                }
                let r = 0.5 + 0.5 * perlin3(p * (1.0 / 1.3), self.seed ^ 0x4242) * fp.weight(1.3);
                let c = self.texture(self.base, self.contrast, p, fp);
                mix(c, [0.55, 0.6, 0.65], 0.35 * r)
            }
            Pattern::BusBody {
                ground_y,
                win_h0,
                win_h1,
                glass,
            } => {
                let c = self.texture(self.base, self.contrast, p, fp);
                if n.y.abs() > 0.5 {
                    return c;
                }
                let h = ground_y - p.y;
                let s = if n.x.abs() > 0.5 { p.z } else { p.x };
                let band = box1(
                    h - 0.5 * (win_h0 + win_h1),
                    0.5 * (win_h1 - win_h0),
                    fp.y.max(1e-3),
                );
                let pillar = box1(wrap(s, 1.4, 0.0), 0.07, aa);
                let cov = band * (1.0 - pillar);
                let refl = 1.0 + 0.4 * perlin3(p * (1.0 / 1.7), self.seed ^ 0x99) * fp.weight(1.7);
                mix(c, scale(*glass, refl), cov)
            }
            Pattern::Sign {
                cx,
                cy,
                half,
                round,
                border,
            } => {
                let c = self.texture(self.base, self.contrast, p, fp);
                if n.z.abs() < 0.5 {
                    return self.texture([0.5, 0.5, 0.5], 0.1, p, fp);
                }
                let (dx, dy) = (p.x - cx, p.y - cy);
                let r = if *round {
                    (dx * dx + dy * dy).sqrt()
                } else {
                    dx.abs().max(dy.abs())
                };
                if *round && r > *half {
                    return self.texture([0.55, 0.55, 0.55], 0.1, p, fp);
                }
                let inner = box1(r, 0.72 * half, aa);
                let sym = box1(dx, 0.45 * half, aa) * box1(dy, 0.12 * half, aa);
                let c = mix(*border, c, inner);
                mix(c, [0.95, 0.95, 0.95], sym)
            }
            Pattern::TrafficLight { cx, cy, lit } => {
                let c = self.texture(self.base, self.contrast, p, fp);
                if n.z.abs() < 0.5 {
                    return c;
                }
                let mut out = c;
                let colors = [[0.9, 0.1, 0.05], [0.95, 0.65, 0.05], [0.1, 0.85, 0.3]];
                for (k, col) in colors.iter().enumerate() {
                    let ly = cy + (k as f64 - 1.0) * 0.25;
                    let r = ((p.x - cx).powi(2) + (p.y - ly).powi(2)).sqrt();
                    let cov = box1(r, 0.085, aa);
                    let col = if k == *lit { *col } else { scale(*col, 0.25) };
                    out = mix(out, col, cov);
                }
                out
            }
        }
    }
}
