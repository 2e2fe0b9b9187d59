//! The first-person raycaster: one ray per column against axis-aligned walls, billboard
//! sprites with exact area coverage, RGB and depth drawn into a padded scratch frame and copied
//! into the observation's planes.
//!
//! Camera: 90° horizontal field of view over 42 columns; vertically the 4:3 view of ViZDoom
//! squeezed into 42 rows (as the reference pipeline resizes 160×120 to 42×42), eye 41 units
//! above the floor (Doom's view height), ceiling at 128. Light falls off with distance as in
//! Doom's diminishing lighting, and walls facing east or west are drawn darker (Doom's fake
//! contrast), so the agent can tell walls and distances apart.
//!
//! Antialiasing is analytic: every pixel a wall edge or a sprite rectangle only partly covers
//! is blended by the covered fraction of its area, as an area-averaged downscale of a much
//! larger frame would, so a target a fraction of a pixel wide far away still tints its pixel.
//! Depth is the perpendicular distance in units of [`DEPTH_UNIT`] map units, clamped to 255.

use nalgebra::Point2;
use proto::{FRAME_BYTES, OBS_HEIGHT, OBS_WIDTH, PLANE_BYTES};

use super::look::Look;
use super::map::{CEILING_HEIGHT, MapGeometry};

const W: usize = OBS_WIDTH;
const _: () = assert!(PLANE_BYTES == W * H);
const H: usize = OBS_HEIGHT;
const CX: f32 = W as f32 / 2.0;
const CY: f32 = H as f32 / 2.0;
/// Focal length in pixels for a 90° horizontal field of view.
const FX: f32 = CX;
/// Focal length in pixels for the 4:3 frame's vertical field of view (tan = 0.75).
const FY: f32 = CY / 0.75;
/// Doom's view height above the floor.
pub const EYE_HEIGHT: f32 = 41.0;
/// Map units per depth level.
pub const DEPTH_UNIT: f32 = 6.0;
/// Sprites nearer than this (in front of the eye) are not drawn.
const NEAR_PLANE: f32 = 4.0;

const FLOOR_RGB: [f32; 3] = [96.0, 84.0, 70.0];
const CEILING_RGB: [f32; 3] = [62.0, 62.0, 74.0];
const OUTER_WALL_RGB: [f32; 3] = [156.0, 134.0, 108.0];
const INNER_WALL_RGB: [f32; 3] = [92.0, 138.0, 120.0];

/// Doom-like diminishing light: full up close, a floor of 40 % far away.
fn light(z: f32) -> f32 {
    (1.05 - z / 1400.0).clamp(0.4, 1.0)
}

fn depth_level(z: f32) -> u8 {
    to_u8(z / DEPTH_UNIT)
}

/// Rounds a non-negative value to the nearest `u8`, saturating. (`f32::round` is a libm call
/// on baseline x86-64; this is one add and one conversion.)
#[inline(always)]
fn to_u8(v: f32) -> u8 {
    (v + 0.5) as u8
}

/// `floor` for the pixel range this renderer works in, without a libm call.
#[inline(always)]
fn floor_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

/// `ceil` likewise.
#[inline(always)]
fn ceil_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) < x { i + 1 } else { i }
}

/// A triangle wave of period 1 between 0 and 1: the walls' panel pattern.
#[inline(always)]
fn triangle(x: f32) -> f32 {
    let f = x - floor_i(x) as f32;
    (2.0 * f - 1.0).abs()
}

/// A wall in renderer form: `fixed` is its constant coordinate, `lo..=hi` its extent.
#[derive(Debug, Clone, Copy)]
struct RenderWall {
    horizontal: bool,
    fixed: f32,
    lo: f32,
    hi: f32,
}

/// A sprite to draw: where it stands and what it looks like.
#[derive(Debug, Clone, Copy)]
pub struct Sprite {
    /// Centre on the floor.
    pub pos: Point2<f64>,
    /// The look.
    pub look: Look,
}

