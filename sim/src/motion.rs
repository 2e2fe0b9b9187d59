//! One tic of the player's motion against the walls, as ZDoom moves it: `P_XYMovement`
//! (`p_mobj.cpp`), `P_TryMove` and `FSlide::SlideMove` (`p_map.cpp`) of ViZDoom's engine, for
//! our axis-aligned walls and in f64 where Doom counts in 16.16 fixed point.
//!
//! - **Steps.** A move longer than 15 units (the radius less one) on either axis is split into
//!   equal steps, so that no step carries the box past a wall.
//! - **A step is tried by its end alone**: it is blocked if the box there overlaps a wall;
//!   touching one is free.
//! - **A blocked step slides.** Traces from the box's three leading corners find the first wall
//!   in the way, at a fraction `f` of the step. The player moves to `f − 1/32` of it (the
//!   engine's "fudge", so it never ends on the wall), and the rest of the step, `1 − f` of it
//!   with the part into the wall taken away, is moved at once and becomes the momentum (times
//!   the number of steps). So a player that runs along a wall while pressing into it loses
//!   speed every tic it touches: the simulator's first rule kept all the momentum along the
//!   wall, and slid up to 2.7 times as fast as ViZDoom there (`docs/vizdoom/README.md`).
//! - **Stairstep.** Where no wall is found, a move to the wall is itself blocked, or the rest
//!   is blocked again after a second try (a corner), the step is tried along y alone, then
//!   along x alone, and the momentum is kept.
//!
//! Not modelled: Doom's infinite-line test (see `first_hit`) also finds walls that are not
//! there, the lines of short walls near a trace, so near a maze block's end Doom may slide
//! along a wall's line beyond the wall. The room's walls, the only walls of every map but the
//! maze, meet at their ends and are never found that way.

use nalgebra::{Point2, Vector2};

use crate::map::Wall;

/// Half-width of the player's box (Doom's player radius).
pub const PLAYER_HALF_WIDTH: f64 = 16.0;

/// The longest step, on either axis (Doom: the radius less one unit).
const MAX_STEP: f64 = PLAYER_HALF_WIDTH - 1.0;
/// How far short of a wall, as a fraction of the step, a slide stops.
const FUDGE: f64 = 1.0 / 32.0;
/// Tries of a slide before it stairsteps (Doom's `hitcount`).
const SLIDE_TRIES: u32 = 2;

/// Moves `pos` by `velocity`, sliding along the walls in the way and changing `velocity` as
/// the slides do (`P_XYMovement`'s loop over steps).
pub(crate) fn xy_move(walls: &[Wall], pos: &mut Point2<f64>, velocity: &mut Vector2<f64>) {
    let mut moving = *velocity;
    let longest = moving.x.abs().max(moving.y.abs());
    let steps = if longest > MAX_STEP {
        1 + (longest / MAX_STEP).floor() as u32
    } else {
        1
    };
    let n = f64::from(steps);
    let mut start = *pos;
    for step in 1..=steps {
        let k = f64::from(step);
        let to = start + moving * (k / n);
        if !blocked(walls, to) {
            *pos = to;
            continue;
        }
        slide(walls, pos, velocity, moving / n, steps);
        if *velocity == Vector2::zeros() {
            return;
        }
        // The steps left go on from here with the momentum the slide left.
        moving = *velocity;
        start = *pos - moving * (k / n);
    }
}

/// `true` if the player's box centred at `p` overlaps a wall (`P_CheckPosition`): a wall that
/// only touches the box's edge does not block.
fn blocked(walls: &[Wall], p: Point2<f64>) -> bool {
    let r = PLAYER_HALF_WIDTH;
    walls
        .iter()
        .any(|w| w.a.x < p.x + r && w.b.x > p.x - r && w.a.y < p.y + r && w.b.y > p.y - r)
}

