//! Plot helpers on plotters (bitmap and SVG backends, no system fonts): a
//! line chart of time series and a panel grid of heat maps with a shared
//! colour bar.
//!
//! Text needs a font: DejaVu Sans is embedded from `benches/assets/` (its
//! licence is `benches/assets/DejaVuSans-LICENSE.txt`) and registered once as
//! `"sans-serif"` before anything is drawn. The file extension of the output
//! path picks the backend: `.svg` writes SVG, anything else PNG.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;
use std::sync::Once;

/// The embedded DejaVu Sans.
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// A plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

impl PlotError {
    fn new(path: &Path, message: impl ToString) -> Self {
        Self {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}

/// Registers the embedded font as `"sans-serif"` (idempotent; every helper
/// calls it).
pub fn ensure_font() {
    REGISTER.call_once(|| {
        // The bytes are a valid TrueType font checked in the tests; if
        // registration failed anyway, text would be missing, not wrong.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Ten distinguishable line colours (Tableau 10), cycled by series index.
pub const SERIES_COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Size of [`line_chart`] images, pixels.
pub const LINE_CHART_SIZE: (u32, u32) = (1000, 600);

fn is_svg(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"))
}

/// Range of the finite values among `values`, widened when empty or flat.
fn finite_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + hi.abs()) {
        let pad = 0.5 * (1.0 + hi.abs()) * 1e-3;
        return (lo - pad, hi + pad);
    }
    let pad = 0.03 * (hi - lo);
    (lo - pad, hi + pad)
}

/// A line chart of several series `(name, points)` against a shared x axis
/// (time series of figs. 6-10: `x` in s). Non-finite points are skipped.
/// Writes PNG (or SVG for a `.svg` path) of [`LINE_CHART_SIZE`].
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, &[(f64, f64)])],
) -> Result<(), PlotError> {
    ensure_font();
    let result = if is_svg(path) {
        draw_lines(
            SVGBackend::new(path, LINE_CHART_SIZE).into_drawing_area(),
            title,
            x_label,
            y_label,
            series,
        )
    } else {
        draw_lines(
            BitMapBackend::new(path, LINE_CHART_SIZE).into_drawing_area(),
            title,
            x_label,
            y_label,
            series,
        )
    };
    result.map_err(|m| PlotError::new(path, m))
}

fn draw_lines<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, &[(f64, f64)])],
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let (x0, x1) = finite_range(
        series
            .iter()
            .flat_map(|(_, s)| s.iter().filter(finite).map(|p| p.0)),
    );
    let (y0, y1) = finite_range(
        series
            .iter()
            .flat_map(|(_, s)| s.iter().filter(finite).map(|p| p.1)),
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(18)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for (k, (name, points)) in series.iter().enumerate() {
        let colour = SERIES_COLOURS[k % SERIES_COLOURS.len()];
        chart
            .draw_series(LineSeries::new(
                points.iter().filter(finite).copied(),
                colour.stroke_width(2),
            ))
            .map_err(err)?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    if series.len() > 1 || series.first().is_some_and(|(n, _)| !n.is_empty()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// Viridis, by linear interpolation between nine of its stops; `t` in [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let lerp = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// One panel of [`heat_maps`]: an `nx × ny` grid of cells over
/// `x_range × y_range`, row-major from the bottom (`values[iy * nx + ix]`);
/// `None` cells are drawn in [`HeatMapStyle::missing`].
#[derive(Clone, Copy, Debug)]
pub struct HeatPanel<'a> {
    /// Panel caption.
    pub title: &'a str,
    /// Cell values.
    pub values: &'a [Option<f64>],
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
}

/// What the panels of [`heat_maps`] share.
#[derive(Clone, Debug)]
pub struct HeatMapStyle<'a> {
    /// Figure title.
    pub title: &'a str,
    /// x axis label.
    pub x_label: &'a str,
    /// y axis label.
    pub y_label: &'a str,
    /// Range of the cell centres along x (first to last).
    pub x_range: (f64, f64),
    /// Range of the cell centres along y.
    pub y_range: (f64, f64),
    /// Colour bar label.
    pub colour_label: &'a str,
    /// Values mapped to the ends of the colour scale (`None`: the data's).
    pub colour_range: Option<(f64, f64)>,
    /// Map log10 of the values (all must be > 0) instead of the values.
    pub log_colour: bool,
    /// Colour of `None` cells.
    pub missing: RGBColor,
    /// Panels per row.
    pub columns: usize,
}

impl Default for HeatMapStyle<'_> {
    fn default() -> Self {
        Self {
            title: "",
            x_label: "x",
            y_label: "y",
            x_range: (0.0, 1.0),
            y_range: (0.0, 1.0),
            colour_label: "",
            colour_range: None,
            log_colour: false,
            missing: RGBColor(215, 215, 215),
            columns: 3,
        }
    }
}

