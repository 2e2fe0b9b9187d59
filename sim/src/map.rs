//! The geometry of the maps: rooms, the maze, the start, and the spawn rules' constants.
//!
//! Units are Doom map units. Studio and Studio-2N2H are the authors' public `V1` room read
//! from its WAD (SPEC §3): inner walls at 48 and 816 on both axes, floor to ceiling 128, start
//! at (420, 420) facing 259.19°. The paper calls this room "approximately 700×700"; the maze
//! uses the same 768-unit square, and the 6- and 8-target maps a 1000×1000 room, all with the
//! start at the centre and the V1 heading.
//!
//! The maze (the paper never published its layout) lies on a 128-unit grid
//! `g(k) = 48 + 128·k`, k = 0..6, inside the same 768-unit room, with the start at the centre:
//! - a 256×256 start box `g2..g4` whose only opening is the right half of its top side
//!   (x ∈ [g3, g4] at y = g4);
//! - a middle ring of 128-unit corridors around it, walls on `x = g1`, `y = g5`, `x = g5` and
//!   `y = g1`, left through two gaps at its bottom corners (x ∈ [g1, g2] on y = g1, and
//!   y ∈ [g1, g2] on x = g5);
//! - an outer ring between the middle ring and the room's walls, a closed loop.
//!
//! So the corners, where hard targets spawn (≥ 450 from the start), lie a long way round.
//! `actor render --map maze-2n2h --out DIR` draws it in `top_down.png`.
//!
//! `tiny-2n` (not the paper's) is a 256×256 room, inner walls at 48 and 304, start at its centre
//! with the V1 heading: both targets are at most about 180 units away.

use nalgebra::Point2;
use proto::MapName;

/// An axis-aligned wall segment (zero thickness), from `a` to `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// One end.
    pub a: Point2<f64>,
    /// The other end; `a` and `b` share an x or a y.
    pub b: Point2<f64>,
    /// `true` for the room's outer walls, `false` for inner (maze) walls: they look different.
    pub outer: bool,
}

impl Wall {
    fn new(ax: f64, ay: f64, bx: f64, by: f64, outer: bool) -> Wall {
        assert!(ax == bx || ay == by, "walls are axis-aligned");
        Wall {
            a: Point2::new(ax.min(bx), ay.min(by)),
            b: Point2::new(ax.max(bx), ay.max(by)),
            outer,
        }
    }

    /// `true` if the wall runs along x (constant y).
    pub fn is_horizontal(&self) -> bool {
        self.a.y == self.b.y
    }
}

/// An axis-aligned rectangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Lower-left corner.
    pub min: Point2<f64>,
    /// Upper-right corner.
    pub max: Point2<f64>,
}

impl Rect {
    /// `true` if `p` lies strictly inside.
    pub fn contains_strictly(&self, p: Point2<f64>) -> bool {
        p.x > self.min.x && p.x < self.max.x && p.y > self.min.y && p.y < self.max.y
    }
}

/// The fixed geometry of one map and the constants of its spawn rules.
#[derive(Debug, Clone)]
pub struct MapGeometry {
    /// Which map.
    pub name: MapName,
    /// The room's inner walls.
    pub room: Rect,
    /// Every wall, the room's four first.
    pub walls: Vec<Wall>,
    /// The agent's start.
    pub start: Point2<f64>,
    /// The agent's start heading, in degrees (Doom: 0° = +x, counter-clockwise).
    pub start_heading_deg: f64,
    /// Tics at the start of an episode during which the agent cannot move or turn.
    pub freeze_tics: u32,
    /// Smallest distance from the start at which a normal target may spawn.
    pub normal_min_start_distance: f64,
    /// Smallest distance from the start at which a hard target may spawn.
    pub hard_min_start_distance: f64,
    /// Smallest gap between a normal target's box and the room's outer walls.
    pub normal_wall_margin: f64,
}

/// Half the thickness of the maze's walls as solids. Doom's walls bound sectors, so the ViZDoom
/// export builds each of our zero-thickness maze walls as a block this far either side of its
/// line, and the player collides with that block in both engines
/// ([`MapGeometry::solid_walls`]); the renderer and the spawn rules keep the line.
pub const INNER_WALL_HALF_THICKNESS: f64 = 1.0;
/// Floor to ceiling, in map units (the V1 room).
pub const CEILING_HEIGHT: f64 = 128.0;
/// The V1 map's start heading, degrees.
pub const V1_HEADING_DEG: f64 = 259.19;
/// Tics ViZDoom keeps the player still at the start of every episode.
pub const V1_FREEZE_TICS: u32 = 7;
/// Hard targets spawn at least this far from the start (SPEC §3).
pub const HARD_RADIUS: f64 = 450.0;
/// Normal targets may spawn right next to the start, as in V1, as long as the boxes do not
/// overlap.
pub const NORMAL_MIN_START_DISTANCE: f64 = 0.0;
/// Calibrated on Studio-2N2H (see [`crate`]): its normal targets keep this gap from the
/// outer walls, i.e. spawn in the central 528×528 of the room. Every other map uses 0 (V1's
/// objects spawn up to the walls).
pub const STUDIO_2N2H_NORMAL_WALL_MARGIN: f64 = 100.0;