/// The first wall a step `by` of the box at `pos` meets: the fraction of the step at which it
/// does, and the axis (0: x, 1: y) of the motion it stops.
///
/// Doom traces the box's three leading corners (`FSlide::SlideTraverse`): a wall along x
/// stops y, one along y stops x. A maze block's end, two units across, can meet the middle of
/// a side of the box, where no corner passes; Doom finds it all the same, because for traces
/// this short it decides a crossing by a wall's infinite line (`AddLineIntercepts`). Here a
/// wall's end that a leading side of the box meets stops the motion along that wall, as the
/// short wall across it would.
fn first_hit(walls: &[Wall], pos: Point2<f64>, by: Vector2<f64>) -> Option<(f64, usize)> {
    let r = PLAYER_HALF_WIDTH;
    let lead = Vector2::new(
        if by.x > 0.0 { r } else { -r },
        if by.y > 0.0 { r } else { -r },
    );
    let corners = [
        pos + lead,
        pos + Vector2::new(-lead.x, lead.y),
        pos + Vector2::new(lead.x, -lead.y),
    ];
    let mut first: Option<(f64, usize)> = None;
    let mut meet = |frac: f64, stops: usize| {
        if (0.0..1.0).contains(&frac) && first.is_none_or(|(best, _)| frac < best) {
            first = Some((frac, stops));
        }
    };
    for w in walls {
        // The axis the wall lies across, and the one it runs along.
        let (across, along) = if w.is_horizontal() { (1, 0) } else { (0, 1) };
        if by[across] != 0.0 {
            for c in corners {
                let frac = (w.a[across] - c[across]) / by[across];
                let at = c[along] + frac * by[along];
                if at >= w.a[along] && at <= w.b[along] {
                    meet(frac, across);
                }
            }
        }
        if by[along] != 0.0 {
            let end = if by[along] > 0.0 { w.a } else { w.b };
            let frac = (end[along] - (pos[along] + lead[along])) / by[along];
            let centre = pos[across] + frac * by[across];
            if end[across] > centre - r && end[across] < centre + r {
                meet(frac, along);
            }
        }
    }
    first
}

/// A blocked step `by`: move up to the first wall in the way and on along it
/// (`FSlide::SlideMove`); `steps` is the number of steps of this tic's move.
fn slide(
    walls: &[Wall],
    pos: &mut Point2<f64>,
    velocity: &mut Vector2<f64>,
    mut by: Vector2<f64>,
    steps: u32,
) {
    for _ in 0..SLIDE_TRIES {
        let Some((frac, stops)) = first_hit(walls, *pos, by) else {
            return stairstep(walls, pos, by);
        };
        let short = frac - FUDGE;
        if short > 0.0 {
            let to = *pos + by * short;
            if blocked(walls, to) {
                return stairstep(walls, pos, by);
            }
            *pos = to;
        }
        // Doom traces the rest again, if need be, before taking the part into the wall away.
        by *= 1.0 - frac;
        let mut along = by;
        along[stops] = 0.0;
        *velocity = along * f64::from(steps);
        let to = *pos + along;
        if !blocked(walls, to) {
            *pos = to;
            return;
        }
    }
    stairstep(walls, pos, by);
}