/// A grid of heat-map panels sharing axes and one colour bar (workspace
/// slices, paper fig. 4). PNG, or SVG for a `.svg` path.
pub fn heat_maps(
    path: &Path,
    style: &HeatMapStyle<'_>,
    panels: &[HeatPanel<'_>],
) -> Result<(), PlotError> {
    ensure_font();
    if panels.is_empty()
        || panels
            .iter()
            .any(|p| p.values.len() != p.nx * p.ny || p.nx == 0 || p.ny == 0)
    {
        return Err(PlotError::new(
            path,
            "heat map panels must be non-empty nx × ny grids",
        ));
    }
    let columns = style.columns.clamp(1, panels.len());
    let rows = panels.len().div_ceil(columns);
    let (panel_w, panel_h) = (420u32, 400u32);
    let size = (panel_w * columns as u32 + 180, panel_h * rows as u32 + 70);
    let result = if is_svg(path) {
        draw_heat(
            SVGBackend::new(path, size).into_drawing_area(),
            style,
            panels,
            columns,
            rows,
        )
    } else {
        draw_heat(
            BitMapBackend::new(path, size).into_drawing_area(),
            style,
            panels,
            columns,
            rows,
        )
    };
    result.map_err(|m| PlotError::new(path, m))
}

fn draw_heat<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    style: &HeatMapStyle<'_>,
    panels: &[HeatPanel<'_>],
    columns: usize,
    rows: usize,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(style.title, ("sans-serif", 26)).map_err(err)?;
    let (w, _) = root.dim_in_pixel();
    let (grid_area, bar_area) = root.split_horizontally(w.saturating_sub(180));
    let map = |v: f64| if style.log_colour { v.log10() } else { v };
    let (c0, c1) = match style.colour_range {
        Some((a, b)) => (map(a), map(b)),
        None => {
            let r = finite_range(
                panels
                    .iter()
                    .flat_map(|p| p.values.iter().flatten().map(|v| map(*v))),
            );
            (r.0, r.1)
        }
    };
    let span = if c1 > c0 { c1 - c0 } else { 1.0 };
    let colour = |v: f64| viridis((map(v) - c0) / span);
    // Cell edges: centres ± half a step.
    let half = |(a, b): (f64, f64), n: usize| {
        if n > 1 {
            0.5 * (b - a) / (n - 1) as f64
        } else {
            0.5
        }
    };
    for (area, panel) in grid_area.split_evenly((rows, columns)).iter().zip(panels) {
        let (hx, hy) = (half(style.x_range, panel.nx), half(style.y_range, panel.ny));
        let (x0, x1) = (style.x_range.0 - hx, style.x_range.1 + hx);
        let (y0, y1) = (style.y_range.0 - hy, style.y_range.1 + hy);
        let mut chart = ChartBuilder::on(area)
            .caption(panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(style.x_label)
            .y_desc(style.y_label)
            .x_labels(5)
            .y_labels(5)
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        let step =
            |(a, b): (f64, f64), n: usize| if n > 1 { (b - a) / (n - 1) as f64 } else { 0.0 };
        let (sx, sy) = (step(style.x_range, panel.nx), step(style.y_range, panel.ny));
        chart
            .draw_series(
                (0..panel.ny)
                    .flat_map(|iy| (0..panel.nx).map(move |ix| (ix, iy)))
                    .map(|(ix, iy)| {
                        let (cx, cy) = (
                            style.x_range.0 + sx * ix as f64,
                            style.y_range.0 + sy * iy as f64,
                        );
                        let fill = match panel.values[iy * panel.nx + ix] {
                            Some(v) if v.is_finite() && (!style.log_colour || v > 0.0) => colour(v),
                            _ => style.missing,
                        };
                        Rectangle::new([(cx - hx, cy - hy), (cx + hx, cy + hy)], fill.filled())
                    }),
            )
            .map_err(err)?;
    }
    // Colour bar.
    let mut bar = ChartBuilder::on(&bar_area)
        .margin_top(40)
        .margin_bottom(50)
        .margin_left(30)
        .margin_right(10)
        .y_label_area_size(75)
        .build_cartesian_2d(0.0..1.0, c0..(c0 + span))
        .map_err(err)?;
    let label = if style.log_colour {
        format!("log10 {}", style.colour_label)
    } else {
        style.colour_label.to_string()
    };
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(label)
        .y_labels(6)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    let n = 100;
    bar.draw_series((0..n).map(|k| {
        let (a, b) = (
            c0 + span * k as f64 / n as f64,
            c0 + span * (k + 1) as f64 / n as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis((k as f64 + 0.5) / n as f64).filled(),
        )
    }))
    .map_err(err)?;
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_font_parses() {
        assert!(ab_glyph_font_ok(FONT));
    }

    fn ab_glyph_font_ok(bytes: &'static [u8]) -> bool {
        plotters::style::register_font("apm-test-font", FontStyle::Normal, bytes).is_ok()
    }

    #[test]
    fn viridis_ends() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(f64::NAN), RGBColor(68, 1, 84));
    }

    #[test]
    fn writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("apm-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a: Vec<(f64, f64)> = (0..50)
            .map(|k| (k as f64 * 0.1, (k as f64 * 0.1).sin()))
            .collect();
        let b: Vec<(f64, f64)> = (0..50).map(|k| (k as f64 * 0.1, f64::NAN)).collect();
        for name in ["lines.png", "lines.svg"] {
            line_chart(
                &dir.join(name),
                "t",
                "time (s)",
                "y",
                &[("sin", &a), ("nan", &b)],
            )
            .unwrap();
            assert!(std::fs::metadata(dir.join(name)).unwrap().len() > 1000);
        }
        let values: Vec<Option<f64>> = (0..12)
            .map(|k| if k % 5 == 0 { None } else { Some(k as f64) })
            .collect();
        let panel = HeatPanel {
            title: "p",
            values: &values,
            nx: 4,
            ny: 3,
        };
        let style = HeatMapStyle {
            title: "heat",
            ..HeatMapStyle::default()
        };
        heat_maps(&dir.join("heat.png"), &style, &[panel, panel]).unwrap();
        assert!(heat_maps(
            &dir.join("bad.png"),
            &style,
            &[HeatPanel { nx: 5, ..panel }]
        )
        .is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
