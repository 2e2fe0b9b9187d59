//! One of our maps as a ViZDoom scenario: a WAD holding the map (`MAP01`, UDMF), the targets
//! as things that are seen but never picked up, and the scripts that place them; and a `.cfg`
//! that sets up the engine as the paper's runs did (160×120 RGB24 and depth, no HUD, weapon or
//! crosshair, the three buttons, always running).
//!
//! **Geometry.** The room is one sector bounded by its four walls, floor 0 and ceiling
//! [`sim::map::CEILING_HEIGHT`]. Our maze walls have no thickness; Doom's walls bound sectors,
//! so each becomes a solid block [`sim::map::INNER_WALL_HALF_THICKNESS`] either side of its
//! line (the player's centre stops 17 units from the line; `sim`'s player collides with the
//! same blocks). The blocks' union is traced on the grid of all their edges and every
//! boundary cell side is a one-sided line facing the room; collinear runs are merged.
//!
//! **Targets.** Every variant of every target class is a thing of its own (a red and a blue
//! card, …), an actor of our `DECORATE` lump that inherits the Doom item (its sprites and
//! animation) with `-SPECIAL`, so the engine never picks it up: touches are decided by our
//! rule from positions, as in `sim`. All start in a closet, a sector of its own beyond the
//! room's walls that no line of sight reaches.
//!
//! **Layouts.** Why scripts: an episode's seed must mean the same room in both engines, and
//! our simulator draws target positions from a continuous range, so no pool of prebuilt maps
//! can hold them. ZDoom runs a map's ACS scripts from the console, `puke N a b`, with integer
//! arguments; script `tid` here moves thing `tid` to `(a, b)` in 16.16 fixed point (exact to
//! 1/65536 unit), script [`TURN_SCRIPT`] turns the player to an angle (to 1/65536 turn) and
//! [`MOVE_PLAYER_SCRIPT`] moves the player (for rendering a chosen pose). After
//! `new_episode()` the env process sends one `puke` per target and the heading, then runs one
//! tic, in which they execute: that tic is the first of the 7 in which ViZDoom keeps the player
//! still at a level's start (measured: it moves on the 8th tic after `new_episode`, as `sim`'s
//! player does), so the first agent step plays the 3 tics after it and every later step 4.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Point2;
use proto::{MapName, TICS_PER_ACTION, TargetClass};
use sim::map::{CEILING_HEIGHT, MapGeometry};

use crate::acs;
use crate::udmf::{self, Linedef, Sector, Sidedef, Thing, Vertex};
use crate::wad::Wad;

/// The map's name inside the WAD.
pub const MAP_LUMP: &str = "MAP01";
/// The script that turns the player: one argument, the angle in 1/65536 of a turn.
pub const TURN_SCRIPT: u16 = 900;
/// The script that moves the player: (x, y) in 16.16 fixed point.
pub const MOVE_PLAYER_SCRIPT: u16 = 901;
/// Wall texture of the room's outer walls (Freedoom's, under Doom's name).
pub const OUTER_TEXTURE: &str = "STARTAN2";
/// Wall texture of the maze's walls.
pub const INNER_TEXTURE: &str = "BROWN1";
/// Floor flat.
pub const FLOOR_FLAT: &str = "FLOOR0_1";
/// Ceiling flat.
pub const CEILING_FLAT: &str = "CEIL1_1";
/// The sectors' light level.
pub const LIGHT_LEVEL: u8 = 192;
/// The closet's side, map units.
const CLOSET_SIDE: f64 = 64.0;
/// First editor number of our item actors.
const FIRST_EDITOR_NUMBER: u32 = 30001;

/// The Doom items our classes stand for, one per variant, in `sim::look::variants` order.
pub fn doom_items(class: TargetClass) -> &'static [&'static str] {
    match class {
        TargetClass::Card => &["RedCard", "BlueCard"],
        TargetClass::Armor => &["GreenArmor"],
        TargetClass::Skull => &["YellowSkull", "BlueSkull"],
        TargetClass::Bonus => &["HealthBonus", "ArmorBonus"],
        TargetClass::RedCard => &["RedCard"],
        TargetClass::BlueCard => &["BlueCard"],
        TargetClass::ChainGun => &["Chaingun"],
        TargetClass::HealthBonus => &["HealthBonus"],
        TargetClass::ArmorBonus => &["ArmorBonus"],
        TargetClass::ShotGun => &["Shotgun"],
    }
}

/// Every Doom item any class uses; an item's editor number is 30001 + its index here.
const ALL_ITEMS: [&str; 9] = [
    "RedCard",
    "BlueCard",
    "GreenArmor",
    "YellowSkull",
    "BlueSkull",
    "HealthBonus",
    "ArmorBonus",
    "Chaingun",
    "Shotgun",
];

