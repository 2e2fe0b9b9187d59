//! The export read back: the WAD parsed, its TEXTMAP parsed, and the geometry and things
//! checked against `sim`'s map, computed apart from how the export builds them.

use std::collections::HashMap;

use nalgebra::Point2;
use proto::MapName;
use sim::map::MapGeometry;

use crate::scenario::{self, Scenario};
use crate::udmf::{self, Block};
use crate::wad::Wad;

struct Parsed {
    blocks: Vec<Block>,
}

impl Parsed {
    fn of(scenario: &Scenario) -> Parsed {
        let wad = Wad::parse(&scenario.wad.to_bytes()).unwrap();
        let names: Vec<&str> = wad.lumps.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(
            names,
            ["DECORATE", "MAP01", "TEXTMAP", "BEHAVIOR", "ENDMAP"]
        );
        let text = wad.find("TEXTMAP", Some("MAP01")).unwrap();
        let (namespace, blocks) = udmf::parse(std::str::from_utf8(&text.data).unwrap()).unwrap();
        assert_eq!(namespace, "zdoom");
        Parsed { blocks }
    }

    fn all(&self, kind: &str) -> Vec<&Block> {
        self.blocks.iter().filter(|b| b.kind == kind).collect()
    }

    /// The lines facing `sector`, as (from, to) points.
    fn lines_of(&self, sector: usize) -> Vec<(Point2<f64>, Point2<f64>)> {
        let vertices: Vec<Point2<f64>> = self
            .all("vertex")
            .iter()
            .map(|v| Point2::new(v.number("x").unwrap(), v.number("y").unwrap()))
            .collect();
        let sides = self.all("sidedef");
        self.all("linedef")
            .iter()
            .filter(|l| {
                let side = l.number("sidefront").unwrap() as usize;
                sides[side].number("sector").unwrap() as usize == sector
            })
            .map(|l| {
                (
                    vertices[l.number("v1").unwrap() as usize],
                    vertices[l.number("v2").unwrap() as usize],
                )
            })
            .collect()
    }
}

/// Even-odd rule: is `p` inside the region the lines bound?
fn inside(lines: &[(Point2<f64>, Point2<f64>)], p: Point2<f64>) -> bool {
    let mut crossings = 0;
    for (a, b) in lines {
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if x > p.x {
                crossings += 1;
            }
        }
    }
    crossings % 2 == 1
}

/// Is `p` on the floor by `sim`'s geometry: inside the room and outside every maze wall's
/// block.
fn floor_by_sim(geometry: &MapGeometry, p: Point2<f64>) -> bool {
    geometry.room.contains_strictly(p) && !geometry.inner_blocks().any(|b| b.contains_strictly(p))
}

#[test]
fn every_map_bounds_the_same_floor_as_the_simulator() {
    for map in MapName::ALL {
        let geometry = MapGeometry::new(map);
        let parsed = Parsed::of(&Scenario::new(map));
        let lines = parsed.lines_of(0);
        // On a grid of 150 × 150 points over the room and around it, off every wall line.
        let (lo, hi) = (geometry.room.min.x - 20.0, geometry.room.max.x + 20.0);
        let step = (hi - lo) / 150.0;
        for j in 0..150 {
            for i in 0..150 {
                let p = Point2::new(lo + (i as f64 + 0.37) * step, lo + (j as f64 + 0.21) * step);
                assert_eq!(
                    inside(&lines, p),
                    floor_by_sim(&geometry, p),
                    "{map}: ({:.2}, {:.2})",
                    p.x,
                    p.y
                );
            }
        }
    }
}

