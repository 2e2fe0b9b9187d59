//! Every picture's drawing, on plotters: the line charts of a run and of an experiment (success
//! per target against updates, the L-SA diagnostics of SPEC §5, bands over seeds), and the
//! caption lines of `actor eval --video`'s films.
//!
//! Text is a plotters element of ours, [`Label`], laid out and rasterised with `ab_glyph` from
//! an embedded font (Noto Sans, compiled in, so no font file is needed on the machine).
//! plotters' own `ab_glyph` text drops each glyph's side bearing and rounds the pen position
//! per glyph, which spaces letters unevenly ("overa ll"); [`Label`] places every glyph at its
//! outline's own bounds.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use image::{Rgb, RgbImage};
use plotters::element::{Drawable, PointCollection};
use plotters::prelude::*;
use plotters_backend::{BackendCoord, DrawingErrorKind};

/// One line of a chart, optionally with a band around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// (x, y) points in x order; a NaN y breaks the line.
    pub points: Vec<(f64, f64)>,
    /// The band's (lower, upper) ends at each point (same length as `points`): mean ± std,
    /// or an interval.
    pub band: Option<Vec<(f64, f64)>>,
}

/// A line chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Chart {
    /// Drawn above the plot.
    pub title: String,
    /// Under the x axis.
    pub x_label: String,
    /// Left of the y axis.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Fixed y range; fitted to the data when `None`.
    pub y_range: Option<(f64, f64)>,
}

/// What can go wrong drawing a picture.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The embedded font would not load (a broken build, not a user's mistake).
    #[error("the embedded font cannot be loaded")]
    Font,
    /// plotters refused to draw.
    #[error("cannot draw {what}: {message}")]
    Draw {
        /// The picture.
        what: String,
        /// plotters' words.
        message: String,
    },
    /// The PNG could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: image::ImageError,
    },
}

/// Width and height of a chart in pixels.
pub const SIZE: (u32, u32) = (960, 560);
/// Width of the legend column right of the plot, at most (it shrinks to the longest name).
const LEGEND_MAX: u32 = 300;
const LEGEND_SWATCH: i32 = 28;
/// Noto Sans Regular (Apache 2.0), from the `ttf-noto-sans` crate.
const FONT: &[u8] = ttf_noto_sans::REGULAR;

/// Colours of the lines, in order (a 10-colour palette that stays apart for colour-blind eyes
/// as far as 10 colours can).
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

const GRID: RGBColor = RGBColor(225, 225, 225);

/// The embedded font, parsed once per process.
fn font() -> Result<&'static FontRef<'static>, PlotError> {
    static FONT_REF: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT_REF
        .get_or_init(|| FontRef::try_from_slice(FONT).ok())
        .as_ref()
        .ok_or(PlotError::Font)
}

/// Where a [`Label`]'s anchor point is on its text's box, across and down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    /// The left (top) edge.
    Start,
    /// The middle.
    Middle,
    /// The right (bottom) edge.
    End,
}

impl Anchor {
    fn offset(self, extent: i32) -> i32 {
        match self {
            Anchor::Start => 0,
            Anchor::Middle => extent / 2,
            Anchor::End => extent,
        }
    }
}

/// One line of text as a plotters element: drawn at a point of the drawing area, anchored by
/// `across` × `down`, optionally turned a quarter anticlockwise (reading upwards).
#[derive(Debug, Clone)]
pub struct Label {
    at: BackendCoord,
    /// Coverage of each inked pixel, relative to the text box's top-left corner.
    pixels: Vec<(i32, i32, f32)>,
    /// Width and height of the text box (advance × line height).
    size: (i32, i32),
    colour: RGBColor,
    across: Anchor,
    down: Anchor,
    upwards: bool,
}