/// Our never-picked-up copy of a Doom item, as the engine names it (`LsaGreenArmor`).
pub fn actor_name(item: &str) -> String {
    format!("Lsa{item}")
}

/// One target variant's thing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TargetThing {
    /// The target's index in the map's instruction order.
    pub target: usize,
    /// The variant's index among its class's looks.
    pub variant: usize,
    /// Its thing id, also the number of the script that moves it.
    pub tid: u16,
    /// The actor's name (`LsaRedCard`).
    pub actor: String,
}

/// A map exported: the WAD and what the env process needs to place an episode.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Which map.
    pub map: MapName,
    /// The WAD's lumps.
    pub wad: Wad,
    /// The target things, by target then variant.
    pub things: Vec<TargetThing>,
    /// Where the things wait when not in the room.
    pub closet: Point2<f64>,
}

/// The files [`Scenario::write`] made.
#[derive(Debug, Clone)]
pub struct Written {
    /// `<map>.wad`.
    pub wad: PathBuf,
    /// `<map>.cfg`.
    pub cfg: PathBuf,
}

impl Scenario {
    /// Exports `map`.
    pub fn new(map: MapName) -> Scenario {
        let geometry = MapGeometry::new(map);
        let closet = Point2::new(
            geometry.room.max.x + 128.0 + CLOSET_SIDE / 2.0,
            geometry.room.max.y + 128.0 + CLOSET_SIDE / 2.0,
        );
        let mut things = Vec::new();
        for (target, spec) in map.targets().iter().enumerate() {
            for (variant, item) in doom_items(spec.class).iter().enumerate() {
                things.push(TargetThing {
                    target,
                    variant,
                    tid: things.len() as u16 + 1,
                    actor: actor_name(item),
                });
            }
        }
        let level = level(&geometry, &things, closet);
        let mut scripts: Vec<acs::Script> = things
            .iter()
            .map(|t| acs::move_thing(t.tid, i32::from(t.tid)))
            .collect();
        scripts.push(acs::turn_player(TURN_SCRIPT));
        scripts.push(acs::move_thing(MOVE_PLAYER_SCRIPT, 0));
        let mut wad = Wad::default();
        wad.push("DECORATE", decorate().into_bytes()).unwrap();
        wad.push(MAP_LUMP, Vec::new()).unwrap();
        wad.push("TEXTMAP", udmf::write(&level).into_bytes())
            .unwrap();
        wad.push("BEHAVIOR", acs::behavior(&scripts)).unwrap();
        wad.push("ENDMAP", Vec::new()).unwrap();
        Scenario {
            map,
            wad,
            things,
            closet,
        }
    }

    /// The engine's configuration, naming the WAD by its file name (ViZDoom resolves it beside
    /// the `.cfg`).
    pub fn cfg(&self, wad_file: &str) -> String {
        let mut out = String::new();
        let steps = self.map.max_steps();
        writeln!(
            out,
            "# {}: exported by `actor export-vizdoom` (the built-in map as a ViZDoom scenario).\n\
             # Time limit {steps} steps of {TICS_PER_ACTION} tics: the env process ends episodes by our rule;\n\
             # the engine's own limit is one tic later, so that it never ends one first.",
            self.map
        )
        .unwrap();
        writeln!(out, "doom_scenario_path = {wad_file}").unwrap();
        writeln!(out, "doom_map = {}", MAP_LUMP.to_lowercase()).unwrap();
        writeln!(out, "episode_timeout = {}", steps * TICS_PER_ACTION + 2).unwrap();
        out.push_str(
            "screen_resolution = RES_160X120\n\
             screen_format = RGB24\n\
             depth_buffer_enabled = true\n\
             render_hud = false\n\
             render_minimal_hud = false\n\
             render_crosshair = false\n\
             render_weapon = false\n\
             render_decals = false\n\
             render_particles = false\n\
             render_effects_sprites = false\n\
             render_messages = false\n\
             render_corpses = false\n\
             render_screen_flashes = false\n\
             available_buttons = { TURN_LEFT TURN_RIGHT MOVE_FORWARD }\n\
             available_game_variables = { POSITION_X POSITION_Y ANGLE }\n\
             game_args = +cl_run 1\n\
             mode = PLAYER\n\
             window_visible = false\n\
             sound_enabled = false\n",
        );
        out
    }

