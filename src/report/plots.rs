//! Trajectory and time-series plots, written as PNG and SVG with `plotters`.
//!
//! Text is drawn with DejaVu Sans embedded in the binary (`fonts/`, Bitstream Vera licence), so
//! plotting needs no system fonts.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("{path}: {message}")]
    Draw { path: String, message: String },
}

const FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
const SIZE: (u32, u32) = (900, 760);

pub(crate) fn register_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The embedded font is fixed at build time and a test renders with it.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Something drawable on any plotters backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// A 3-D polyline to plot, with its legend label.
pub struct Line3<'a> {
    pub label: &'a str,
    pub points: &'a [[f64; 3]],
    pub color: RGBColor,
}

struct Trajectory3d<'a> {
    caption: String,
    ranges: [std::ops::Range<f64>; 3],
    lines: &'a [Line3<'a>],
}

impl Figure for Trajectory3d<'_> {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let [rx, ry, rz] = self.ranges.clone();
        let mut chart = ChartBuilder::on(&root)
            .caption(&self.caption, ("sans-serif", 20))
            .margin(16)
            .build_cartesian_3d(rx, ry, rz)?;
        chart.with_projection(|mut p| {
            p.yaw = 0.65;
            p.pitch = 0.35;
            p.scale = 0.85;
            p.into_matrix()
        });
        chart
            .configure_axes()
            .max_light_lines(4)
            .label_style(("sans-serif", 13))
            .draw()?;
        for l in self.lines {
            let color = l.color;
            chart
                .draw_series(LineSeries::new(
                    l.points.iter().map(|p| (p[0], p[1], p[2])),
                    color.stroke_width(2),
                ))?
                .label(l.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .draw_series(std::iter::once(Circle::new(
                (0.0, 0.0, 0.0),
                5,
                BLACK.filled(),
            )))?
            .label("target centre")
            .legend(|(x, y)| Circle::new((x + 10, y), 4, BLACK.filled()));
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    }
}

/// Draws `lines` in 3-D with equal axis scales, into `<stem>.png` and `<stem>.svg`.
/// `axes` names the data's three coordinates; plotters draws the second one vertical.
pub fn plot_trajectory_3d(
    stem: &Path,
    title: &str,
    axes: [&str; 3],
    lines: &[Line3],
) -> Result<(), PlotError> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in lines.iter().flat_map(|l| l.points) {
        for i in 0..3 {
            lo[i] = lo[i].min(p[i]).min(0.0);
            hi[i] = hi[i].max(p[i]).max(0.0);
        }
    }
    let half = (0..3).map(|i| 0.5 * (hi[i] - lo[i])).fold(1e-3, f64::max) * 1.05;
    let range = |i: usize| {
        let c = 0.5 * (hi[i] + lo[i]);
        (c - half)..(c + half)
    };
    let figure = Trajectory3d {
        caption: format!("{title}  [{} →, {} ↑, {} ↗; m]", axes[0], axes[1], axes[2]),
        ranges: [range(0), range(1), range(2)],
        lines,
    };
    render_both(stem, &figure)
}

/// A series of (x, y) points for [`plot_series`].
pub struct Series<'a> {
    pub label: &'a str,
    pub points: &'a [(f64, f64)],
    pub color: RGBColor,
}

/// A right-hand axis for [`plot_series`]: its label, range and series.
pub struct SecondaryAxis<'a> {
    pub label: &'a str,
    pub range: std::ops::Range<f64>,
    pub series: &'a [Series<'a>],
}

struct SeriesChart<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [Series<'a>],
    secondary: Option<&'a SecondaryAxis<'a>>,
}

fn legend_line(color: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
}

impl Figure for SeriesChart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in self.series.iter().flat_map(|s| s.points) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        let pad = ((y1 - y0) * 0.05).max(1e-6);
        let x_range = x0..x1.max(x0 + 1e-9);
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(self.title, ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .right_y_label_area_size(if self.secondary.is_some() { 64 } else { 0 })
            .build_cartesian_2d(x_range.clone(), (y0 - pad)..(y1 + pad))?
            .set_secondary_coord(
                x_range,
                self.secondary.map_or(0.0..1.0, |a| a.range.clone()),
            );
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .label_style(("sans-serif", 13))
            .draw()?;
        for s in self.series {
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    s.color.stroke_width(2),
                ))?
                .label(s.label)
                .legend(legend_line(s.color));
        }
        if let Some(axis) = self.secondary {
            chart
                .configure_secondary_axes()
                .y_desc(axis.label)
                .label_style(("sans-serif", 13))
                .draw()?;
            for s in axis.series {
                chart
                    .draw_secondary_series(LineSeries::new(
                        s.points.iter().copied(),
                        s.color.stroke_width(2),
                    ))?
                    .label(s.label)
                    .legend(legend_line(s.color));
            }
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    }
}

/// Draws 2-D series (and optionally a second y axis on the right) into `<stem>.png` and
/// `<stem>.svg`.
pub fn plot_series(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    secondary: Option<&SecondaryAxis>,
) -> Result<(), PlotError> {
    render_both(
        stem,
        &SeriesChart {
            title,
            x_label,
            y_label,
            series,
            secondary,
        },
    )
}

fn render_both(stem: &Path, figure: &impl Figure) -> Result<(), PlotError> {
    register_font();
    let svg_path = stem.with_extension("svg");
    let png_path = stem.with_extension("png");
    let err = |p: &Path, e: Box<dyn std::error::Error>| PlotError::Draw {
        path: p.display().to_string(),
        message: e.to_string(),
    };
    figure
        .draw(SVGBackend::new(&svg_path, SIZE).into_drawing_area())
        .map_err(|e| err(&svg_path, e))?;
    let mut buf = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    figure
        .draw(BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area())
        .map_err(|e| err(&png_path, e))?;
    image::save_buffer(
        &png_path,
        &buf,
        SIZE.0,
        SIZE.1,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| err(&png_path, Box::new(e)))?;
    Ok(())
}
