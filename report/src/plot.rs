//! Line charts as PNG, drawn pixel by pixel with the built-in [`crate::font`]: the figures of a
//! run (success rate per target against updates, and the L-SA diagnostics of SPEC §5).

use std::path::Path;

use anyhow::{Context, Result};
use image::{Rgb, RgbImage};

use crate::font;

/// One line of a chart, optionally with a band of ± `spread` around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// (x, y) points in x order; a NaN y breaks the line.
    pub points: Vec<(f64, f64)>,
    /// Half-width of the band at each point (same length as `points`).
    pub spread: Option<Vec<f64>>,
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

const W: u32 = 960;
const H: u32 = 560;
const LEFT: u32 = 100;
const TOP: u32 = 56;
const BOTTOM: u32 = 76;
const SCALE: u32 = 2;
const LEGEND_SWATCH: u32 = 24;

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

const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);
const WHITE: Rgb<u8> = Rgb([255, 255, 255]);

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

struct Canvas {
    image: RgbImage,
}

impl Canvas {
    fn put(&mut self, x: i64, y: i64, c: Rgb<u8>) {
        if x >= 0 && y >= 0 && (x as u32) < W && (y as u32) < H {
            self.image.put_pixel(x as u32, y as u32, c);
        }
    }

    fn blend(&mut self, x: i64, y: i64, c: [u8; 3], alpha: f32) {
        if x >= 0 && y >= 0 && (x as u32) < W && (y as u32) < H {
            let p = self.image.get_pixel_mut(x as u32, y as u32);
            for (channel, &target) in p.0.iter_mut().zip(&c) {
                *channel = (*channel as f32 * (1.0 - alpha) + target as f32 * alpha).round() as u8;
            }
        }
    }

    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>) {
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.put(x, y, c);
            }
        }
    }

    /// A line `width` pixels thick (Bresenham, a square brush).
    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: Rgb<u8>, width: i64) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.rect(x, y, x + width - 1, y + width - 1, c);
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

    fn text(&mut self, x: i64, y: i64, text: &str, c: Rgb<u8>) {
        font::draw(&mut self.image, x, y, text, SCALE, c);
    }

    /// Text rotated a quarter turn anticlockwise, reading upwards, its left end at `y`.
    fn text_up(&mut self, x: i64, y: i64, text: &str, c: Rgb<u8>) {
        for (i, ch) in text.chars().enumerate() {
            let g = font::glyph(ch);
            let gy = y - (i as u32 * font::ADVANCE * SCALE) as i64;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..font::WIDTH {
                    if bits & (0x10 >> col) != 0 {
                        let px = x + (row as u32 * SCALE) as i64;
                        let py = gy - (col * SCALE) as i64;
                        self.rect(px, py - SCALE as i64 + 1, px + SCALE as i64 - 1, py, c);
                    }
                }
            }
        }
    }
}

fn text_px(text: &str) -> i64 {
    (font::text_width(text) * SCALE) as i64
}

