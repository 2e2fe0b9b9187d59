//! `actor eval --video DIR`: one animated GIF per greedy episode, so a user can watch what a
//! checkpoint does. Each frame shows the agent's newest first-person frame (upscaled 6×) beside
//! the map from above with the path so far and the instructed target ringed in green; a strip
//! above names the episode, the instruction, the step and the checkpoint's updates, and the last
//! frame, held for two seconds, the outcome.
//!
//! The episodes are the evaluation's first ones (same seed, same instructions and starts), so a
//! video shows episodes that the checkpoint's score counted.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, Rgb, RgbImage, RgbaImage};
use model::Policy;
use nalgebra::Point2;
use proto::rollout::Outcome;
use proto::{FRAME_BYTES, MapName, OBS_HEIGHT, OBS_WIDTH, PLANE_BYTES, STACK_BYTES};
use report::plot::{Align, caption};

use crate::eval::play_greedy_watched;
use crate::picture::top_down;
use sim::{Env, bam_to_degrees};

/// Pixels per observation pixel in the first-person view.
const UPSCALE: u32 = 6;
/// Side of each of the two panels.
const PANEL: u32 = OBS_WIDTH as u32 * UPSCALE;
/// Margin around and between the panels.
const MARGIN: u32 = 8;
/// Height of the text strip above the panels.
const STRIP: u32 = 52;
/// Height of the text in pixels.
const TEXT_SIZE: f32 = 19.0;
/// How long each step is shown, and the last frame.
const STEP_MS: u32 = 250;
const LAST_MS: u32 = 2000;

/// What one step of an episode looked like.
struct Moment {
    view: Vec<u8>,
    position: Point2<f64>,
    heading_deg: f64,
    outcome: Option<Outcome>,
}

/// One recorded episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Video {
    /// The GIF.
    pub path: PathBuf,
    /// The instruction's target name.
    pub target: String,
    /// Steps taken.
    pub steps: usize,
    /// How it ended: `success`, `wrong target` or `timeout`.
    pub outcome: &'static str,
}

/// Plays the first `episodes` evaluation episodes of `seed` greedily and writes
/// `dir/episode-<i>-<target>-<outcome>.gif` for each; `updates` is written on the frames.
pub fn record(
    policy: &Policy,
    map: MapName,
    updates: u64,
    episodes: u64,
    seed: u64,
    dir: &Path,
) -> Result<Vec<Video>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut moments: Vec<Vec<Moment>> = (0..episodes).map(|_| Vec::new()).collect();
    let mut scenes: Vec<Option<Env>> = (0..episodes).map(|_| None).collect();
    let mut pool: Vec<Env> = (0..8).map(|_| Env::new(map, seed)).collect();
    play_greedy_watched(
        policy,
        map,
        episodes,
        seed,
        &mut pool,
        &mut |i, env, outcome| {
            let i = i as usize;
            moments[i].push(Moment {
                view: newest_frame(env.observation()),
                position: env.position(),
                heading_deg: bam_to_degrees(env.heading()),
                outcome,
            });
            if outcome.is_some() {
                scenes[i] = Some(env.clone());
            }
        },
    )?;
    let mut videos = Vec::new();
    for (i, (moments, env)) in moments.iter().zip(&scenes).enumerate() {
        let env = env.as_ref().expect("every episode ends");
        let spec = map.targets()[env.instruction()];
        let outcome = moments
            .last()
            .and_then(|m| m.outcome)
            .expect("the last moment ends it");
        let path = dir.join(format!(
            "episode-{i}-{}-{}.gif",
            spec.class.name().to_lowercase(),
            outcome_name(outcome).replace(' ', "-")
        ));
        let header = format!(
            "episode {} of {episodes} · find the {} ({})",
            i + 1,
            spec.class.name(),
            spec.difficulty.name()
        );
        write_gif(&path, env, &header, updates, moments)?;
        videos.push(Video {
            path,
            target: spec.class.name().to_string(),
            steps: moments.len() - 1,
            outcome: outcome_name(outcome),
        });
    }
    Ok(videos)
}

fn outcome_name(outcome: Outcome) -> &'static str {
    match outcome {
        Outcome::Success => "success",
        Outcome::WrongTarget => "wrong target",
        Outcome::Timeout => "timeout",
    }
}

/// The RGB planes of the newest frame of a stack, interleaved.
fn newest_frame(stack: &[u8]) -> Vec<u8> {
    debug_assert_eq!(stack.len(), STACK_BYTES);
    let frame = &stack[STACK_BYTES - FRAME_BYTES..];
    (0..PLANE_BYTES)
        .flat_map(|i| [frame[i], frame[PLANE_BYTES + i], frame[2 * PLANE_BYTES + i]])
        .collect()
}

