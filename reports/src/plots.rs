//! Figures drawn with plotters, each saved as PNG and SVG.
//!
//! Text uses DejaVu Sans, committed in `reports/assets/` and registered with plotters'
//! ab_glyph renderer on first use ([`register_font`]): without a registered font the bitmap
//! backend panics on text, and system font libraries are not needed. The PNG is drawn into an
//! RGB buffer and encoded with `image`; the SVG is drawn into a string.
//!
//! All figures are [`XyChart`]s: named series of (x, y) points drawn as lines, markers or both.
//! The data of each figure is gathered in [`crate::figures`].

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::ReportError;
use crate::results_io::write_atomic;

/// The embedded font (DejaVu Sans; license in `reports/assets/DejaVuSans.LICENSE`).
pub static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The family name the figures use.
pub const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font once; later calls return the first result.
pub fn register_font() -> Result<(), ReportError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES)
            .map_err(|_| "the embedded DejaVu Sans font does not parse".to_string())
    })
    .clone()
    .map_err(|message| ReportError::Plot {
        path: PathBuf::from("reports/assets/DejaVuSans.ttf"),
        message,
    })
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mark {
    Line,
    Points,
    LinePoints,
    /// A dashed line (the analytic curves).
    Dashed,
}

/// One named series.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub mark: Mark,
}

impl Series {
    /// A series; non-finite points are dropped.
    #[must_use]
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>, mark: Mark) -> Self {
        Self {
            name: name.into(),
            points: points
                .into_iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect(),
            mark,
        }
    }
}

/// An x-y chart: title, axis labels, series.
#[derive(Clone, Debug)]
pub struct XyChart {
    /// File stem under `plots/`.
    pub name: String,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Pixel size of the PNG and of the SVG canvas.
    pub size: (u32, u32),
}

/// The colours of the series, in order (colour-blind safe: Okabe-Ito).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(0, 114, 178),
    RGBColor(204, 121, 167),
    RGBColor(240, 228, 66),
];

/// Default figure size, pixels.
pub const DEFAULT_SIZE: (u32, u32) = (800, 500);

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    if span <= 1e-12 {
        let pad = (lo.abs() * 0.1).max(1.0);
        return (lo - pad, hi + pad);
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

impl XyChart {
    /// The x and y ranges covering every point, padded by 5%.
    #[must_use]
    pub fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        let pts = self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        (padded(x0, x1), padded(y0, y1))
    }

    /// Whether there is anything to draw.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.series.iter().all(|s| s.points.is_empty())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let ((x0, x1), (y0, y1)) = self.ranges();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT_FAMILY, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style((FONT_FAMILY, 14))
            .axis_desc_style((FONT_FAMILY, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        for (i, s) in self.series.iter().enumerate() {
            let colour = PALETTE[i % PALETTE.len()];
            let style = ShapeStyle::from(&colour).stroke_width(2);
            let pts = s.points.clone();
            match s.mark {
                Mark::Line | Mark::LinePoints => {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), style))
                        .map_err(e)?
                        .label(s.name.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                    if s.mark == Mark::LinePoints {
                        chart
                            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                            .map_err(e)?;
                    }
                }
                Mark::Dashed => {
                    chart
                        .draw_series(DashedLineSeries::new(pts.clone(), 8, 5, style))
                        .map_err(e)?
                        .label(s.name.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                }
                Mark::Points => {
                    chart
                        .draw_series(pts.iter().map(|&p| TriangleMarker::new(p, 6, colour.filled())))
                        .map_err(e)?
                        .label(s.name.clone())
                        .legend(move |(x, y)| TriangleMarker::new((x + 10, y), 6, colour.filled()));
                }
            }
        }
        chart
            .configure_series_labels()
            .label_font((FONT_FAMILY, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
        Ok(())
    }

    /// The PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>, ReportError> {
        register_font()?;
        let (w, h) = self.size;
        let mut buf = vec![0u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            self.draw(&root).map_err(|m| self.err("png", m))?;
        }
        encode_png_rgb(w, h, buf).map_err(|m| self.err("png", m))
    }

    /// The SVG text.
    pub fn to_svg(&self) -> Result<String, ReportError> {
        register_font()?;
        let mut s = String::new();
        {
            let root = SVGBackend::with_string(&mut s, self.size).into_drawing_area();
            self.draw(&root).map_err(|m| self.err("svg", m))?;
        }
        Ok(s)
    }

    fn err(&self, ext: &str, message: String) -> ReportError {
        ReportError::Plot {
            path: PathBuf::from(format!("{}.{ext}", self.name)),
            message,
        }
    }

    /// Writes `DIR/NAME.png` and `DIR/NAME.svg`; returns both paths.
    pub fn save(&self, dir: &Path) -> Result<[PathBuf; 2], ReportError> {
        let png = dir.join(format!("{}.png", self.name));
        let svg = dir.join(format!("{}.svg", self.name));
        write_atomic(&png, &self.to_png()?)?;
        write_atomic(&svg, self.to_svg()?.as_bytes())?;
        Ok([png, svg])
    }
}

/// Encodes an RGB buffer as PNG.
pub fn encode_png_rgb(w: u32, h: u32, buf: Vec<u8>) -> Result<Vec<u8>, String> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&buf, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
}
