//! The map from above, as people look at it: walls, the hard targets' radius, the targets and
//! the agent's path, drawn into an RGB buffer.

use nalgebra::Point2;
use plotters::prelude::*;
use proto::{Difficulty, TargetClass};

use crate::map::MapGeometry;
use crate::{ITEM_HALF_WIDTH, Item, PLAYER_HALF_WIDTH, look};

/// Draws the map from above into `size`² RGB pixels, rows top to bottom: walls, the 450-unit hard radius around the
/// start, the targets (filled in their class colour, hard ones outlined in red, the `goal`'s
/// ringed in green), the agent's path and its last position and heading.
pub fn top_down(
    geometry: &MapGeometry,
    items: &[Item],
    goal: TargetClass,
    path: &[Point2<f64>],
    heading_deg: f64,
    size: u32,
) -> Result<Vec<u8>, String> {
    let mut buffer = vec![0u8; (size * size * 3) as usize];
    let mut draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(&mut buffer, (size, size)).into_drawing_area();
        root.fill(&WHITE)?;
        let (lo, hi) = (geometry.room.min, geometry.room.max);
        let pad = 16.0;
        let mut chart = ChartBuilder::on(&root)
            .margin(8)
            .build_cartesian_2d(lo.x - pad..hi.x + pad, lo.y - pad..hi.y + pad)?;
        chart.draw_series(geometry.walls.iter().map(|w| {
            PathElement::new(vec![(w.a.x, w.a.y), (w.b.x, w.b.y)], BLACK.stroke_width(4))
        }))?;
        let s = geometry.start;
        let r = geometry.hard_min_start_distance;
        let circle: Vec<(f64, f64)> = (0..=180)
            .map(|i| {
                let a = i as f64 / 180.0 * std::f64::consts::TAU;
                (s.x + r * a.cos(), s.y + r * a.sin())
            })
            .filter(|(x, y)| *x >= lo.x && *x <= hi.x && *y >= lo.y && *y <= hi.y)
            .collect();
        chart.draw_series(
            circle
                .iter()
                .map(|&(x, y)| Circle::new((x, y), 1, RGBColor(200, 60, 60).filled())),
        )?;
        for item in items {
            let [r, g, b] = look::main_colour(item.look);
            let h = ITEM_HALF_WIDTH;
            let (x, y) = (item.pos.x, item.pos.y);
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - h, y - h), (x + h, y + h)],
                RGBColor(r, g, b).filled(),
            )))?;
            let edge = if item.spec.difficulty == Difficulty::Hard {
                RGBColor(220, 0, 0)
            } else {
                BLACK
            };
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x - h, y - h), (x + h, y + h)],
                edge.stroke_width(2),
            )))?;
            if item.spec.class == goal {
                let ring: Vec<(f64, f64)> = (0..=48)
                    .map(|i| {
                        let a = i as f64 / 48.0 * std::f64::consts::TAU;
                        (x + 2.5 * h * a.cos(), y + 2.5 * h * a.sin())
                    })
                    .collect();
                chart.draw_series(std::iter::once(PathElement::new(
                    ring,
                    RGBColor(0, 160, 60).stroke_width(3),
                )))?;
            }
        }
        let line: Vec<(f64, f64)> = path.iter().map(|p| (p.x, p.y)).collect();
        chart.draw_series(std::iter::once(PathElement::new(
            line,
            RGBColor(30, 90, 220).stroke_width(2),
        )))?;
        chart.draw_series(std::iter::once(Circle::new(
            (s.x, s.y),
            4,
            RGBColor(30, 90, 220).filled(),
        )))?;
        if let Some(end) = path.last() {
            let a = heading_deg.to_radians();
            let tip = (end.x + 40.0 * a.cos(), end.y + 40.0 * a.sin());
            let half = PLAYER_HALF_WIDTH;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(end.x - half, end.y - half), (end.x + half, end.y + half)],
                RGBColor(30, 90, 220).stroke_width(2),
            )))?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(end.x, end.y), tip],
                RGBColor(30, 90, 220).stroke_width(3),
            )))?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| format!("cannot draw the map from above: {e}"))?;
    Ok(buffer)
}