/// Moves by `by`'s y part alone if that is free, else by its x part alone if that is.
fn stairstep(walls: &[Wall], pos: &mut Point2<f64>, by: Vector2<f64>) {
    for to in [
        *pos + Vector2::new(0.0, by.y),
        *pos + Vector2::new(by.x, 0.0),
    ] {
        if !blocked(walls, to) {
            *pos = to;
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::MapGeometry;
    use proto::MapName;

    /// One tic's move from `(x, y)` with momentum `(vx, vy)` among `map`'s solid walls.
    fn moved(map: MapName, x: f64, y: f64, vx: f64, vy: f64) -> (Point2<f64>, Vector2<f64>) {
        let walls = MapGeometry::new(map).solid_walls();
        let (mut pos, mut velocity) = (Point2::new(x, y), Vector2::new(vx, vy));
        xy_move(&walls, &mut pos, &mut velocity);
        (pos, velocity)
    }

    fn assert_near(got: (Point2<f64>, Vector2<f64>), pos: (f64, f64), velocity: (f64, f64)) {
        let want = (
            Point2::new(pos.0, pos.1),
            Vector2::new(velocity.0, velocity.1),
        );
        assert!(
            (got.0 - want.0).norm() < 1e-9 && (got.1 - want.1).norm() < 1e-9,
            "got {got:?}, want {want:?}"
        );
    }

    /// Worked by hand: studio's east wall is x = 816, so the box's leading corners (806, 436)
    /// and (806, 404) meet it after 10 of the 12 units east, f = 5/6. The player moves
    /// (12, 5)·(5/6 − 1/32) = (9.625, 4.0104…); the rest, (12, 5)/6, loses its x and is moved
    /// and kept: (0, 5/6). In all y moves 5·(1 − 1/32) = 4.84375, and the momentum along the
    /// wall falls from 5 to 5/6.
    #[test]
    fn a_blocked_move_stops_short_of_the_wall_and_keeps_only_the_rest_along_it() {
        let got = moved(MapName::Studio, 790.0, 420.0, 12.0, 5.0);
        assert_near(got, (799.625, 424.84375), (0.0, 5.0 / 6.0));
    }

    /// Worked by hand: 16 units on x is more than 15, so the move goes in 2 steps of (8, 2).
    /// The first ends at (798, 422), free. The second meets the wall at f = 2/8: the player
    /// moves (8, 2)·(1/4 − 1/32) = (1.75, 0.4375), then the rest's y, 2·3/4 = 1.5, and the
    /// momentum is that rest times the 2 steps: (0, 3).
    #[test]
    fn a_fast_move_goes_in_steps_and_its_momentum_counts_them() {
        let got = moved(MapName::Studio, 790.0, 420.0, 16.0, 4.0);
        assert_near(got, (799.75, 423.9375), (0.0, 3.0));
    }

    /// Worked by hand, into studio's north-east corner (walls x = 816 and y = 816):
    /// - corner (806, 811) meets the north wall at f = 5/10 (the east wall only beyond its
    ///   end), corner (806, 779) the east wall at 10/12: the north wall is first. The player
    ///   moves (12, 10)·(1/2 − 1/32) = (5.625, 4.6875) to (795.625, 799.6875); the rest,
    ///   (6, 5), without its y is (6, 0), the momentum, but that move is blocked by the east
    ///   wall;
    /// - Doom traces the rest (6, 5) again, y and all: corner (811.625, 815.6875) meets the
    ///   north wall at 0.3125/5 = 1/16, before the east wall (4.375/6). It moves (6, 5)·(1/16 −
    ///   1/32) = (0.1875, 0.15625) to (795.8125, 799.84375); the rest (5.625, 4.6875) without its
    ///   y is the momentum, (5.625, 0), and its move is blocked again;
    /// - after two tries it stairsteps: y alone and x alone are both blocked, so it stays, with
    ///   the momentum of the last try.
    #[test]
    fn a_corner_is_tried_twice_then_stairstepped() {
        let got = moved(MapName::Studio, 790.0, 795.0, 12.0, 10.0);
        assert_near(got, (795.8125, 799.84375), (5.625, 0.0));
    }

    /// Worked by hand: the maze's start box has a top wall on y = 560 from x = 304 to 432, a
    /// block from (303, 559) to (433, 561). A box at (460, 560) moving 14 west meets the block's
    /// end with the middle of its west side (at x = 444) after 11 units, f = 11/14: it moves
    /// 14·(11/14 − 1/32) = 10.5625 to x = 449.4375, and the rest, across the wall's end, is all
    /// x: taken away, nothing is left to move or keep.
    #[test]
    fn a_walls_end_stops_the_motion_along_the_wall() {
        let got = moved(MapName::Maze2N2H, 460.0, 560.0, -14.0, 0.0);
        assert_near(got, (449.4375, 560.0), (0.0, 0.0));
    }

    /// A wall along the box's edge does not block: a move along it is free and keeps its
    /// momentum.
    #[test]
    fn touching_a_wall_is_free() {
        let got = moved(MapName::Studio, 800.0, 420.0, 0.0, 10.0);
        assert_near(got, (800.0, 430.0), (0.0, 10.0));
    }
}