fn write_gif(path: &Path, env: &Env, header: &str, updates: u64, moments: &[Moment]) -> Result<()> {
    let file = File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut gif = GifEncoder::new_with_speed(BufWriter::new(file), 10);
    gif.set_repeat(Repeat::Infinite)?;
    let mut trail = Vec::with_capacity(moments.len());
    for (t, m) in moments.iter().enumerate() {
        trail.push(m.position);
        let canvas = compose(env, header, updates, t, &trail, m)?;
        let ms = if m.outcome.is_some() {
            LAST_MS
        } else {
            STEP_MS
        };
        let rgba = RgbaImage::from_fn(canvas.width(), canvas.height(), |x, y| {
            let [r, g, b] = canvas.get_pixel(x, y).0;
            image::Rgba([r, g, b, 255])
        });
        gif.encode_frame(Frame::from_parts(
            rgba,
            0,
            0,
            Delay::from_numer_denom_ms(ms, 1),
        ))
        .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// One frame: the text strip, the first-person view and the map from above.
fn compose(
    env: &Env,
    header: &str,
    updates: u64,
    step: usize,
    trail: &[Point2<f64>],
    m: &Moment,
) -> Result<RgbImage> {
    let width = 3 * MARGIN + 2 * PANEL;
    let height = STRIP + PANEL + MARGIN;
    let mut canvas = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    let ink = Rgb([20, 20, 20]);
    let left = MARGIN as i32;
    caption(&mut canvas, (left, 4), header, TEXT_SIZE, ink, Align::Left)?;
    let (status, colour) = match m.outcome {
        None => (format!("step {step}"), ink),
        Some(o) => (
            format!("step {step} · {}", outcome_name(o)),
            match o {
                Outcome::Success => Rgb([0, 150, 60]),
                Outcome::WrongTarget => Rgb([210, 30, 30]),
                Outcome::Timeout => Rgb([120, 120, 120]),
            },
        ),
    };
    caption(
        &mut canvas,
        (left, 27),
        &status,
        TEXT_SIZE,
        colour,
        Align::Left,
    )?;
    let age = format!("after {updates} updates");
    let right = (width - MARGIN) as i32;
    let grey = Rgb([90, 90, 90]);
    caption(
        &mut canvas,
        (right, 27),
        &age,
        TEXT_SIZE,
        grey,
        Align::Right,
    )?;
    for y in 0..PANEL {
        for x in 0..PANEL {
            let i = 3 * ((y / UPSCALE) as usize * OBS_WIDTH + (x / UPSCALE) as usize);
            canvas.put_pixel(
                MARGIN + x,
                STRIP + y,
                Rgb([m.view[i], m.view[i + 1], m.view[i + 2]]),
            );
        }
    }
    debug_assert_eq!(OBS_HEIGHT, OBS_WIDTH);
    let goal = env.map().targets()[env.instruction()].class;
    let map = top_down(
        env.geometry(),
        env.items(),
        goal,
        trail,
        m.heading_deg,
        PANEL,
    )?;
    image::imageops::replace(&mut canvas, &map, (2 * MARGIN + PANEL) as i64, STRIP as i64);
    Ok(canvas)
}

#[cfg(test)]
mod tests {
    use candle_core::Device;
    use image::AnimationDecoder;
    use model::{ModelConfig, SeededInit};

    use super::*;

    /// Two episodes of a fresh network: two GIFs whose frame count is the steps plus the start,
    /// the last held 2 s and the others 250 ms; the first-person panel of the first frame is
    /// the start's observation (to within the GIF palette's error), and the outcome is the
    /// one the evaluation scores for the same episode.
    #[test]
    fn each_episode_is_a_gif_of_its_steps() {
        let dir = std::env::temp_dir().join(format!("lsa-video-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let policy = Policy::new(
            &ModelConfig::paper(4),
            SeededInit::inference_builder(2, &Device::Cpu),
        )
        .unwrap();
        let map = MapName::Studio2N2H;
        let videos = record(&policy, map, 123, 2, 1, &dir).unwrap();
        let scores = crate::eval::play_greedy(&policy, map, 2, 1, 1).unwrap();
        assert_eq!(videos.len(), 2);
        for (v, (instruction, success)) in videos.iter().zip(&scores) {
            assert_eq!(v.target, map.targets()[*instruction].class.name());
            assert_eq!(v.outcome == "success", *success);
            let name = v.path.file_name().unwrap().to_string_lossy().to_string();
            assert!(name.ends_with(".gif") && name.contains(&v.target.to_lowercase()));
            let frames = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
                File::open(&v.path).unwrap(),
            ))
            .unwrap()
            .into_frames()
            .collect_frames()
            .unwrap();
            assert_eq!(frames.len(), v.steps + 1, "{name}");
            let delays: Vec<u32> = frames
                .iter()
                .map(|f| f.delay().numer_denom_ms().0 / f.delay().numer_denom_ms().1)
                .collect();
            assert_eq!(*delays.last().unwrap(), 2000);
            assert!(delays[..delays.len() - 1].iter().all(|&d| d == 250));
            let first = frames[0].buffer();
            assert_eq!(
                first.dimensions(),
                (3 * MARGIN + 2 * PANEL, STRIP + PANEL + MARGIN)
            );
        }
        // The start of episode 0, as the evaluation sets it up.
        let mut env = Env::new(map, 1);
        env.reseed(1, 0);
        let mut rng = sim::seeded_rng(1, 1 << 40);
        env.reset(sim::uniform_index(&mut rng, 4));
        let view = newest_frame(env.observation());
        let frame = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(
            File::open(&videos[0].path).unwrap(),
        ))
        .unwrap()
        .into_frames()
        .next()
        .unwrap()
        .unwrap();
        // GIF palettes are quantised: compare a flat-coloured observation pixel's centre to
        // within the quantisation error rather than bit for bit.
        let (mut worst, mut total) = (0i32, 0i64);
        for oy in 0..OBS_HEIGHT as u32 {
            for ox in 0..OBS_WIDTH as u32 {
                let p = frame.buffer().get_pixel(
                    MARGIN + ox * UPSCALE + UPSCALE / 2,
                    STRIP + oy * UPSCALE + UPSCALE / 2,
                );
                let i = 3 * (oy as usize * OBS_WIDTH + ox as usize);
                for c in 0..3 {
                    let d = (p.0[c] as i32 - view[i + c] as i32).abs();
                    worst = worst.max(d);
                    total += d as i64;
                }
            }
        }
        let mean = total as f64 / (3 * PLANE_BYTES) as f64;
        assert!(mean < 8.0 && worst < 64, "mean {mean}, worst {worst}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
