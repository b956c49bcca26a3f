//! The experiments' figures, drawn with plotters into SVG (text as <text>: no font is
//! needed to write them; the viewer renders it). Each figure is a column of panels of
//! lines, each line solid or dashed, with a legend.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

pub type Error = Box<dyn std::error::Error>;

/// One line of a panel.
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
}

impl Line {
    pub fn solid(label: &str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            dashed: false,
        }
    }

    pub fn dashed(label: &str, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, color, points)
        }
    }
}

/// Groups of bars: for each series (label, colour), one value per group.
pub struct Bars {
    pub groups: Vec<String>,
    pub series: Vec<(String, RGBColor, Vec<f64>)>,
}

/// One panel: a title, axis labels and its lines (or bars). `equal` keeps x and y to one
/// scale (ellipses).
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub bars: Option<Bars>,
    pub equal: bool,
}

impl Panel {
    pub fn new(title: &str, x_label: &str, y_label: &str, lines: Vec<Line>) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            lines,
            bars: None,
            equal: false,
        }
    }

    pub fn bars(title: &str, y_label: &str, bars: Bars) -> Self {
        Self {
            bars: Some(bars),
            ..Self::new(title, "", y_label, vec![])
        }
    }
}

/// Colours that stay apart in print.
pub const BLUE_: RGBColor = RGBColor(31, 119, 180);
pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
pub const GREEN_: RGBColor = RGBColor(44, 160, 44);
pub const RED_: RGBColor = RGBColor(214, 39, 40);
pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
pub const BROWN: RGBColor = RGBColor(140, 86, 75);
pub const PINK: RGBColor = RGBColor(227, 119, 194);
pub const GREY: RGBColor = RGBColor(127, 127, 127);
pub const BLACK_: RGBColor = RGBColor(0, 0, 0);
pub const PALETTE: [RGBColor; 8] = [BLUE_, ORANGE, GREEN_, RED_, PURPLE, BROWN, PINK, GREY];

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

fn draw_bars(area: &DrawingArea<SVGBackend, Shift>, p: &Panel, b: &Bars) -> Result<(), Error> {
    let top = b
        .series
        .iter()
        .flat_map(|s| s.2.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-12)
        * 1.15;
    let n = b.groups.len();
    let width = 0.8 / b.series.len().max(1) as f64;
    let groups = b.groups.clone();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..top)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&move |x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < groups.len() {
                groups[i as usize].clone()
            } else {
                String::new()
            }
        })
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 12))
        .draw()?;
    for (k, (label, color, values)) in b.series.iter().enumerate() {
        let color = *color;
        let x0 = -0.4 + k as f64 * width;
        chart
            .draw_series(values.iter().enumerate().map(|(g, v)| {
                let x = g as f64 + x0;
                Rectangle::new([(x, 0.0), (x + width * 0.9, v.max(0.0))], color.filled())
            }))?
            .label(label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
        // The value above each bar: a bar near 0 is still read.
        chart.draw_series(values.iter().enumerate().map(|(g, v)| {
            Text::new(
                format!("{v:.3}"),
                (g as f64 + x0, v.max(0.0) + top * 0.02),
                ("sans-serif", 11),
            )
        }))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn draw_panel(area: &DrawingArea<SVGBackend, Shift>, p: &Panel) -> Result<(), Error> {
    if let Some(b) = &p.bars {
        return draw_bars(area, p, b);
    }
    let xs = || p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.0));
    let ys = || p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.1));
    let (mut x0, mut x1) = range(xs());
    let (mut y0, mut y1) = range(ys());
    if p.equal {
        let r = (x1 - x0).max(y1 - y0) / 2.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1, y0, y1) = (cx - r, cx + r, cy - r, cy + r);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 12))
        .draw()?;
    for l in &p.lines {
        let style = l.color.stroke_width(2);
        let color = l.color;
        if l.dashed {
            chart
                .draw_series(DashedLineSeries::new(l.points.iter().copied(), 6, 4, style))?
                .label(l.label.as_str())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (7, 0)], color.stroke_width(2))
                        + PathElement::new(vec![(12, 0), (19, 0)], color.stroke_width(2))
                });
        } else {
            chart
                .draw_series(LineSeries::new(l.points.iter().copied(), style))?
                .label(l.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 19, y)], color.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 12))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// A figure of `panels` in `rows` x `cols`, titled, written to `path`.
pub fn figure(
    path: &Path,
    title: &str,
    rows: usize,
    cols: usize,
    panels: &[Panel],
) -> Result<(), Error> {
    let width = if cols == 1 { 900 } else { 480 * cols as u32 };
    let size = (width, 300 * rows as u32 + 40);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 20))?;
        for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
            draw_panel(area, p)?;
        }
        root.present()?;
    }
    std::fs::write(path, svg).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// PNG copies of the SVG figures `names` in `out`, rendered by rsvg-convert (librsvg) where
/// it is installed: plotters draws PNG only with a font library, while its SVG needs none.
/// Returns the PNG files written, or None without the renderer.
pub fn png_copies(out: &Path, names: &[&str]) -> Result<Option<Vec<String>>, Error> {
    let mut written = vec![];
    for name in names {
        let svg = out.join(name);
        let png = svg.with_extension("png");
        let run = std::process::Command::new("rsvg-convert")
            .arg(&svg)
            .arg("-o")
            .arg(&png)
            .output();
        match run {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("rsvg-convert {}: {e}", svg.display()).into()),
            Ok(o) if !o.status.success() => {
                return Err(format!(
                    "rsvg-convert {}: {}",
                    svg.display(),
                    String::from_utf8_lossy(&o.stderr).trim()
                )
                .into())
            }
            Ok(_) => written.push(png.file_name().unwrap_or_default().to_string_lossy().into()),
        }
    }
    Ok(Some(written))
}

/// Renders `names` to PNG where possible and says on stderr what was done.
pub fn with_png(out: &Path, names: &[&str]) -> Result<Vec<String>, Error> {
    match png_copies(out, names)? {
        Some(p) => Ok(p),
        None => {
            eprintln!("teleimp experiment: no rsvg-convert on PATH: SVG only (apt install librsvg2-bin for PNG copies)");
            Ok(vec![])
        }
    }
}