    /// Writes `<map>.wad` and `<map>.cfg` into `dir` (made if missing).
    pub fn write(&self, dir: &Path) -> std::io::Result<Written> {
        std::fs::create_dir_all(dir)?;
        let wad_file = format!("{}.wad", self.map);
        let wad = dir.join(&wad_file);
        let cfg = dir.join(format!("{}.cfg", self.map));
        std::fs::write(&wad, self.wad.to_bytes())?;
        std::fs::write(&cfg, self.cfg(&wad_file))?;
        Ok(Written { wad, cfg })
    }

    /// The console commands that lay out an episode: each target's drawn variant moved to its
    /// position (the others stay in the closet), and the player turned to `heading` (a Doom
    /// binary angle). `items` are the targets in instruction order, as `sim::Env::items` gives
    /// them.
    pub fn layout_commands(&self, items: &[sim::Item], heading: u32) -> Vec<String> {
        assert_eq!(
            items.len(),
            self.map.targets().len(),
            "one item per target of {}",
            self.map
        );
        let mut commands = Vec::with_capacity(items.len() + 1);
        for (target, item) in items.iter().enumerate() {
            let variant = sim::look::variants(item.spec.class)
                .iter()
                .position(|look| *look == item.look)
                .expect("the item's look is one of its class's");
            let thing = self
                .things
                .iter()
                .find(|t| t.target == target && t.variant == variant)
                .expect("every variant has a thing");
            commands.push(format!(
                "puke {} {} {}",
                thing.tid,
                fixed(item.pos.x),
                fixed(item.pos.y)
            ));
        }
        commands.push(format!("puke {TURN_SCRIPT} {}", acs_angle(heading)));
        commands
    }

    /// The console command that puts the player at `pos` (the heading is turned apart).
    pub fn move_player_command(&self, pos: Point2<f64>) -> String {
        format!(
            "puke {MOVE_PLAYER_SCRIPT} {} {}",
            fixed(pos.x),
            fixed(pos.y)
        )
    }
}

/// Map units in 16.16 fixed point, rounded.
pub fn fixed(v: f64) -> i32 {
    (v * 65536.0).round() as i32
}

/// A Doom binary angle (2³² per turn) as ACS's angle (2¹⁶ per turn), rounded.
pub fn acs_angle(bam: u32) -> u32 {
    (bam.wrapping_add(0x8000) >> 16) & 0xFFFF
}

/// `actor LsaRedCard : RedCard 30001 { -SPECIAL }` for every item: the Doom item's looks,
/// never picked up.
fn decorate() -> String {
    let mut out = String::from(
        "// Our targets: the Doom items' sprites and animation, but never picked up (touches are\n\
         // decided by positions, by the same rule as the built-in simulator).\n",
    );
    for (i, item) in ALL_ITEMS.iter().enumerate() {
        writeln!(
            out,
            "actor {} : {item} {} {{ -SPECIAL -COUNTITEM }}",
            actor_name(item),
            FIRST_EDITOR_NUMBER + i as u32
        )
        .unwrap();
    }
    out
}

/// The editor number of our copy of `item`.
pub fn editor_number(item: &str) -> u32 {
    FIRST_EDITOR_NUMBER
        + ALL_ITEMS
            .iter()
            .position(|i| *i == item)
            .expect("a Doom item of ours") as u32
}

/// The map: the room (with the maze's blocks cut out), the closet, the player start and the
/// things.
fn level(geometry: &MapGeometry, things: &[TargetThing], closet: Point2<f64>) -> udmf::Map {
    let mut map = udmf::Map::default();
    let sector = |map: &mut udmf::Map| {
        map.sectors.push(Sector {
            floor: 0,
            ceiling: CEILING_HEIGHT as i32,
            floor_flat: FLOOR_FLAT.into(),
            ceiling_flat: CEILING_FLAT.into(),
            light: LIGHT_LEVEL,
        });
        map.sectors.len() - 1
    };
    let room = sector(&mut map);
    for edge in room_boundary(geometry) {
        add_line(&mut map, edge.from, edge.to, room, edge.outer);
    }
    let closet_sector = sector(&mut map);
    let h = CLOSET_SIDE / 2.0;
    let corners = [
        Point2::new(closet.x - h, closet.y - h),
        Point2::new(closet.x - h, closet.y + h),
        Point2::new(closet.x + h, closet.y + h),
        Point2::new(closet.x + h, closet.y - h),
    ];
    for k in 0..4 {
        add_line(
            &mut map,
            corners[k],
            corners[(k + 1) % 4],
            closet_sector,
            true,
        );
    }
    map.things.push(Thing {
        kind: 1,
        tid: 0,
        x: geometry.start.x,
        y: geometry.start.y,
        angle: geometry.start_heading_deg.round() as i32,
    });
    for t in things {
        let item = ALL_ITEMS
            .iter()
            .find(|i| actor_name(i) == t.actor)
            .expect("an item of ours");
        map.things.push(Thing {
            kind: editor_number(item),
            tid: u32::from(t.tid),
            x: closet.x,
            y: closet.y,
            angle: 0,
        });
    }
    map
}

