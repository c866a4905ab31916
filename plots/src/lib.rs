//! Line charts for flock's figures, written as PNG and SVG with the same drawing code.
//!
//! A [`Figure`] is one or more [`Chart`] panels stacked top to bottom; a chart has labelled
//! axes (units in the labels), lines with a legend, and optional horizontal bands (the
//! 40-65 m station-keeping band). Text uses the DejaVu Sans face shipped in `fonts/`, so
//! drawing needs no system fonts.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// One line: a label for the legend and its (x, y) points in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Index into the palette; lines of one series share a colour across panels.
    pub colour: usize,
}

/// A horizontal band from `lo` to `hi` on the y axis, with a legend label.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub label: String,
    pub lo: f64,
    pub hi: f64,
}

/// A shaded spread around a line (min to max over seeds, say): (x, lo, hi) in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Spread {
    pub points: Vec<(f64, f64, f64)>,
    /// The colour of the line it belongs to (drawn lighter).
    pub colour: usize,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub bands: Vec<Band>,
    /// Shaded spreads, drawn under the lines.
    pub spreads: Vec<Spread>,
    /// The legend in the lower right corner instead of the upper right (curves that rise).
    pub legend_lower_right: bool,
    /// One metre on x is one metre on y (trajectories).
    pub equal_aspect: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub panels: Vec<Chart>,
    /// Pixels (the SVG uses the same units).
    pub width: u32,
    pub panel_height: u32,
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{0}: nothing to draw (no line has a finite point)")]
    Empty(String),
    #[error("cannot draw {path}: {message}")]
    Draw { path: String, message: String },
}

/// Distinct colours (Okabe-Ito, readable for colour-blind eyes, then four darker ones for
/// charts of up to 12 lines), repeating after that.
const PALETTE: [RGBColor; 12] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(0, 114, 178),
    RGBColor(204, 121, 167),
    RGBColor(120, 120, 120),
    RGBColor(153, 0, 0),
    RGBColor(102, 51, 153),
    RGBColor(128, 128, 0),
    RGBColor(0, 90, 60),
];

pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn register_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The shipped face is valid; a failure would only leave text undrawn.
        let _ =
            plotters::style::register_font("sans-serif", FontStyle::Normal, include_bytes!("../fonts/DejaVuSans.ttf"));
    });
}

impl Figure {
    pub fn new(panels: Vec<Chart>) -> Figure {
        Figure { panels, width: 1000, panel_height: 420 }
    }

    /// The same figure with panels of `panel_height` pixels.
    pub fn with_height(mut self, panel_height: u32) -> Figure {
        self.panel_height = panel_height;
        self
    }

    pub fn height(&self) -> u32 {
        self.panel_height * self.panels.len().max(1) as u32
    }

    /// Writes `<base>.png` and `<base>.svg`; returns both paths.
    pub fn save(&self, base: &Path) -> Result<Vec<PathBuf>, PlotError> {
        register_font();
        for c in &self.panels {
            if range(c).is_none() {
                return Err(PlotError::Empty(format!("{} ({})", base.display(), c.title)));
            }
        }
        let png = base.with_extension("png");
        let svg = base.with_extension("svg");
        let size = (self.width, self.height());
        let err = |p: &Path, message: String| PlotError::Draw { path: p.display().to_string(), message };
        {
            let root = BitMapBackend::new(&png, size).into_drawing_area();
            self.render(&root).map_err(|m| err(&png, m))?;
            root.present().map_err(|e| err(&png, e.to_string()))?;
        }
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            self.render(&root).map_err(|m| err(&svg, m))?;
            root.present().map_err(|e| err(&svg, e.to_string()))?;
        }
        Ok(vec![png, svg])
    }

    fn render<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((self.panels.len(), 1));
        for (chart, area) in self.panels.iter().zip(&areas) {
            draw_chart(chart, area).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// The data range of a chart (bands included), padded; None if no finite point.
fn range(c: &Chart) -> Option<((f64, f64), (f64, f64))> {
    let pts = c.lines.iter().flat_map(|l| &l.points).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut any = false;
    for &(x, y) in pts {
        any = true;
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if !any {
        return None;
    }
    for b in &c.bands {
        (y0, y1) = (y0.min(b.lo), y1.max(b.hi));
    }
    for &(x, lo, hi) in c.spreads.iter().flat_map(|s| &s.points) {
        if x.is_finite() && lo.is_finite() && hi.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(lo), y1.max(hi));
        }
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a { (b - a) * 0.05 } else { a.abs().max(1.0) * 0.05 };
        (a - d, b + d)
    };
    Some((pad(x0, x1), pad(y0, y1)))
}