#[test]
fn lines_face_the_floor_and_close_into_loops() {
    for map in MapName::ALL {
        let geometry = MapGeometry::new(map);
        let parsed = Parsed::of(&Scenario::new(map));
        let lines = parsed.lines_of(0);
        let mut degree: HashMap<(u64, u64), (u32, u32)> = HashMap::new();
        for (a, b) in &lines {
            // The right of a → b is floor, the left is not, half a unit off the midpoint.
            let mid = Point2::new((a.x + b.x) / 2.0, (a.y + b.y) / 2.0);
            let d = (b - a).normalize();
            let right = Point2::new(mid.x + d.y * 0.5, mid.y - d.x * 0.5);
            let left = Point2::new(mid.x - d.y * 0.5, mid.y + d.x * 0.5);
            assert!(floor_by_sim(&geometry, right), "{map}: {a} → {b}");
            assert!(!floor_by_sim(&geometry, left), "{map}: {a} → {b}");
            degree.entry((a.x.to_bits(), a.y.to_bits())).or_default().1 += 1;
            degree.entry((b.x.to_bits(), b.y.to_bits())).or_default().0 += 1;
        }
        assert!(
            degree.values().all(|&d| d == (1, 1)),
            "{map}: a vertex where more or fewer than two lines meet"
        );
    }
    // Worked by hand: studio's floor is the 768-unit square, 4 lines in 1 loop. The maze's
    // 8 walls make 3 blocks (the start box; the middle ring's left, top and right walls; its
    // bottom wall, cut off by the two gaps), none touching the outer walls: 4 loops.
    let studio = Parsed::of(&Scenario::new(MapName::Studio)).lines_of(0);
    assert_eq!((studio.len(), loops(&studio)), (4, 1));
    assert_eq!(
        loops(&Parsed::of(&Scenario::new(MapName::Maze2N2H)).lines_of(0)),
        4
    );
}

/// How many closed loops the lines make, following each line to the one starting at its end.
fn loops(lines: &[(Point2<f64>, Point2<f64>)]) -> usize {
    let mut seen = vec![false; lines.len()];
    let mut count = 0;
    for first in 0..lines.len() {
        if seen[first] {
            continue;
        }
        count += 1;
        let mut at = first;
        while !seen[at] {
            seen[at] = true;
            at = lines
                .iter()
                .position(|(from, _)| *from == lines[at].1)
                .expect("every line's end starts another");
        }
    }
    count
}

#[test]
fn things_are_the_start_and_one_per_variant_in_the_closet() {
    let scenario = Scenario::new(MapName::Studio2N2H);
    let parsed = Parsed::of(&scenario);
    let things = parsed.all("thing");
    assert_eq!(
        things[0].number("type").unwrap(),
        1.0,
        "player 1 start first"
    );
    assert_eq!(things[0].number("x").unwrap(), 420.0);
    assert_eq!(things[0].number("y").unwrap(), 420.0);
    assert_eq!(things[0].number("angle").unwrap(), 259.0);
    // Studio-2N2H: Card (red, blue), Armor, Skull (yellow, blue), Bonus (health, armor).
    let actors: Vec<&str> = scenario.things.iter().map(|t| t.actor.as_str()).collect();
    assert_eq!(
        actors,
        [
            "LsaRedCard",
            "LsaBlueCard",
            "LsaGreenArmor",
            "LsaYellowSkull",
            "LsaBlueSkull",
            "LsaHealthBonus",
            "LsaArmorBonus"
        ]
    );
    for (thing, block) in scenario.things.iter().zip(&things[1..]) {
        assert_eq!(block.number("id").unwrap(), f64::from(thing.tid));
        let item = thing.actor.strip_prefix("Lsa").unwrap();
        assert_eq!(
            block.number("type").unwrap(),
            f64::from(scenario::editor_number(item))
        );
        assert_eq!(block.number("x").unwrap(), scenario.closet.x);
        assert!(
            block.number("x").unwrap() > 816.0 + 128.0,
            "beyond the room"
        );
    }
    let tids: Vec<u16> = scenario.things.iter().map(|t| t.tid).collect();
    assert_eq!(tids, [1, 2, 3, 4, 5, 6, 7]);
    // The closet is a sector of its own, its 4 lines facing it.
    assert_eq!(parsed.all("sector").len(), 2);
    let closet = parsed.lines_of(1);
    assert_eq!(closet.len(), 4);
    assert!(inside(&closet, scenario.closet));
}