impl MapGeometry {
    /// The geometry of `name`.
    pub fn new(name: MapName) -> MapGeometry {
        let (lo, hi, start) = match name {
            MapName::Studio | MapName::Studio2N2H => (48.0, 816.0, Point2::new(420.0, 420.0)),
            MapName::Maze2N2H => (48.0, 816.0, Point2::new(432.0, 432.0)),
            MapName::Studio6N | MapName::Studio3N3H | MapName::Studio8N => {
                (48.0, 1048.0, Point2::new(548.0, 548.0))
            }
            MapName::Tiny2N => (48.0, 304.0, Point2::new(176.0, 176.0)),
        };
        let mut walls = vec![
            Wall::new(lo, lo, hi, lo, true),
            Wall::new(hi, lo, hi, hi, true),
            Wall::new(lo, hi, hi, hi, true),
            Wall::new(lo, lo, lo, hi, true),
        ];
        if name == MapName::Maze2N2H {
            let g = |k: f64| lo + 128.0 * k;
            for (ax, ay, bx, by) in [
                (2.0, 2.0, 4.0, 2.0), // start box: bottom
                (2.0, 2.0, 2.0, 4.0), // left
                (4.0, 2.0, 4.0, 4.0), // right
                (2.0, 4.0, 3.0, 4.0), // top, open on x∈[g3, g4]
                (1.0, 1.0, 1.0, 5.0), // middle ring: left
                (1.0, 5.0, 5.0, 5.0), // top
                (5.0, 2.0, 5.0, 5.0), // right, open on y∈[g1, g2]
                (2.0, 1.0, 5.0, 1.0), // bottom, open on x∈[g1, g2]
            ] {
                walls.push(Wall::new(g(ax), g(ay), g(bx), g(by), false));
            }
        }
        MapGeometry {
            name,
            room: Rect {
                min: Point2::new(lo, lo),
                max: Point2::new(hi, hi),
            },
            walls,
            start,
            start_heading_deg: V1_HEADING_DEG,
            freeze_tics: V1_FREEZE_TICS,
            normal_min_start_distance: NORMAL_MIN_START_DISTANCE,
            hard_min_start_distance: HARD_RADIUS,
            normal_wall_margin: if name == MapName::Studio2N2H {
                STUDIO_2N2H_NORMAL_WALL_MARGIN
            } else {
                0.0
            },
        }
    }

    /// The walls grown by `half_width` on every side: a box of that half-width overlaps a wall
    /// exactly when its centre lies strictly inside the wall's grown rectangle.
    pub fn grown_walls(&self, half_width: f64) -> impl Iterator<Item = Rect> + '_ {
        self.walls.iter().map(move |w| Rect {
            min: Point2::new(w.a.x - half_width, w.a.y - half_width),
            max: Point2::new(w.b.x + half_width, w.b.y + half_width),
        })
    }

    /// The maze walls' blocks, [`INNER_WALL_HALF_THICKNESS`] either side of their lines.
    pub fn inner_blocks(&self) -> impl Iterator<Item = Rect> + '_ {
        let t = INNER_WALL_HALF_THICKNESS;
        self.walls.iter().filter(|w| !w.outer).map(move |w| Rect {
            min: Point2::new(w.a.x - t, w.a.y - t),
            max: Point2::new(w.b.x + t, w.b.y + t),
        })
    }

    /// The walls the player's box collides with: the room's, and the four sides of each maze
    /// wall's block.
    pub fn solid_walls(&self) -> Vec<Wall> {
        let mut solid: Vec<Wall> = self.walls.iter().filter(|w| w.outer).copied().collect();
        for b in self.inner_blocks() {
            let (lo, hi) = (b.min, b.max);
            solid.extend([
                Wall::new(lo.x, lo.y, hi.x, lo.y, false),
                Wall::new(hi.x, lo.y, hi.x, hi.y, false),
                Wall::new(lo.x, hi.y, hi.x, hi.y, false),
                Wall::new(lo.x, lo.y, lo.x, hi.y, false),
            ]);
        }
        solid
    }
}
