//! # washout-plot
//!
//! Figures a reader would rather look at than read: stacked time-response panels (measured vs
//! predicted output, θ/v/u traces), and pole maps with the unit circle. PNG or SVG by the file
//! extension. The DejaVu Sans font is bundled (`assets/`, with its license), so text renders
//! on a machine without fonts. Files are written atomically (temporary file, then rename).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Plot errors.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot plot to {path}: {msg}")]
    Draw { path: String, msg: String },
    #[error("unsupported plot file extension for {0} (use .png or .svg)")]
    Extension(String),
    #[error("nothing to plot: {0}")]
    Empty(String),
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

/// One panel (subplot) of stacked time responses.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub ylabel: String,
    pub series: Vec<Series>,
}

const FONT: &str = "sans-serif";
const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(0, 0, 0),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];

fn register_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The bundled font is valid; a failure here would only mean it was registered already.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf"));
    });
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

enum Kind {
    Png,
    Svg,
}

fn kind(path: &Path) -> Result<Kind, PlotError> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
    {
        Some(e) if e == "png" => Ok(Kind::Png),
        Some(e) if e == "svg" => Ok(Kind::Svg),
        _ => Err(PlotError::Extension(path.display().to_string())),
    }
}

/// Checks that `path` has an extension this crate can write (.png or .svg), before any work.
pub fn check_extension(path: &Path) -> Result<(), PlotError> {
    kind(path).map(|_| ())
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp.{ext}", std::process::id()))
}

/// Renders with `draw` into `path` (PNG or SVG) of the given size, atomically.
fn render(
    path: &Path,
    size: (u32, u32),
    draw: impl Fn(&DrawingArea<SVGBackend, Shift>) -> Result<(), String>,
    draw_png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    register_font();
    let tmp = temp_path(path);
    let result = match kind(path)? {
        Kind::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                draw(&root).map_err(|e| err(path, e))?;
                root.present().map_err(|e| err(path, e))?;
            }
            std::fs::write(&tmp, text).map_err(|e| err(path, e))
        }
        Kind::Png => {
            let root = BitMapBackend::new(&tmp, size).into_drawing_area();
            draw_png(&root).map_err(|e| err(path, e))?;
            root.present().map_err(|e| err(path, e))
        }
    };
    if let Err(e) = result.and_then(|_| std::fs::rename(&tmp, path).map_err(|e| err(path, e))) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    Ok(())
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-12 * (1.0 + hi.abs()) {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    panels: &[Panel],
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root.titled(title, (FONT, 22)).map_err(|e| e.to_string())?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (x0, x1) = range(panel.series.iter().flat_map(|s| s.x.iter().copied()));
        let (y0, y1) = range(panel.series.iter().flat_map(|s| s.y.iter().copied()));
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (FONT, 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(&panel.ylabel)
            .label_style((FONT, 12))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, s) in panel.series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(
                    s.x.iter()
                        .zip(&s.y)
                        .filter(|(_, y)| y.is_finite())
                        .map(|(a, b)| (*a, *b)),
                    color.stroke_width(1),
                ))
                .map_err(|e| e.to_string())?
                .label(s.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 12))
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Stacked time-response panels sharing the x label, written to `path` (.png or .svg).
pub fn time_panels(path: &Path, title: &str, xlabel: &str, panels: &[Panel]) -> Result<(), PlotError> {
    if panels.is_empty() || panels.iter().all(|p| p.series.iter().all(|s| s.x.is_empty())) {
        return Err(PlotError::Empty(title.to_string()));
    }
    let size = (1000, 260 * panels.len() as u32 + 40);
    render(
        path,
        size,
        |r| draw_panels(r, title, xlabel, panels),
        |r| draw_panels(r, title, xlabel, panels),
    )
}

/// A set of poles (re, im) with a label, for [`pole_map`].
#[derive(Debug, Clone)]
pub struct PoleSet {
    pub label: String,
    pub poles: Vec<(f64, f64)>,
}

fn draw_poles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    sets: &[PoleSet],
    unit_circle: bool,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let all = || sets.iter().flat_map(|s| s.poles.iter().copied());
    let (mut x0, mut x1) = range(all().map(|p| p.0));
    let (mut y0, mut y1) = range(all().map(|p| p.1));
    if unit_circle {
        x0 = x0.min(-1.1);
        x1 = x1.max(1.1);
        y0 = y0.min(-1.1);
        y1 = y1.max(1.1);
    }
    // Equal aspect: widen the smaller span.
    let (cx, cy, half) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0, ((x1 - x0).max(y1 - y0)) / 2.0);
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 18))
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(50)
        .build_cartesian_2d((cx - half)..(cx + half), (cy - half)..(cy + half))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("Re")
        .y_desc("Im")
        .label_style((FONT, 12))
        .draw()
        .map_err(|e| e.to_string())?;
    if unit_circle {
        let circle = (0..=360).map(|k| {
            let a = (k as f64).to_radians();
            (a.cos(), a.sin())
        });
        chart
            .draw_series(LineSeries::new(circle, BLACK.mix(0.4)))
            .map_err(|e| e.to_string())?;
    }
    for (i, s) in sets.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(
                s.poles
                    .iter()
                    .map(|&(x, y)| Cross::new((x, y), 5, color.stroke_width(2))),
            )
            .map_err(|e| e.to_string())?
            .label(s.label.clone())
            .legend(move |(x, y)| Cross::new((x + 8, y), 5, color.stroke_width(2)));
    }
    // Upper left: discrete poles crowd near z = 1, on the right.
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 12))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// A pole map (crosses), with the unit circle for discrete-time poles.
pub fn pole_map(path: &Path, title: &str, sets: &[PoleSet], unit_circle: bool) -> Result<(), PlotError> {
    render(
        path,
        (640, 640),
        |r| draw_poles(r, title, sets, unit_circle),
        |r| draw_poles(r, title, sets, unit_circle),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_text() {
        let dir = std::env::temp_dir().join(format!("washout-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let x: Vec<f64> = (0..200).map(|k| k as f64 * 0.02).collect();
        let panel = Panel {
            title: "theta".into(),
            ylabel: "rad".into(),
            series: vec![Series {
                label: "measured".into(),
                x: x.clone(),
                y: x.iter().map(|t| t.sin()).collect(),
            }],
        };
        for ext in ["png", "svg"] {
            let p = dir.join(format!("t.{ext}"));
            time_panels(&p, "test", "time (s)", std::slice::from_ref(&panel)).unwrap();
            let bytes = std::fs::read(&p).unwrap();
            assert!(bytes.len() > 1000, "{ext}: {} bytes", bytes.len());
            if ext == "png" {
                assert_eq!(&bytes[1..4], b"PNG");
            } else {
                let s = String::from_utf8(bytes).unwrap();
                assert!(s.contains("measured") && s.contains("<svg"));
            }
            let q = dir.join(format!("p.{ext}"));
            pole_map(
                &q,
                "poles",
                &[PoleSet {
                    label: "model".into(),
                    poles: vec![(0.9, 0.1), (0.9, -0.1)],
                }],
                true,
            )
            .unwrap();
            assert!(std::fs::metadata(&q).unwrap().len() > 500);
        }
        assert!(matches!(
            time_panels(&dir.join("t.txt"), "x", "t", &[panel]),
            Err(PlotError::Extension(_))
        ));
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
            .collect();
        assert!(leftovers.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
