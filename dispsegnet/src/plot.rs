//! Line plots of training curves as PNG, drawn with `plotters` on its
//! bitmap backend: panels stacked vertically, each with its axes, the unit
//! of its values, a title and a legend. Text is set in DejaVu Sans,
//! embedded (`assets/`, cut down to the characters a plot uses), so no
//! system font or font library is needed.

use std::path::Path;
use std::sync::Once;

use image::RgbImage;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::Error;

/// One named curve of (x, y) points.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel: a title, the quantity and unit of its y axis, what its x
/// axis is, and its curves; `log_y` plots y on a log scale (only positive
/// values).
#[derive(Clone, Debug, Default)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub x_axis: XAxis,
    pub series: Vec<Series>,
    pub log_y: bool,
}

/// The x axis of a panel.
#[derive(Clone, Debug, Default)]
pub enum XAxis {
    /// Training steps, numbered.
    #[default]
    Step,
    /// Places without a scale (one per series, named by the legend): this
    /// description and no numbers.
    Unnumbered(String),
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// The family the embedded font is registered under.
const FONT: &str = "sans-serif";

/// Make the embedded font known to plotters (once per process).
fn register_embedded_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");
        if register_font(FONT, FontStyle::Normal, bytes).is_err() {
            panic!("the embedded font assets/DejaVuSans-subset.ttf does not parse");
        }
    });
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

/// The span of the values, widened by `pad` of its length on each side
/// (and to a unit span where all values are equal).
fn range(values: impl Iterator<Item = f64>, pad: f64) -> Option<(f64, f64)> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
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

/// What a plotting call into a memory bitmap returns. It fails only where
/// this module asks plotters for something impossible: a program bug.
type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel) -> Drawn<DB> {
    // Only the positive values on a log panel.
    let shown = |y: f64| y.is_finite() && (!panel.log_y || y > 0.0);
    let curves: Vec<Vec<(f64, f64)>> = panel
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .copied()
                .filter(|p| p.0.is_finite() && shown(p.1))
                .collect()
        })
        .collect();
    let all = || curves.iter().flatten();
    let title = (FONT, 17).into_font();
    let ys = || all().map(|p| if panel.log_y { p.1.log10() } else { p.1 });
    let (Some((xmin, xmax)), Some((ymin, ymax))) =
        (range(all().map(|p| p.0), 0.0), range(ys(), 0.05))
    else {
        area.draw(&Text::new(panel.title.clone(), (70, 8), title))?;
        let (w, h) = area.dim_in_pixel();
        let note = (FONT, 15).into_font();
        area.draw(&Text::new(
            "no data yet",
            (w as i32 / 2 - 40, h as i32 / 2),
            note,
        ))?;
        return Ok(());
    };
    let chart = ChartBuilder::on(area)
        .caption(&panel.title, title)
        .margin(10)
        .margin_right(20)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d(xmin..xmax, ymin..ymax)?;
    // A log panel plots log10 of its values on a linear axis, labelled
    // with the values (plotters' own log axis labels no value below 1).
    if panel.log_y {
        let logs: Vec<Vec<(f64, f64)>> = curves
            .iter()
            .map(|c| c.iter().map(|&(x, y)| (x, y.log10())).collect())
            .collect();
        draw_curves(chart, panel, &logs, &|v| tick_label(10f64.powf(*v)))
    } else {
        draw_curves(chart, panel, &curves, &|v| tick_label(*v))
    }
}

/// The axes, grid, curves and legend of a panel on `chart`, its y ticks
/// labelled by `y_label`.
fn draw_curves<'a, DB: DrawingBackend + 'a>(
    mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    panel: &Panel,
    curves: &[Vec<(f64, f64)>],
    y_label: &dyn Fn(&f64) -> String,
) -> Drawn<DB> {
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .bold_line_style(RGBColor(225, 225, 225))
        .x_desc(match &panel.x_axis {
            XAxis::Step => "step",
            XAxis::Unnumbered(what) => what.as_str(),
        })
        .y_desc(panel.y_label.as_str())
        .x_label_formatter(&|v| match panel.x_axis {
            XAxis::Step => tick_label(*v),
            XAxis::Unnumbered(_) => String::new(),
        })
        .y_label_formatter(y_label)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .draw()?;
    for (k, (s, points)) in panel.series.iter().zip(curves).enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            ))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
        // Few points (validations): each one marked.
        if points.len() <= 64 {
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FONT, 13))
        .draw()
}

/// Draw `draw` into a white `width × height` image.
fn rendered(
    width: u32,
    height: u32,
    draw: impl for<'a> FnOnce(&DrawingArea<BitMapBackend<'a>, Shift>) -> Drawn<BitMapBackend<'a>>,
) -> RgbImage {
    register_embedded_font();
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root)
            .and_then(|()| root.present())
            .expect("drawing into a memory bitmap");
    }
    RgbImage::from_raw(width, height, buf).expect("the buffer holds width × height pixels")
}

/// Draw the panels one above the other.
pub fn render(panels: &[Panel], width: u32, panel_height: u32) -> RgbImage {
    let rows = panels.len().max(1);
    rendered(width, panel_height * rows as u32, |root| {
        for (area, panel) in root.split_evenly((rows, 1)).iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        Ok(())
    })
}

/// Render and write a PNG, atomically (a reader never sees half a file).
pub fn save_png(panels: &[Panel], path: &Path) -> Result<(), Error> {
    write_png(&render(panels, 960, 300), path)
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

    fn count(img: &RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    #[test]
    fn curves_are_drawn_in_their_colour() {
        let panel = Panel {
            title: "loss".into(),
            y_label: "loss".into(),
            series: vec![Series {
                name: "total".into(),
                points: (0..50)
                    .map(|i| (i as f64, 1.0 / (1.0 + i as f64)))
                    .collect(),
            }],
            log_y: true,
            ..Panel::default()
        };
        let img = render(&[panel, Panel::default()], 400, 200);
        assert_eq!((img.width(), img.height()), (400, 400));
        let coloured = count(&img, PALETTE[0]);
        assert!(
            coloured > 200,
            "only {coloured} pixels of the curve's colour"
        );
        // Text was set: the title, ticks and legend leave dark pixels
        // (anti-aliased, so not only black).
        let dark = img
            .pixels()
            .filter(|p| p.0.iter().all(|&c| c < 100))
            .count();
        assert!(dark > 300, "only {dark} dark pixels: no text?");
    }

    #[test]
    fn tick_labels_stay_short() {
        assert_eq!(tick_label(2.0), "2");
        assert_eq!(tick_label(0.125), "0.125");
        assert_eq!(tick_label(12345678.0), "1.2e7");
    }
}