impl Chart {
    /// Draws the chart.
    pub fn render(&self) -> RgbImage {
        let mut c = Canvas {
            image: RgbImage::from_pixel(W, H, WHITE),
        };
        let legend_width = self
            .series
            .iter()
            .map(|s| text_px(&s.name))
            .max()
            .unwrap_or(0)
            .clamp(80, 360) as u32
            + LEGEND_SWATCH
            + 28;
        let right = W - legend_width;
        let (x0, x1, y0, y1) = (LEFT as i64, right as i64, TOP as i64, (H - BOTTOM) as i64);
        c.text(
            ((W as i64) - text_px(&self.title)) / 2,
            16,
            &self.title,
            BLACK,
        );
        c.text(
            (x0 + x1 - text_px(&self.x_label)) / 2,
            H as i64 - 26,
            &self.x_label,
            BLACK,
        );
        c.text_up(
            16,
            (y0 + y1 + text_px(&self.y_label)) / 2,
            &self.y_label,
            BLACK,
        );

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
                    let d = s.spread.as_ref().map_or(0.0, |d| d[i]);
                    [p.1 - d, p.1 + d]
                })
            })
            .filter(finite)
            .collect();
        if xs.is_empty() || ys.is_empty() {
            c.rect(x0, y1, x1, y1, BLACK);
            c.rect(x0, y0, x0, y1, BLACK);
            let msg = "NO DATA YET";
            c.text((x0 + x1 - text_px(msg)) / 2, (y0 + y1) / 2, msg, BLACK);
            return c.image;
        }
        let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (mut xlo, mut xhi) = (min(&xs), max(&xs));
        if xhi <= xlo {
            xhi = xlo + 1.0;
            xlo -= 0.0;
        }
        let (ylo, yhi) = self.y_range.unwrap_or_else(|| {
            let (lo, hi) = (min(&ys), max(&ys));
            let pad = ((hi - lo) * 0.05).max(1e-9);
            (lo - pad, hi + pad)
        });
        let px = |x: f64| x0 + ((x - xlo) / (xhi - xlo) * (x1 - x0) as f64).round() as i64;
        let py = |y: f64| y1 - ((y - ylo) / (yhi - ylo) * (y1 - y0) as f64).round() as i64;

        let (xt, xstep) = ticks(xlo, xhi);
        for &t in &xt {
            let x = px(t);
            c.rect(x, y0, x, y1, GRID);
            let label = tick_label(t, xstep);
            c.rect(x, y1, x, y1 + 5, BLACK);
            c.text(x - text_px(&label) / 2, y1 + 10, &label, BLACK);
        }
        let (yt, ystep) = ticks(ylo, yhi);
        for &t in &yt {
            let y = py(t);
            c.rect(x0, y, x1, y, GRID);
            let label = tick_label(t, ystep);
            c.rect(x0 - 5, y, x0, y, BLACK);
            c.text(x0 - 10 - text_px(&label), y - 7, &label, BLACK);
        }

        for (k, s) in self.series.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            if let Some(spread) = &s.spread {
                // A band: for every pixel column between two points, the interpolated range.
                for (i, w) in s.points.windows(2).enumerate() {
                    let (a, b) = (w[0], w[1]);
                    let (da, db) = (spread[i], spread[i + 1]);
                    if !(a.1.is_finite() && b.1.is_finite()) {
                        continue;
                    }
                    let (xa, xb) = (px(a.0), px(b.0));
                    for x in xa..=xb.max(xa) {
                        let t = if xb > xa {
                            (x - xa) as f64 / (xb - xa) as f64
                        } else {
                            0.0
                        };
                        let (m, d) = (a.1 + t * (b.1 - a.1), da + t * (db - da));
                        let (top, bottom) = (py(m + d).max(y0), py(m - d).min(y1));
                        for y in top..=bottom {
                            c.blend(x, y, colour, 0.18);
                        }
                    }
                }
            }
            let mut last: Option<(i64, i64)> = None;
            for &(x, y) in &s.points {
                if !(x.is_finite() && y.is_finite()) {
                    last = None;
                    continue;
                }
                let p = (px(x), py(y).clamp(y0, y1));
                match last {
                    Some(q) => c.line(q, p, Rgb(colour), 2),
                    None => c.rect(p.0 - 1, p.1 - 1, p.0 + 1, p.1 + 1, Rgb(colour)),
                }
                last = Some(p);
            }
            let ly = y0 + 8 + k as i64 * 26;
            let lx = right as i64 + 16;
            c.rect(lx, ly + 5, lx + LEGEND_SWATCH as i64, ly + 8, Rgb(colour));
            c.text(lx + LEGEND_SWATCH as i64 + 8, ly, &s.name, BLACK);
        }
        c.rect(x0, y1, x1, y1 + 1, BLACK);
        c.rect(x0 - 1, y0, x0, y1, BLACK);
        c.image
    }

    /// Draws the chart to `path` atomically (a temporary file renamed over it), so a viewer
    /// never sees half a figure.
    pub fn save(&self, path: &Path) -> Result<()> {
        let temporary = path.with_extension(format!("tmp.{}.png", std::process::id()));
        self.render()
            .save(&temporary)
            .with_context(|| format!("cannot write {}", temporary.display()))?;
        std::fs::rename(&temporary, path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(())
    }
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

    /// A rising line from the lower left to the upper right: its colour is found near the
    /// plot's lower-left and upper-right corners, and not in the upper-left one.
    #[test]
    fn a_line_is_drawn_where_its_points_are() {
        let chart = Chart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                name: "rising".into(),
                points: vec![(0.0, 0.0), (1.0, 1.0)],
                spread: None,
            }],
            y_range: Some((0.0, 1.0)),
        };
        let img = chart.render();
        let blue = Rgb(PALETTE[0]);
        let near = |x: u32, y: u32| {
            (x.saturating_sub(3)..x + 4)
                .any(|i| (y.saturating_sub(3)..y + 4).any(|j| *img.get_pixel(i, j) == blue))
        };
        let right = W - (text_px("rising").clamp(80, 360) as u32 + LEGEND_SWATCH + 28);
        assert!(near(LEFT, H - BOTTOM));
        assert!(near(right, TOP));
        assert!(!near(LEFT + 5, TOP + 5));
    }
}