impl Label {
    /// `text` at `height` pixels (the line's ascent plus descent), in `colour`.
    pub fn new(
        text: &str,
        at: BackendCoord,
        height: f32,
        colour: RGBColor,
    ) -> Result<Label, PlotError> {
        let font = font()?;
        // ab_glyph's scale is the ascent-to-descent height in pixels.
        let scaled = font.as_scaled(PxScale::from(height));
        let baseline = scaled.ascent();
        let (mut caret, mut previous) = (0.0f32, None);
        let mut pixels = Vec::new();
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = previous {
                caret += scaled.kern(p, id);
            }
            let glyph = id.with_scale_and_position(scaled.scale(), point(caret, baseline));
            if let Some(outline) = font.outline_glyph(glyph) {
                let bounds = outline.px_bounds();
                let (x0, y0) = (bounds.min.x as i32, bounds.min.y as i32);
                outline.draw(|x, y, coverage| {
                    pixels.push((x0 + x as i32, y0 + y as i32, coverage));
                });
            }
            caret += scaled.h_advance(id);
            previous = Some(id);
        }
        let size = (
            caret.ceil() as i32,
            (scaled.ascent() - scaled.descent()).ceil() as i32,
        );
        Ok(Label {
            at,
            pixels,
            size,
            colour,
            across: Anchor::Start,
            down: Anchor::Start,
            upwards: false,
        })
    }

    /// Anchored at `across` × `down` of its box (as the reader sees it) instead of its top left.
    pub fn anchored(self, across: Anchor, down: Anchor) -> Label {
        Label {
            across,
            down,
            ..self
        }
    }

    /// Turned a quarter anticlockwise, so it reads upwards.
    pub fn upwards(self) -> Label {
        Label {
            upwards: true,
            ..self
        }
    }

    /// Width of the text in pixels.
    pub fn width(&self) -> i32 {
        self.size.0
    }

    /// Where each inked pixel lands, with its coverage.
    fn placed(&self, (x, y): BackendCoord) -> impl Iterator<Item = (i32, i32, f32)> + '_ {
        let (w, h) = self.size;
        let upwards = self.upwards;
        // The box as drawn: upwards, its width runs up the page and its height across.
        let (dx, dy) = if upwards {
            (self.across.offset(h), self.down.offset(w))
        } else {
            (self.across.offset(w), self.down.offset(h))
        };
        self.pixels.iter().map(move |&(px, py, c)| {
            if upwards {
                (x - dx + py, y - dy + (w - 1 - px), c)
            } else {
                (x - dx + px, y - dy + py, c)
            }
        })
    }
}

impl<'a> PointCollection<'a, BackendCoord> for &'a Label {
    type Point = &'a BackendCoord;
    type IntoIter = std::iter::Once<&'a BackendCoord>;

    fn point_iter(self) -> Self::IntoIter {
        std::iter::once(&self.at)
    }
}

impl<DB: DrawingBackend> Drawable<DB> for Label {
    fn draw<I: Iterator<Item = BackendCoord>>(
        &self,
        mut points: I,
        backend: &mut DB,
        _: (u32, u32),
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        let Some(at) = points.next() else {
            return Ok(());
        };
        for (x, y, coverage) in self.placed(at) {
            backend.draw_pixel(
                (x, y),
                self.colour.mix(coverage.min(1.0) as f64).to_backend_color(),
            )?;
        }
        Ok(())
    }
}

/// Tick positions between `lo` and `hi`: multiples of 1, 2 or 5 × 10^k, about five of them.
pub fn ticks(lo: f64, hi: f64) -> (Vec<f64>, f64) {
    let span = (hi - lo).max(f64::MIN_POSITIVE);
    let raw = span / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * magnitude);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    ((first..=last).map(|i| i as f64 * step).collect(), step)
}

/// A tick label: `12.5k`, `1.25M`, or a plain number with as many decimals as `step` needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let a = v.abs();
    if a >= 1e6 && step >= 1e4 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e3 && step >= 10.0 {
        format!("{}k", trim(format!("{:.2}", v / 1e3)))
    } else {
        let decimals = if step >= 1.0 {
            0
        } else {
            (-step.log10().floor()) as usize
        };
        trim(format!("{v:.decimals$}"))
    }
}

/// A point of a drawn line: x, y, and the band's lower and upper ends, all inside the plot.
type Point = (f64, f64, f64, f64);