fn draw_chart<DB: DrawingBackend>(
    c: &Chart,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB::ErrorType: 'static,
{
    let Some(((mut x0, mut x1), (mut y0, mut y1))) = range(c) else { return Ok(()) };
    let (label_x, label_y) = (50, 80);
    if c.equal_aspect {
        // Widen the shorter span so a metre is as long on both axes.
        let (w, h) = area.dim_in_pixel();
        let (pw, ph) = ((w as f64 - label_y as f64 - 20.0).max(1.0), (h as f64 - label_x as f64 - 50.0).max(1.0));
        let per_px = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1) = (cx - per_px * pw / 2.0, cx + per_px * pw / 2.0);
        (y0, y1) = (cy - per_px * ph / 2.0, cy + per_px * ph / 2.0);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&c.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(label_x)
        .y_label_area_size(label_y)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&c.x_label)
        .y_desc(&c.y_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()?;
    // The first band green (the station-keeping band), a second one red.
    for (k, b) in c.bands.iter().enumerate() {
        let fill = if k == 0 { RGBColor(0, 158, 115).mix(0.15) } else { RGBColor(213, 40, 40).mix(0.25) }.filled();
        chart
            .draw_series(std::iter::once(Rectangle::new([(x0, b.lo), (x1, b.hi)], fill)))?
            .label(&b.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill));
    }
    for sp in &c.spreads {
        // The polygon along the upper edge and back along the lower one.
        let pts: Vec<(f64, f64, f64)> =
            sp.points.iter().copied().filter(|(x, lo, hi)| x.is_finite() && lo.is_finite() && hi.is_finite()).collect();
        let outline: Vec<(f64, f64)> =
            pts.iter().map(|&(x, _, hi)| (x, hi)).chain(pts.iter().rev().map(|&(x, lo, _)| (x, lo))).collect();
        if outline.len() >= 3 {
            chart.draw_series(std::iter::once(Polygon::new(outline, colour(sp.colour).mix(0.18).filled())))?;
        }
    }
    for l in &c.lines {
        let style = colour(l.colour).stroke_width(2);
        // A non-finite point breaks the line (a gap, or a wrap of an angle).
        let segments = l.points.split(|(x, y)| !(x.is_finite() && y.is_finite())).filter(|s| !s.is_empty());
        for (k, seg) in segments.enumerate() {
            let drawn = chart.draw_series(LineSeries::new(seg.iter().copied(), style))?;
            if k == 0 {
                drawn.label(&l.label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
        }
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .position(if c.legend_lower_right { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight })
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_without_finite_points_is_an_error() {
        let c = Chart {
            title: "t".into(),
            lines: vec![Line { label: "l".into(), points: vec![(f64::NAN, 1.0)], colour: 0 }],
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("plots-empty-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = Figure::new(vec![c]).save(&dir.join("x")).unwrap_err();
        assert!(e.to_string().contains("nothing to draw"), "{e}");
        assert!(!dir.join("x.png").exists());
    }

    #[test]
    fn a_figure_is_written_as_png_and_svg() {
        let line = Line {
            label: "sin".into(),
            points: (0..100).map(|i| (i as f64, (i as f64 / 9.0).sin())).collect(),
            colour: 1,
        };
        let c = Chart {
            title: "Sine".into(),
            x_label: "t (s)".into(),
            y_label: "y (m)".into(),
            lines: vec![line],
            bands: vec![Band { label: "band".into(), lo: -0.5, hi: 0.5 }],
            spreads: vec![Spread { points: (0..100).map(|i| (i as f64, -0.2, 1.2)).collect(), colour: 1 }],
            legend_lower_right: false,
            equal_aspect: false,
        };
        let dir = std::env::temp_dir().join(format!("plots-ok-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = Figure::new(vec![c.clone(), c]).save(&dir.join("sine")).unwrap();
        assert_eq!(files.len(), 2);
        let svg = std::fs::read_to_string(&files[1]).unwrap();
        assert!(svg.contains("Sine") && svg.contains("t (s)"));
        assert!(std::fs::metadata(&files[0]).unwrap().len() > 10_000);
    }
}