/// Row stride of the scratch frame: 42 columns padded to a multiple of 16, so the row fill
/// runs in whole SIMD vectors with no scalar tail.
const STRIDE: usize = 48;
const SCRATCH_PLANE: usize = H * STRIDE;

/// What a column shows: the wall's rows and colour.
#[derive(Debug, Clone, Copy, Default)]
struct Column {
    top: f32,
    bottom: f32,
    colour: [u8; 4],
}

/// Renders frames of one map. Building it precomputes everything that does not move (the
/// floor and ceiling rows, the column rays); rendering allocates nothing.
#[derive(Debug, Clone)]
pub struct Renderer {
    /// The room's walls as `[x0, y0, x1, y1]`: a convex box, hit in closed form.
    room: [f32; 4],
    /// Walls inside the room (the maze).
    inner: Vec<RenderWall>,
    /// Floor or ceiling value of each row, per plane (R, G, B, depth): constant, since the
    /// eye height never changes.
    background: [[u8; H]; 4],
    /// Lateral slope of each column's ray: `tan` of its angle from the view axis.
    slopes: [f32; W],
    /// The frame being drawn, planes of `H` rows of `STRIDE` bytes.
    scratch: Box<[u8]>,
}

impl Renderer {
    /// A renderer for `geometry`'s walls.
    #[allow(clippy::needless_range_loop)]
    pub fn new(geometry: &MapGeometry) -> Renderer {
        let inner = geometry
            .walls
            .iter()
            .filter(|w| !w.outer)
            .map(|w| {
                let horizontal = w.is_horizontal();
                let (fixed, lo, hi) = if horizontal {
                    (w.a.y, w.a.x, w.b.x)
                } else {
                    (w.a.x, w.a.y, w.b.y)
                };
                RenderWall {
                    horizontal,
                    fixed: fixed as f32,
                    lo: lo as f32,
                    hi: hi as f32,
                }
            })
            .collect();
        let r = geometry.room;
        let room = [
            r.min.x as f32,
            r.min.y as f32,
            r.max.x as f32,
            r.max.y as f32,
        ];
        let mut background = [[0u8; H]; 4];
        let ceiling_above_eye = CEILING_HEIGHT as f32 - EYE_HEIGHT;
        for row in 0..H {
            let dy = row as f32 + 0.5 - CY;
            let (z, rgb) = if dy > 0.0 {
                (EYE_HEIGHT * FY / dy, FLOOR_RGB)
            } else {
                (ceiling_above_eye * FY / -dy, CEILING_RGB)
            };
            let shade = light(z);
            for c in 0..3 {
                background[c][row] = to_u8(rgb[c] * shade);
            }
            background[3][row] = depth_level(z);
        }
        let slopes = std::array::from_fn(|col| (col as f32 + 0.5 - CX) / FX);
        Renderer {
            room,
            inner,
            background,
            slopes,
            scratch: vec![0u8; 4 * SCRATCH_PLANE].into_boxed_slice(),
        }
    }