/// The runs of consecutive finite points of `s` (a NaN breaks the line), each with its band
/// (the point itself where there is none), and with y kept inside `(lo, hi)` so nothing is
/// drawn outside the plot.
fn segments(s: &Series, (lo, hi): (f64, f64)) -> Vec<Vec<Point>> {
    let mut out = vec![Vec::new()];
    for (i, &(x, y)) in s.points.iter().enumerate() {
        let (b0, b1) = s.band.as_ref().map_or((y, y), |b| b[i]);
        if x.is_finite() && y.is_finite() {
            let inside = |v: f64| v.clamp(lo, hi);
            out.last_mut()
                .expect("never empty")
                .push((x, inside(y), inside(b0), inside(b1)));
        } else if !out.last().expect("never empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|run| !run.is_empty());
    out
}

impl Chart {
    /// The x range and y range the chart shows, or `None` when no point is finite.
    fn ranges(&self) -> Option<((f64, f64), (f64, f64))> {
        let finite = |v: &f64| v.is_finite();
        let xs: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .filter(finite)
            .collect();
        let ys: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| {
                s.points.iter().enumerate().flat_map(move |(i, p)| {
                    let (lo, hi) = s.band.as_ref().map_or((p.1, p.1), |b| b[i]);
                    [lo, hi, p.1]
                })
            })
            .filter(finite)
            .collect();
        if xs.is_empty() || ys.is_empty() {
            return None;
        }
        let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (xlo, mut xhi) = (min(&xs), max(&xs));
        if xhi <= xlo {
            xhi = xlo + 1.0;
        }
        let y = self.y_range.unwrap_or_else(|| {
            let (lo, hi) = (min(&ys), max(&ys));
            let pad = ((hi - lo) * 0.05).max(1e-9);
            (lo - pad, hi + pad)
        });
        Some(((xlo, xhi), y))
    }

    /// Draws the chart.
    pub fn render(&self) -> Result<RgbImage, PlotError> {
        let (w, h) = SIZE;
        let mut buffer = vec![255u8; (w * h * 3) as usize];
        self.draw(&mut buffer)?;
        Ok(RgbImage::from_raw(w, h, buffer).expect("the buffer is w × h × 3"))
    }

    fn draw(&self, buffer: &mut [u8]) -> Result<(), PlotError> {
        let what = format!("the chart '{}'", self.title);
        let e = |x: &dyn std::fmt::Display| PlotError::Draw {
            what: what.clone(),
            message: x.to_string(),
        };
        let ink = RGBColor(0, 0, 0);
        let root = BitMapBackend::with_buffer(buffer, SIZE).into_drawing_area();
        let title = Label::new(&self.title, (SIZE.0 as i32 / 2, 8), 28.0, ink)?;
        root.draw(&title.anchored(Anchor::Middle, Anchor::Start))
            .map_err(|x| e(&x))?;
        let legend: Vec<Label> = self
            .series
            .iter()
            .map(|s| Label::new(&s.name, (0, 0), 20.0, ink))
            .collect::<Result<_, _>>()?;
        let widest = legend.iter().map(Label::width).max().unwrap_or(0) as u32;
        let legend_width = (widest + LEGEND_SWATCH as u32 + 36).clamp(110, LEGEND_MAX);
        let (plot, side) = root
            .margin(44, 0, 0, 0)
            .split_horizontally(SIZE.0 - legend_width);

        let Some(((xlo, xhi), (ylo, yhi))) = self.ranges() else {
            let centre = ((SIZE.0 - legend_width) as i32 / 2, SIZE.1 as i32 / 2);
            let empty = Label::new("no data yet", centre, 22.0, ink)?;
            root.draw(&empty.anchored(Anchor::Middle, Anchor::Middle))
                .map_err(|x| e(&x))?;
            return root.present().map_err(|x| e(&x));
        };
        let (xt, xstep) = ticks(xlo, xhi);
        let (yt, ystep) = ticks(ylo, yhi);
        let mut chart = ChartBuilder::on(&plot)
            .margin_left(12)
            .margin_right(18)
            .margin_bottom(8)
            .x_label_area_size(62)
            .y_label_area_size(88)
            .build_cartesian_2d(xlo..xhi, ylo..yhi)
            .map_err(|x| e(&x))?;
        let grid = xt
            .iter()
            .map(|&t| vec![(t, ylo), (t, yhi)])
            .chain(yt.iter().map(|&t| vec![(xlo, t), (xhi, t)]));
        chart
            .draw_series(grid.map(|line| PathElement::new(line, GRID)))
            .map_err(|x| e(&x))?;

        for (k, s) in self.series.iter().enumerate() {
            let [r, g, b] = PALETTE[k % PALETTE.len()];
            let colour = RGBColor(r, g, b);
            for run in segments(s, (ylo, yhi)) {
                if s.band.is_some() && run.len() > 1 {
                    let band: Vec<(f64, f64)> = run
                        .iter()
                        .map(|&(x, _, _, upper)| (x, upper))
                        .chain(run.iter().rev().map(|&(x, _, lower, _)| (x, lower)))
                        .collect();
                    chart
                        .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.18))))
                        .map_err(|x| e(&x))?;
                }
                if let [(x, y, _, _)] = run[..] {
                    chart
                        .draw_series(std::iter::once(Circle::new((x, y), 3, colour.filled())))
                        .map_err(|x| e(&x))?;
                } else {
                    // Segment by segment: plotters joins a thick polyline's segments with
                    // mitres, which shoot far out of the plot at a noisy curve's sharp turns.
                    let pieces = run.windows(2).map(|w| {
                        PathElement::new(
                            vec![(w[0].0, w[0].1), (w[1].0, w[1].1)],
                            colour.stroke_width(2),
                        )
                    });
                    chart.draw_series(pieces).map_err(|x| e(&x))?;
                }
            }
        }
        for (k, name) in legend.into_iter().enumerate() {
            let [r, g, b] = PALETTE[k % PALETTE.len()];
            let y = 14 + 30 * k as i32;
            side.draw(&PathElement::new(
                vec![(6, y), (6 + LEGEND_SWATCH, y)],
                RGBColor(r, g, b).stroke_width(4),
            ))
            .map_err(|x| e(&x))?;
            side.draw(&Label {
                at: (14 + LEGEND_SWATCH, y),
                ..name.anchored(Anchor::Start, Anchor::Middle)
            })
            .map_err(|x| e(&x))?;
        }

        // Axes, ticks and their labels, in the root's pixels.
        let (left, bottom) = chart.backend_coord(&(xlo, ylo));
        let (right, top) = chart.backend_coord(&(xhi, yhi));
        let mut marks = vec![
            PathElement::new(vec![(left, bottom), (right, bottom)], ink.stroke_width(2)),
            PathElement::new(vec![(left, bottom), (left, top)], ink.stroke_width(2)),
        ];
        let mut labels = Vec::new();
        for &t in &xt {
            let (x, _) = chart.backend_coord(&(t, ylo));
            marks.push(PathElement::new(
                vec![(x, bottom), (x, bottom + 6)],
                ink.stroke_width(1),
            ));
            let label = Label::new(&tick_label(t, xstep), (x, bottom + 9), 19.0, ink)?;
            labels.push(label.anchored(Anchor::Middle, Anchor::Start));
        }
        for &t in &yt {
            let (_, y) = chart.backend_coord(&(xlo, t));
            marks.push(PathElement::new(
                vec![(left - 6, y), (left, y)],
                ink.stroke_width(1),
            ));
            let label = Label::new(&tick_label(t, ystep), (left - 10, y), 19.0, ink)?;
            labels.push(label.anchored(Anchor::End, Anchor::Middle));
        }
        let x_desc = Label::new(&self.x_label, ((left + right) / 2, bottom + 34), 21.0, ink)?;
        labels.push(x_desc.anchored(Anchor::Middle, Anchor::Start));
        let y_desc = Label::new(&self.y_label, (left - 84, (top + bottom) / 2), 21.0, ink)?;
        labels.push(y_desc.upwards().anchored(Anchor::Start, Anchor::Middle));
        for mark in &marks {
            root.draw(mark).map_err(|x| e(&x))?;
        }
        for label in &labels {
            root.draw(label).map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))
    }

    /// Draws the chart to `path` atomically (a temporary file renamed over it), so a viewer
    /// never sees half a figure.
    pub fn save(&self, path: &Path) -> Result<(), PlotError> {
        let temporary = path.with_extension(format!("tmp.{}.png", std::process::id()));
        let written = self
            .render()?
            .save(&temporary)
            .and_then(|()| std::fs::rename(&temporary, path).map_err(image::ImageError::IoError));
        written.map_err(|source| {
            let _ = std::fs::remove_file(&temporary);
            PlotError::Write {
                path: path.to_path_buf(),
                source,
            }
        })
    }
}

