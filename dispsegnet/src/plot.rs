//! Line plots of training curves as PNG: panels stacked vertically, each
//! with axes, tick labels, a title and a legend; and bar charts with a
//! whisker per bar (the ablation's spread over seeds). Text uses the 8×8
//! bitmap font of `font8x8`, so no system font is needed.

use std::path::Path;

use font8x8::legacy::BASIC_LEGACY;
use image::{Rgb, RgbImage};

use crate::Error;

/// One named curve of (x, y) points.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title and its curves; `log_y` plots log10 of positive y.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub series: Vec<Series>,
    pub log_y: bool,
}

const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
const MARGIN_LEFT: i64 = 80;
const MARGIN_RIGHT: i64 = 200;
const MARGIN_TOP: i64 = 28;
const MARGIN_BOTTOM: i64 = 28;

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    for (i, ch) in s.chars().enumerate() {
        let glyph = BASIC_LEGACY[(ch as usize).min(127)];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    put(img, x + 8 * i as i64 + col, y + row as i64, c);
                }
            }
        }
    }
}

/// Bresenham line, two pixels thick for legibility.
fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        put(img, x, y + 1, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// A short label for a tick value.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// The span of the finite values, widened by `pad` of its length on each
/// side (and to a unit span where all values are equal).
fn range(values: impl Iterator<Item = f64>, pad: f64) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi > lo {
        pad * (hi - lo)
    } else {
        0.5 * lo.abs().max(1.0)
    };
    Some((lo - pad, hi + pad))
}

fn draw_panel(img: &mut RgbImage, panel: &Panel, top: i64, width: i64, height: i64) {
    let (x0, x1) = (MARGIN_LEFT, width - MARGIN_RIGHT);
    let (y0, y1) = (top + MARGIN_TOP, top + height - MARGIN_BOTTOM);
    let ty = |y: f64| if panel.log_y { y.max(1e-12).log10() } else { y };
    text(img, x0, top + 8, &panel.title, BLACK);
    let pts = || panel.series.iter().flat_map(|s| s.points.iter());
    let (Some((xmin, xmax)), Some((ymin, ymax))) = (
        range(pts().map(|p| p.0), 0.0),
        range(pts().map(|p| ty(p.1)), 0.05),
    ) else {
        text(img, x0 + 20, (y0 + y1) / 2, "no data yet", BLACK);
        return;
    };
    let px = |x: f64| x0 + ((x - xmin) / (xmax - xmin) * (x1 - x0) as f64).round() as i64;
    let py = |y: f64| y1 - ((ty(y) - ymin) / (ymax - ymin) * (y1 - y0) as f64).round() as i64;
    // Grid and tick labels: five divisions per axis.
    for i in 0..=5 {
        let f = i as f64 / 5.0;
        let (gx, gy) = (
            x0 + ((x1 - x0) as f64 * f) as i64,
            y1 - ((y1 - y0) as f64 * f) as i64,
        );
        for y in y0..=y1 {
            put(img, gx, y, GRID);
        }
        for x in x0..=x1 {
            put(img, x, gy, GRID);
        }
        let xv = xmin + f * (xmax - xmin);
        let label = tick_label(xv);
        text(img, gx - 4 * label.len() as i64, y1 + 6, &label, BLACK);
        let yv = ymin + f * (ymax - ymin);
        let label = tick_label(if panel.log_y { 10f64.powf(yv) } else { yv });
        text(img, x0 - 8 * label.len() as i64 - 6, gy - 4, &label, BLACK);
    }
    line(img, (x0, y1), (x1, y1), BLACK);
    line(img, (x0, y0), (x0, y1), BLACK);
    for (k, s) in panel.series.iter().enumerate() {
        let c = Rgb(PALETTE[k % PALETTE.len()]);
        let finite: Vec<(i64, i64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && ty(p.1).is_finite())
            .map(|&(x, y)| (px(x), py(y)))
            .collect();
        for w in finite.windows(2) {
            line(img, w[0], w[1], c);
        }
        if let [only] = finite[..] {
            line(img, (only.0 - 2, only.1), (only.0 + 2, only.1), c);
        }
        // Legend entry on the right.
        let ly = y0 + 14 * k as i64;
        line(img, (x1 + 12, ly + 3), (x1 + 30, ly + 3), c);
        text(img, x1 + 36, ly, &s.name, BLACK);
    }
}

/// Draw the panels one above the other.
pub fn render(panels: &[Panel], width: u32, panel_height: u32) -> RgbImage {
    let height = panel_height * panels.len().max(1) as u32;
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    for (i, p) in panels.iter().enumerate() {
        draw_panel(
            &mut img,
            p,
            i as i64 * panel_height as i64,
            width as i64,
            panel_height as i64,
        );
    }
    img
}