    // The passes below index several per-column arrays at once; index loops say that more
    // plainly than four-way zips.
    #[allow(clippy::needless_range_loop)]
    /// Renders the view from `eye` looking along `heading_rad` into `frame` (R, G, B, D planes
    /// of 42×42, [`FRAME_BYTES`] long).
    pub fn render(
        &mut self,
        eye: Point2<f64>,
        heading_rad: f64,
        sprites: &[Sprite],
        frame: &mut [u8],
    ) {
        assert_eq!(frame.len(), FRAME_BYTES, "a frame is {FRAME_BYTES} bytes");
        let (sin, cos) = heading_rad.sin_cos();
        let (fwd_x, fwd_y) = (cos as f32, sin as f32);
        // Screen right is the heading turned clockwise by 90°.
        let (right_x, right_y) = (sin as f32, -cos as f32);
        let (px, py) = (eye.x as f32, eye.y as f32);

        // 1. One ray per column: the nearest wall, its depth and colour. Written as passes
        //    over all columns with selects instead of branches, so the compiler vectorises it.
        let [x0, y0, x1, y1] = self.room;
        let mut z = [0f32; W];
        let mut along = [0f32; W];
        let mut side = [0f32; W];
        let mut inner = [false; W];
        for col in 0..W {
            let dx = fwd_x + right_x * self.slopes[col];
            let dy = fwd_y + right_y * self.slopes[col];
            let positive = |t: f32| if t > 0.0 { t } else { f32::INFINITY };
            // A ray parallel to a wall pair gives ±inf or NaN there; `positive` maps both to inf.
            let tx = positive(((if dx > 0.0 { x1 } else { x0 }) - px) / dx);
            let ty = positive(((if dy > 0.0 { y1 } else { y0 }) - py) / dy);
            let horizontal = ty <= tx;
            z[col] = if horizontal { ty } else { tx };
            along[col] = if horizontal {
                px + ty * dx
            } else {
                py + tx * dy
            };
            side[col] = if horizontal { 1.0 } else { 0.8 };
            for wall in &self.inner {
                let (t, at) = if wall.horizontal {
                    let t = (wall.fixed - py) / dy;
                    (t, px + t * dx)
                } else {
                    let t = (wall.fixed - px) / dx;
                    (t, py + t * dy)
                };
                if t > 0.0 && t < z[col] && at >= wall.lo && at <= wall.hi {
                    z[col] = t;
                    along[col] = at;
                    side[col] = if wall.horizontal { 1.0 } else { 0.8 };
                    inner[col] = true;
                }
            }
        }
        let wall_z = z;
        let mut columns = [Column::default(); W];
        for col in 0..W {
            let inv_z = 1.0 / z[col];
            let shade = light(z[col]) * side[col] * (0.72 + 0.28 * triangle(along[col] / 128.0));
            let rgb = if inner[col] {
                INNER_WALL_RGB
            } else {
                OUTER_WALL_RGB
            };
            columns[col] = Column {
                top: CY - (CEILING_HEIGHT as f32 - EYE_HEIGHT) * FY * inv_z,
                bottom: CY + EYE_HEIGHT * FY * inv_z,
                colour: [
                    to_u8(rgb[0] * shade),
                    to_u8(rgb[1] * shade),
                    to_u8(rgb[2] * shade),
                    depth_level(z[col]),
                ],
            };
        }

        // 2. Row by row, every plane: rows a wall covers completely take its colour, the rest
        //    the floor or ceiling. Written as a select over whole rows, so it vectorises.
        let mut full_start = [0i8; STRIDE];
        let mut full_end = [0i8; STRIDE];
        let mut solid = [[0u8; STRIDE]; 4];
        for (col, c) in columns.iter().enumerate() {
            let clip = |v: f32| v.clamp(-1.0, H as f32 + 1.0);
            let start = ceil_i(clip(c.top)).clamp(0, H as i32);
            full_start[col] = start as i8;
            full_end[col] = floor_i(clip(c.bottom)).clamp(start, H as i32) as i8;
            for p in 0..4 {
                solid[p][col] = c.colour[p];
            }
        }
        for y in 0..H {
            // The wall mask of this row is shared by all four planes.
            let yy = y as i8;
            let mut mask = [0u8; STRIDE];
            for ((m, &start), &end) in mask.iter_mut().zip(&full_start).zip(&full_end) {
                *m = 0u8.wrapping_sub(((yy >= start) & (yy < end)) as u8);
            }
            for p in 0..4 {
                let floor_or_ceiling = self.background[p][y];
                let row = &mut self.scratch[p * SCRATCH_PLANE + y * STRIDE..][..STRIDE];
                for ((out, &m), &wall) in row.iter_mut().zip(&mask).zip(&solid[p]) {
                    *out = (wall & m) | (floor_or_ceiling & !m);
                }
            }
        }

        // 3. The wall's partly covered edge rows (one above, one below the solid span),
        //    blended by coverage.
        for (col, c) in columns.iter().enumerate() {
            let (start, end) = (full_start[col] as usize, full_end[col] as usize);
            if start > 0 {
                let cover = coverage(start - 1, c.top, c.bottom);
                if cover > 0.0 {
                    blend(
                        &mut self.scratch,
                        (start - 1) * STRIDE + col,
                        c.colour,
                        cover,
                    );
                }
            }
            if end < H && c.bottom > end as f32 {
                blend(
                    &mut self.scratch,
                    end * STRIDE + col,
                    c.colour,
                    coverage(end, c.top, c.bottom),
                );
            }
        }

        // 4. Sprites, far to near, each column clipped by the wall in front of it.
        let mut order = [0usize; proto::MAX_TARGETS];
        let mut depth = [0f32; proto::MAX_TARGETS];
        let n = sprites.len().min(proto::MAX_TARGETS);
        for (i, sprite) in sprites.iter().take(n).enumerate() {
            let (rx, ry) = (sprite.pos.x as f32 - px, sprite.pos.y as f32 - py);
            depth[i] = rx * fwd_x + ry * fwd_y;
            order[i] = i;
        }
        order[..n].sort_unstable_by(|&a, &b| depth[b].total_cmp(&depth[a]));
        for &i in &order[..n] {
            let z = depth[i];
            if z < NEAR_PLANE {
                continue;
            }
            let sprite = &sprites[i];
            let (rx, ry) = (sprite.pos.x as f32 - px, sprite.pos.y as f32 - py);
            let lateral = rx * right_x + ry * right_y;
            let centre = CX + lateral * FX / z;
            let (scale_x, scale_y) = (FX / z, FY / z);
            let shade = light(z);
            for part in sprite.look {
                let xs = [
                    centre + (part.dx - part.half_width) * scale_x,
                    centre + (part.dx + part.half_width) * scale_x,
                ];
                let ys = [
                    CY - (part.top - EYE_HEIGHT) * scale_y,
                    CY - (part.bottom - EYE_HEIGHT) * scale_y,
                ];
                let colour = [
                    to_u8(part.rgb[0] as f32 * shade),
                    to_u8(part.rgb[1] as f32 * shade),
                    to_u8(part.rgb[2] as f32 * shade),
                    depth_level(z),
                ];
                for col in span(xs[0], xs[1], W) {
                    if wall_z[col] < z {
                        continue;
                    }
                    let cover_x = coverage(col, xs[0], xs[1]);
                    for row in span(ys[0], ys[1], H) {
                        blend(
                            &mut self.scratch,
                            row * STRIDE + col,
                            colour,
                            cover_x * coverage(row, ys[0], ys[1]),
                        );
                    }
                }
            }
        }

        // 5. Out of the padded scratch into the frame.
        for (out, row) in frame
            .chunks_exact_mut(W)
            .zip(self.scratch.chunks_exact(STRIDE))
        {
            out.copy_from_slice(&row[..W]);
        }
    }
}