fn add_line(map: &mut udmf::Map, from: Point2<f64>, to: Point2<f64>, sector: usize, outer: bool) {
    let mut vertex = |p: Point2<f64>| {
        if let Some(i) = map.vertices.iter().position(|v| v.x == p.x && v.y == p.y) {
            return i;
        }
        map.vertices.push(Vertex { x: p.x, y: p.y });
        map.vertices.len() - 1
    };
    let (v1, v2) = (vertex(from), vertex(to));
    map.sidedefs.push(Sidedef {
        sector,
        texture: if outer { OUTER_TEXTURE } else { INNER_TEXTURE }.into(),
    });
    map.linedefs.push(Linedef {
        v1,
        v2,
        side: map.sidedefs.len() - 1,
    });
}

/// A boundary line of the room, its front (right of `from → to`) facing the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Start.
    pub from: Point2<f64>,
    /// End.
    pub to: Point2<f64>,
    /// On the room's outer walls (else a maze block's side).
    pub outer: bool,
}

/// The boundary of the room's floor: the room's rectangle less the maze walls' blocks, traced
/// on the grid of every block's edges, collinear runs merged.
pub fn room_boundary(geometry: &MapGeometry) -> Vec<Edge> {
    let blocks: Vec<sim::map::Rect> = geometry.inner_blocks().collect();
    let room = geometry.room;
    let mut xs = vec![room.min.x, room.max.x];
    let mut ys = vec![room.min.y, room.max.y];
    for b in &blocks {
        xs.extend([b.min.x, b.max.x]);
        ys.extend([b.min.y, b.max.y]);
    }
    for v in [&mut xs, &mut ys] {
        v.sort_by(f64::total_cmp);
        v.dedup();
    }
    let (nx, ny) = (xs.len() - 1, ys.len() - 1);
    // A cell is floor if its centre is in no block.
    let floor = |i: isize, j: isize| -> bool {
        if i < 0 || j < 0 || i >= nx as isize || j >= ny as isize {
            return false;
        }
        let (i, j) = (i as usize, j as usize);
        let c = Point2::new((xs[i] + xs[i + 1]) / 2.0, (ys[j] + ys[j + 1]) / 2.0);
        !blocks.iter().any(|b| b.contains_strictly(c))
    };
    let inside = |i: isize, j: isize| i >= 0 && j >= 0 && i < nx as isize && j < ny as isize;
    // Unit edges of floor cells against non-floor, oriented with the floor on the right.
    let mut edges = Vec::new();
    for i in 0..nx as isize {
        for j in 0..ny as isize {
            if !floor(i, j) {
                continue;
            }
            let (x0, x1) = (xs[i as usize], xs[i as usize + 1]);
            let (y0, y1) = (ys[j as usize], ys[j as usize + 1]);
            let p = Point2::new;
            for (di, dj, from, to) in [
                (-1, 0, p(x0, y0), p(x0, y1)),
                (1, 0, p(x1, y1), p(x1, y0)),
                (0, -1, p(x1, y0), p(x0, y0)),
                (0, 1, p(x0, y1), p(x1, y1)),
            ] {
                if !floor(i + di, j + dj) {
                    edges.push(Edge {
                        from,
                        to,
                        outer: !inside(i + di, j + dj),
                    });
                }
            }
        }
    }
    merge_collinear(edges)
}

/// Joins each edge with the one that starts where it ends, runs the same way and is of the
/// same kind, until none can be joined.
fn merge_collinear(mut edges: Vec<Edge>) -> Vec<Edge> {
    // Not f64::signum, which gives 1 for 0.
    let sign = |d: f64| (d > 0.0) as i8 - (d < 0.0) as i8;
    let dir = |e: &Edge| (sign(e.to.x - e.from.x), sign(e.to.y - e.from.y));
    let mut merged = true;
    while merged {
        merged = false;
        'outer: for a in 0..edges.len() {
            for b in 0..edges.len() {
                if a != b
                    && edges[a].to == edges[b].from
                    && dir(&edges[a]) == dir(&edges[b])
                    && edges[a].outer == edges[b].outer
                {
                    edges[a].to = edges[b].to;
                    edges.swap_remove(b);
                    merged = true;
                    break 'outer;
                }
            }
        }
    }
    edges.sort_by(|a, b| {
        (a.from.x, a.from.y)
            .partial_cmp(&(b.from.x, b.from.y))
            .unwrap()
    });
    edges
}