/// One bar: its label under the axis, its height, and a whisker from `lo`
/// to `hi` (the same as `value` for none).
#[derive(Clone, Debug)]
pub struct Bar {
    pub label: String,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

/// A bar chart with a zero baseline: bars in palette order, whiskers in
/// black, the value above each bar.
pub fn render_bars(title: &str, bars: &[Bar], width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let (x0, x1) = (MARGIN_LEFT, width as i64 - 40);
    let (y0, y1) = (MARGIN_TOP + 16, height as i64 - MARGIN_BOTTOM - 8);
    text(&mut img, x0, 8, title, BLACK);
    let top = bars
        .iter()
        .flat_map(|b| [b.value, b.hi])
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let ymax = if top > 0.0 { top * 1.15 } else { 1.0 };
    let py = |y: f64| y1 - (y.max(0.0) / ymax * (y1 - y0) as f64).round() as i64;
    for i in 0..=5 {
        let yv = ymax * i as f64 / 5.0;
        let gy = py(yv);
        for x in x0..=x1 {
            put(&mut img, x, gy, GRID);
        }
        let label = tick_label(yv);
        text(
            &mut img,
            x0 - 8 * label.len() as i64 - 6,
            gy - 4,
            &label,
            BLACK,
        );
    }
    line(&mut img, (x0, y1), (x1, y1), BLACK);
    line(&mut img, (x0, y0), (x0, y1), BLACK);
    let slot = (x1 - x0) / bars.len().max(1) as i64;
    for (k, b) in bars.iter().enumerate() {
        let c = Rgb(PALETTE[k % PALETTE.len()]);
        let (left, right) = (
            x0 + slot * k as i64 + slot / 5,
            x0 + slot * (k as i64 + 1) - slot / 5,
        );
        let mid = (left + right) / 2;
        if b.value.is_finite() {
            for x in left..=right {
                for y in py(b.value)..y1 {
                    put(&mut img, x, y, c);
                }
            }
            let v = tick_label(b.value);
            text(
                &mut img,
                mid - 4 * v.len() as i64,
                py(b.value.max(b.hi)) - 12,
                &v,
                BLACK,
            );
        }
        if b.lo.is_finite() && b.hi.is_finite() && b.hi > b.lo {
            line(&mut img, (mid, py(b.hi)), (mid, py(b.lo)), BLACK);
            line(&mut img, (mid - 6, py(b.hi)), (mid + 6, py(b.hi)), BLACK);
            line(&mut img, (mid - 6, py(b.lo)), (mid + 6, py(b.lo)), BLACK);
        }
        text(
            &mut img,
            mid - 4 * b.label.len() as i64,
            y1 + 8,
            &b.label,
            BLACK,
        );
    }
    img
}

/// Render and write a PNG, atomically (a reader never sees half a file).
pub fn save_png(panels: &[Panel], path: &Path) -> Result<(), Error> {
    write_png(&render(panels, 960, 320), path)
}

/// Write `img` as a PNG, atomically (encoded in memory, then
/// `layers::write_atomic`).
pub fn write_png(img: &RgbImage, path: &Path) -> Result<(), Error> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::NotWritten {
            path: path.to_path_buf(),
            msg: format!("cannot encode the plot: {e}"),
        })?;
    layers::write_atomic(path, bytes.get_ref()).map_err(Error::Write)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curves_are_drawn_in_their_colour() {
        let panel = Panel {
            title: "loss".into(),
            series: vec![Series {
                name: "total".into(),
                points: (0..50)
                    .map(|i| (i as f64, 1.0 / (1.0 + i as f64)))
                    .collect(),
            }],
            log_y: true,
        };
        let img = render(&[panel, Panel::default()], 400, 200);
        assert_eq!((img.width(), img.height()), (400, 400));
        let coloured = img.pixels().filter(|p| p.0 == PALETTE[0]).count();
        assert!(
            coloured > 200,
            "only {coloured} pixels of the curve's colour"
        );
    }

    #[test]
    fn bars_are_drawn_to_their_height_with_whiskers() {
        let bars = [
            Bar {
                label: "1".into(),
                value: 10.0,
                lo: 8.0,
                hi: 12.0,
            },
            Bar {
                label: "2".into(),
                value: 5.0,
                lo: 5.0,
                hi: 5.0,
            },
        ];
        let img = render_bars("D1-all", &bars, 400, 300);
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        let (a, b) = (count(PALETTE[0]), count(PALETTE[1]));
        assert!(a > 0 && b > 0);
        // Same widths: the areas go as the heights, 2 to 1.
        let ratio = a as f64 / b as f64;
        assert!((ratio - 2.0).abs() < 0.1, "areas {a} and {b}");
    }

    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(tick_label(2.0), "2");
        assert_eq!(tick_label(0.125), "0.125");
        assert_eq!(tick_label(12345678.0), "1.2e7");
    }
}
