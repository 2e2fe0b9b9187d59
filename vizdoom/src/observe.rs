//! A ViZDoom frame as one frame of our observation: 160×120 RGB and depth area-averaged to
//! 42×42, as the authors' pipeline does (`cv2.resize(…, (42, 42), interpolation=INTER_AREA)`),
//! written as the R, G, B and depth planes `sim` renders.
//!
//! Area averaging: output pixel `o` along an axis covers the source interval
//! `[o·s, (o+1)·s)`, `s` = source / 42; each source pixel counts by how much of it lies inside,
//! divided by `s`. The two axes' weights multiply, so the resize is separable; the sum is
//! rounded to the nearest integer (ties to even, as OpenCV's `saturate_cast`).

use proto::{FRAME_BYTES, OBS_HEIGHT, OBS_WIDTH};

use crate::process::{Frame, HEIGHT, WIDTH};

/// One axis's weights: for each output pixel, (first source pixel, weights of the following).
#[derive(Debug, Clone)]
struct Axis {
    taps: Vec<(usize, Vec<f32>)>,
}

impl Axis {
    fn new(source: usize, target: usize) -> Axis {
        let scale = source as f64 / target as f64;
        let taps = (0..target)
            .map(|o| {
                let (lo, hi) = (o as f64 * scale, (o + 1) as f64 * scale);
                let first = lo.floor() as usize;
                let last = (hi.ceil() as usize).min(source);
                let weights = (first..last)
                    .map(|i| {
                        let overlap = hi.min(i as f64 + 1.0) - lo.max(i as f64);
                        (overlap / scale) as f32
                    })
                    .collect();
                (first, weights)
            })
            .collect();
        Axis { taps }
    }
}

/// The resize from ViZDoom's frame to ours, its weights computed once.
#[derive(Debug, Clone)]
pub struct Resize {
    x: Axis,
    y: Axis,
    rows: Vec<f32>,
}

impl Default for Resize {
    fn default() -> Resize {
        Resize {
            x: Axis::new(WIDTH, OBS_WIDTH),
            y: Axis::new(HEIGHT, OBS_HEIGHT),
            rows: vec![0.0; HEIGHT * OBS_WIDTH * 4],
        }
    }
}

impl Resize {
    /// Writes `frame` into `out` (`FRAME_BYTES`: R, G, B, depth planes of 42×42).
    pub fn frame(&mut self, frame: &Frame, out: &mut [u8]) {
        assert_eq!(out.len(), FRAME_BYTES);
        // Along x first: every source row to 42 columns of the 4 channels.
        for row in 0..HEIGHT {
            let rgb = &frame.rgb[row * WIDTH * 3..(row + 1) * WIDTH * 3];
            let depth = &frame.depth[row * WIDTH..(row + 1) * WIDTH];
            for (o, (first, weights)) in self.x.taps.iter().enumerate() {
                let mut sum = [0f32; 4];
                for (k, &w) in weights.iter().enumerate() {
                    let i = first + k;
                    for (s, &v) in sum.iter_mut().zip(&rgb[i * 3..i * 3 + 3]) {
                        *s += w * f32::from(v);
                    }
                    sum[3] += w * f32::from(depth[i]);
                }
                let at = (row * OBS_WIDTH + o) * 4;
                self.rows[at..at + 4].copy_from_slice(&sum);
            }
        }
        // Then along y, into the planes.
        let plane = OBS_WIDTH * OBS_HEIGHT;
        for (oy, (first, weights)) in self.y.taps.iter().enumerate() {
            for ox in 0..OBS_WIDTH {
                let mut sum = [0f32; 4];
                for (k, &w) in weights.iter().enumerate() {
                    let at = ((first + k) * OBS_WIDTH + ox) * 4;
                    for (s, &v) in sum.iter_mut().zip(&self.rows[at..at + 4]) {
                        *s += w * v;
                    }
                }
                for (c, &s) in sum.iter().enumerate() {
                    out[c * plane + oy * OBS_WIDTH + ox] =
                        s.round_ties_even().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The area average by its definition, in f64: the overlap of the output pixel's footprint
    /// with each source pixel's square, over the footprint's area, no separation into axes.
    fn reference(frame: &Frame, channel: usize, ox: usize, oy: usize) -> f64 {
        let (sx, sy) = (WIDTH as f64 / 42.0, HEIGHT as f64 / 42.0);
        let (x0, x1, y0, y1) = (
            ox as f64 * sx,
            (ox + 1) as f64 * sx,
            oy as f64 * sy,
            (oy + 1) as f64 * sy,
        );
        let mut sum = 0.0;
        for y in 0..HEIGHT {
            for x in 0..WIDTH {
                let w = (x1.min(x as f64 + 1.0) - x0.max(x as f64)).max(0.0)
                    * (y1.min(y as f64 + 1.0) - y0.max(y as f64)).max(0.0);
                if w > 0.0 {
                    let v = if channel < 3 {
                        frame.rgb[(y * WIDTH + x) * 3 + channel]
                    } else {
                        frame.depth[y * WIDTH + x]
                    };
                    sum += w * f64::from(v);
                }
            }
        }
        sum / (sx * sy)
    }

    #[test]
    fn the_resize_is_the_area_average() {
        let mut frame = Frame::default();
        let mut state = 12345u64;
        for v in frame.rgb.iter_mut().chain(frame.depth.iter_mut()) {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *v = (state >> 56) as u8;
        }
        let mut out = vec![0u8; FRAME_BYTES];
        Resize::default().frame(&frame, &mut out);
        let mut checked = 0;
        for c in 0..4 {
            for oy in 0..42 {
                for ox in 0..42 {
                    let want = reference(&frame, c, ox, oy);
                    let got = f64::from(out[c * 42 * 42 + oy * 42 + ox]);
                    // f32 sums may round the other way only right at a half.
                    if (want - want.floor() - 0.5).abs() > 1e-3 {
                        assert_eq!(got, want.round(), "channel {c} ({ox}, {oy}): {want}");
                        checked += 1;
                    } else {
                        assert!((got - want).abs() <= 0.5 + 1e-3);
                    }
                }
            }
        }
        assert!(checked > 7000, "{checked}");
    }

    #[test]
    fn worked_by_hand() {
        // A uniform frame stays uniform; a frame bright only in its first source column gives
        // the first output column 1/s of it: s = 160/42, so 255·42/160 = 66.9 → 67.
        let mut frame = Frame::default();
        frame.rgb.fill(200);
        frame.depth.fill(7);
        let mut out = vec![0u8; FRAME_BYTES];
        let mut resize = Resize::default();
        resize.frame(&frame, &mut out);
        assert!(out[..3 * 42 * 42].iter().all(|&v| v == 200));
        assert!(out[3 * 42 * 42..].iter().all(|&v| v == 7));
        frame.rgb.fill(0);
        for row in 0..HEIGHT {
            frame.rgb[row * WIDTH * 3] = 255;
        }
        resize.frame(&frame, &mut out);
        assert_eq!(out[0], 67);
        assert_eq!(out[1], 0);
        assert_eq!(out[42 * 42], 0, "green is untouched");
    }
}