/// Overlap of the unit pixel `[i, i + 1)` with `[lo, hi]`.
fn coverage(i: usize, lo: f32, hi: f32) -> f32 {
    let i = i as f32;
    (hi.min(i + 1.0) - lo.max(i)).clamp(0.0, 1.0)
}

/// Pixel indices `[lo, hi]` touches, clipped to `0..n`.
fn span(lo: f32, hi: f32, n: usize) -> std::ops::Range<usize> {
    let clip = |v: f32| v.clamp(-1.0, n as f32 + 1.0);
    let start = floor_i(clip(lo)).clamp(0, n as i32) as usize;
    let end = ceil_i(clip(hi)).clamp(0, n as i32) as usize;
    start..end
}

/// Blends `colour` (R, G, B, depth level) into scratch pixel `i` of every plane by `alpha`
/// (coverage in 1/256ths, so one float conversion serves all four planes).
#[inline(always)]
fn blend(scratch: &mut [u8], i: usize, colour: [u8; 4], coverage: f32) {
    let a = (coverage * 256.0 + 0.5) as u32;
    for (p, &value) in colour.iter().enumerate() {
        let px = &mut scratch[p * SCRATCH_PLANE + i];
        *px = if a >= 256 {
            value
        } else {
            ((*px as u32 * (256 - a) + value as u32 * a + 128) >> 8) as u8
        };
    }
}
