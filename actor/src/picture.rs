//! Pictures for people: an observation stack as PNGs and a top-down map of an episode.

use std::path::Path;

use anyhow::{Context, Result};
use image::{GrayImage, Luma, Rgb, RgbImage};
use nalgebra::Point2;
use proto::{FRAME_BYTES, FRAME_STACK, OBS_HEIGHT, OBS_WIDTH, PLANE_BYTES, TargetClass};
use sim::Item;
use sim::map::MapGeometry;

/// Pixels per observation pixel in the PNGs.
const UPSCALE: u32 = 8;
/// Gap between frames, in PNG pixels.
const GAP: u32 = 6;

fn stack_canvas_width() -> u32 {
    FRAME_STACK as u32 * (OBS_WIDTH as u32 * UPSCALE + GAP) - GAP
}

/// Writes the four frames of `stack` side by side, oldest left: `rgb_path` in colour and
/// `depth_path` in grey (near is bright), each pixel upscaled 8×.
pub fn write_stack(stack: &[u8], rgb_path: &Path, depth_path: &Path) -> Result<()> {
    let (w, h) = (stack_canvas_width(), OBS_HEIGHT as u32 * UPSCALE);
    let mut rgb = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut depth = GrayImage::from_pixel(w, h, Luma([255]));
    for (f, frame) in stack.chunks_exact(FRAME_BYTES).enumerate() {
        let x0 = f as u32 * (OBS_WIDTH as u32 * UPSCALE + GAP);
        for y in 0..h {
            for x in 0..OBS_WIDTH as u32 * UPSCALE {
                let i = (y / UPSCALE) as usize * OBS_WIDTH + (x / UPSCALE) as usize;
                let px = Rgb([frame[i], frame[PLANE_BYTES + i], frame[2 * PLANE_BYTES + i]]);
                rgb.put_pixel(x0 + x, y, px);
                depth.put_pixel(x0 + x, y, Luma([255 - frame[3 * PLANE_BYTES + i]]));
            }
        }
    }
    rgb.save(rgb_path)
        .with_context(|| format!("cannot write {}", rgb_path.display()))?;
    depth
        .save(depth_path)
        .with_context(|| format!("cannot write {}", depth_path.display()))?;
    Ok(())
}

/// Writes [`top_down`] at 640×640 to `out`.
pub fn write_top_down(
    geometry: &MapGeometry,
    items: &[Item],
    goal: TargetClass,
    path: &[Point2<f64>],
    heading_deg: f64,
    out: &Path,
) -> Result<()> {
    top_down(geometry, items, goal, path, heading_deg, 640)?
        .save(out)
        .with_context(|| format!("cannot write {}", out.display()))
}

/// [`sim::top_down::top_down`] as an image.
pub fn top_down(
    geometry: &MapGeometry,
    items: &[Item],
    goal: TargetClass,
    path: &[Point2<f64>],
    heading_deg: f64,
    size: u32,
) -> Result<RgbImage> {
    let buffer = sim::top_down::top_down(geometry, items, goal, path, heading_deg, size)
        .map_err(anyhow::Error::msg)?;
    Ok(RgbImage::from_raw(size, size, buffer).expect("the buffer is size² pixels"))
}