/// Where a line of [`caption`] text is anchored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// `x` is the text's left end.
    Left,
    /// `x` is the text's right end.
    Right,
}

/// Writes one line of text into `image` with its top at `y`, `height` pixels high.
pub fn caption(
    image: &mut RgbImage,
    (x, y): (i32, i32),
    text: &str,
    height: f32,
    colour: Rgb<u8>,
    align: Align,
) -> Result<(), PlotError> {
    let (w, h) = image.dimensions();
    let [r, g, b] = colour.0;
    let across = match align {
        Align::Left => Anchor::Start,
        Align::Right => Anchor::End,
    };
    let label =
        Label::new(text, (x, y), height, RGBColor(r, g, b))?.anchored(across, Anchor::Start);
    let area = BitMapBackend::with_buffer(image.as_mut(), (w, h)).into_drawing_area();
    area.draw(&label)
        .and_then(|()| area.present())
        .map_err(|x| PlotError::Draw {
            what: format!("the caption '{text}'"),
            message: x.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_inside_the_range() {
        let (t, step) = ticks(0.0, 1.0);
        assert_eq!(step, 0.2);
        assert_eq!(t.len(), 6);
        assert!((t[5] - 1.0).abs() < 1e-12);
        let (t, step) = ticks(3.0, 48_000.0);
        assert_eq!(step, 10_000.0);
        assert_eq!(t, vec![10_000.0, 20_000.0, 30_000.0, 40_000.0]);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(12_500.0, 2_500.0), "12.5k");
        assert_eq!(tick_label(1_250_000.0, 250_000.0), "1.25M");
        assert_eq!(tick_label(0.4, 0.2), "0.4");
        assert_eq!(tick_label(0.05, 0.05), "0.05");
        assert_eq!(tick_label(300.0, 100.0), "300");
        assert_eq!(tick_label(0.0, 10_000.0), "0");
    }

    /// A NaN splits a line in two; points above a fixed range are drawn on its edge.
    #[test]
    fn lines_break_at_nan_and_stay_in_range() {
        let s = Series {
            name: "s".into(),
            points: vec![(0.0, 0.5), (1.0, f64::NAN), (2.0, 2.0), (3.0, 0.25)],
            band: None,
        };
        let runs = segments(&s, (0.0, 1.0));
        assert_eq!(
            runs,
            vec![
                vec![(0.0, 0.5, 0.5, 0.5)],
                vec![(2.0, 1.0, 1.0, 1.0), (3.0, 0.25, 0.25, 0.25)]
            ]
        );
        // A band's ends are kept inside the range too.
        let banded = Series {
            band: Some(vec![(0.4, 0.6), (0.0, 0.0), (1.5, 2.5), (-0.5, 0.5)]),
            ..s
        };
        assert_eq!(segments(&banded, (0.0, 1.0))[1][1], (3.0, 0.25, 0.0, 0.5));
    }

    fn count(
        img: &RgbImage,
        colour: [u8; 3],
        xs: std::ops::Range<u32>,
        ys: std::ops::Range<u32>,
    ) -> usize {
        ys.flat_map(|y| xs.clone().map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == colour)
            .count()
    }

    /// A rising line from the lower left to the upper right of a plot whose range is its data:
    /// its colour is found in the plot's lower-left and upper-right quarters and not in the
    /// upper-left one; the legend names it in dark ink right of the plot.
    #[test]
    fn a_line_is_drawn_where_its_points_are() {
        let chart = Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                name: "rising".into(),
                points: vec![(0.0, 0.0), (1.0, 1.0)],
                band: None,
            }],
            y_range: Some((0.0, 1.0)),
        };
        let img = chart.render().unwrap();
        let blue = PALETTE[0];
        let (w, h) = SIZE;
        // The plot spans roughly x 100..w-130, y 40..h-60.
        assert!(count(&img, blue, 100..300, h / 2..h - 60) > 50);
        assert!(count(&img, blue, w / 2..w - 130, 40..h / 2) > 50);
        assert_eq!(count(&img, blue, 100..300, 40..200), 0);
        let dark = (0..h)
            .flat_map(|y| (w - 110..w).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count();
        assert!(
            dark > 20,
            "the legend's text is missing ({dark} dark pixels)"
        );
    }

    /// A caption is drawn in its colour, left- or right-aligned, and its glyphs have
    /// lower-case letters (an "x" is shorter than an "X" of the same size).
    #[test]
    fn captions_are_drawn_where_they_are_anchored() {
        let red = Rgb([200, 0, 0]);
        let ink = |text: &str, align: Align, x: i32| {
            let mut img = RgbImage::from_pixel(200, 40, Rgb([255, 255, 255]));
            caption(&mut img, (x, 4), text, 24.0, red, align).unwrap();
            let inked: Vec<(u32, u32)> = (0..40)
                .flat_map(|y| (0..200).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let p = img.get_pixel(x, y).0;
                    p[0] > 150 && p[1] < 100
                })
                .collect();
            inked
        };
        let left = ink("step 12", Align::Left, 10);
        assert!(!left.is_empty());
        assert!(left.iter().all(|&(x, _)| (8..120).contains(&x)), "{left:?}");
        let right = ink("step 12", Align::Right, 190);
        assert!(!right.is_empty());
        assert!(
            right.iter().all(|&(x, _)| (80..=192).contains(&x)),
            "{right:?}"
        );
        let height = |px: &[(u32, u32)]| {
            let ys = px.iter().map(|p| p.1);
            ys.clone().max().unwrap() - ys.min().unwrap()
        };
        assert!(height(&ink("x", Align::Left, 10)) < height(&ink("X", Align::Left, 10)));
    }
}