#[test]
fn each_class_has_one_doom_item_per_look() {
    for map in MapName::ALL {
        for spec in map.targets() {
            assert_eq!(
                scenario::doom_items(spec.class).len(),
                sim::look::variants(spec.class).len(),
                "{}",
                spec.class
            );
        }
    }
    let wad = Scenario::new(MapName::Studio).wad;
    let decorate = std::str::from_utf8(&wad.find("DECORATE", None).unwrap().data).unwrap();
    assert!(decorate.contains("actor LsaGreenArmor : GreenArmor 30003 { -SPECIAL -COUNTITEM }"));
}

#[test]
fn the_scripts_are_one_per_thing_and_two_for_the_player() {
    let scenario = Scenario::new(MapName::Studio8N);
    let lump = &scenario.wad.find("BEHAVIOR", Some("MAP01")).unwrap().data;
    let word = |at: usize| u32::from_le_bytes(lump[at..at + 4].try_into().unwrap());
    let directory = word(4) as usize;
    let count = word(directory) as usize;
    let numbers: Vec<u32> = (0..count).map(|i| word(directory + 4 + 12 * i)).collect();
    let args: Vec<u32> = (0..count).map(|i| word(directory + 12 + 12 * i)).collect();
    let mut expected: Vec<u32> = (1..=scenario.things.len() as u32).collect();
    expected.extend([
        u32::from(scenario::TURN_SCRIPT),
        u32::from(scenario::MOVE_PLAYER_SCRIPT),
    ]);
    assert_eq!(numbers, expected);
    assert!(args[..count - 2].iter().all(|&a| a == 2));
    assert_eq!(&args[count - 2..], &[1, 2]);
}

#[test]
fn an_episode_is_laid_out_by_one_puke_per_target_and_the_heading() {
    let scenario = Scenario::new(MapName::Studio2N2H);
    let mut env = sim::Env::new(MapName::Studio2N2H, 7);
    env.set_rendering(false);
    env.reset(0);
    let commands = scenario.layout_commands(env.items(), env.heading());
    assert_eq!(commands.len(), 5);
    for (target, (item, command)) in env.items().iter().zip(&commands).enumerate() {
        let words: Vec<&str> = command.split(' ').collect();
        assert_eq!(words[0], "puke");
        let tid: u16 = words[1].parse().unwrap();
        let thing = scenario.things.iter().find(|t| t.tid == tid).unwrap();
        assert_eq!(thing.target, target);
        let x: f64 = words[2].parse().unwrap();
        let y: f64 = words[3].parse().unwrap();
        assert!((x / 65536.0 - item.pos.x).abs() <= 0.5 / 65536.0);
        assert!((y / 65536.0 - item.pos.y).abs() <= 0.5 / 65536.0);
    }
    // 259.19° (V1's heading) in 1/65536 turns: 259.19 / 360 · 65536 = 47184.1 → 47184.
    assert_eq!(commands[4], "puke 900 47184");
    // Worked by hand: 300.25 units = 300.25 · 65536 = 19677184.
    assert_eq!(scenario::fixed(300.25), 19_677_184);
    assert_eq!(
        scenario.move_player_command(Point2::new(300.25, 0.5)),
        "puke 901 19677184 32768"
    );
}

#[test]
fn the_cfg_names_the_wad_and_the_paper_setup() {
    let cfg = Scenario::new(MapName::Studio).cfg("studio.wad");
    for line in [
        "doom_scenario_path = studio.wad",
        "doom_map = map01",
        "episode_timeout = 102", // 25 steps · 4 tics + 2
        "screen_resolution = RES_160X120",
        "depth_buffer_enabled = true",
        "render_weapon = false",
        "available_buttons = { TURN_LEFT TURN_RIGHT MOVE_FORWARD }",
        "game_args = +cl_run 1",
    ] {
        assert!(cfg.lines().any(|l| l == line), "no line {line:?} in\n{cfg}");
    }
}
