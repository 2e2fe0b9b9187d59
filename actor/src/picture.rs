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

/// One pose in both engines: ViZDoom's 160×120 frame, its 42×42 resize, and ours.
pub struct EnginePose {
    /// What the row is (`step 3`).
    pub label: String,
    /// ViZDoom's frame, `160 × 120 × 3` bytes.
    pub vizdoom_full: Vec<u8>,
    /// ViZDoom's frame as the agent sees it (`FRAME_BYTES`, planes).
    pub vizdoom: Vec<u8>,
    /// Ours (`FRAME_BYTES`, planes).
    pub ours: Vec<u8>,
}

/// Writes the poses one row each: ViZDoom's frame at 3×, then ViZDoom's and our 42×42 views
/// at 8×, under a strip naming the columns and beside each row's label.
pub fn write_engines(poses: &[EnginePose], out: &Path) -> Result<()> {
    use report::plot::{Align, caption};
    const FULL: (u32, u32) = (160 * 3, 120 * 3);
    let small = OBS_WIDTH as u32 * UPSCALE;
    let row_h = FULL.1.max(small);
    let (label_w, strip) = (110, 36);
    let w = label_w + FULL.0 + 2 * (small + GAP) + GAP;
    let h = strip + poses.len() as u32 * (row_h + GAP);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let black = Rgb([0, 0, 0]);
    let x_small = label_w + FULL.0 + GAP;
    for (x, text) in [
        (label_w, "ViZDoom, 160×120"),
        (x_small, "ViZDoom, 42×42"),
        (x_small + small + GAP, "built-in, 42×42"),
    ] {
        caption(&mut img, (x as i32, 8), text, 20.0, black, Align::Left)?;
    }
    for (r, pose) in poses.iter().enumerate() {
        let y0 = strip + r as u32 * (row_h + GAP);
        caption(
            &mut img,
            (4, (y0 + 8) as i32),
            &pose.label,
            20.0,
            black,
            Align::Left,
        )?;
        for y in 0..FULL.1 {
            for x in 0..FULL.0 {
                let i = ((y / 3) * 160 + x / 3) as usize * 3;
                let px = Rgb([
                    pose.vizdoom_full[i],
                    pose.vizdoom_full[i + 1],
                    pose.vizdoom_full[i + 2],
                ]);
                img.put_pixel(label_w + x, y0 + y, px);
            }
        }
        for (x0, frame) in [
            (x_small, &pose.vizdoom),
            (x_small + small + GAP, &pose.ours),
        ] {
            for y in 0..small {
                for x in 0..small {
                    let i = (y / UPSCALE) as usize * OBS_WIDTH + (x / UPSCALE) as usize;
                    let px = Rgb([frame[i], frame[PLANE_BYTES + i], frame[2 * PLANE_BYTES + i]]);
                    img.put_pixel(x0 + x, y0 + y, px);
                }
            }
        }
    }
    img.save(out)
        .with_context(|| format!("cannot write {}", out.display()))
}
