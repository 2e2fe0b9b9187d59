//! Target classes, the paper's six maps (and one small check map), and what an instruction
//! index means on each.
//!
//! An instruction is an index into [`MapName::targets`]; actors, the daemon and the learner all
//! read it through this table, so a label in the goal storage and an instruction given to an
//! actor always name the same object. The geometry of each map lives in the simulator.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// An object class an instruction can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TargetClass {
    /// A keycard (red or blue variant).
    Card,
    /// The green armor.
    Armor,
    /// A skull key (yellow or blue variant).
    Skull,
    /// A bonus item (health bonus or armor bonus variant).
    Bonus,
    /// The red keycard.
    RedCard,
    /// The blue keycard.
    BlueCard,
    /// The chaingun.
    ChainGun,
    /// The health bonus potion.
    HealthBonus,
    /// The armor bonus helmet.
    ArmorBonus,
    /// The shotgun.
    ShotGun,
}

impl TargetClass {
    /// The class's display name, as the paper writes it.
    pub fn name(self) -> &'static str {
        match self {
            TargetClass::Card => "Card",
            TargetClass::Armor => "Armor",
            TargetClass::Skull => "Skull",
            TargetClass::Bonus => "Bonus",
            TargetClass::RedCard => "RedCard",
            TargetClass::BlueCard => "BlueCard",
            TargetClass::ChainGun => "ChainGun",
            TargetClass::HealthBonus => "HealthBonus",
            TargetClass::ArmorBonus => "ArmorBonus",
            TargetClass::ShotGun => "ShotGun",
        }
    }
}

impl fmt::Display for TargetClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a target may spawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Difficulty {
    /// Anywhere in the map.
    Normal,
    /// At least the hard radius (450 units) from the agent's start.
    Hard,
}

impl Difficulty {
    /// `"normal"` or `"hard"`.
    pub fn name(self) -> &'static str {
        match self {
            Difficulty::Normal => "normal",
            Difficulty::Hard => "hard",
        }
    }
}

/// One target of a map: its class and its spawn rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TargetSpec {
    /// The object class.
    pub class: TargetClass,
    /// The spawn rule.
    pub difficulty: Difficulty,
}

const fn normal(class: TargetClass) -> TargetSpec {
    TargetSpec {
        class,
        difficulty: Difficulty::Normal,
    }
}

const fn hard(class: TargetClass) -> TargetSpec {
    TargetSpec {
        class,
        difficulty: Difficulty::Hard,
    }
}

use TargetClass as C;

const STUDIO: [TargetSpec; 4] = [
    normal(C::Card),
    normal(C::Armor),
    normal(C::Skull),
    normal(C::Bonus),
];
const STUDIO_2N2H: [TargetSpec; 4] = [
    normal(C::Card),
    normal(C::Armor),
    hard(C::Skull),
    hard(C::Bonus),
];
const STUDIO_6N: [TargetSpec; 6] = [
    normal(C::RedCard),
    normal(C::BlueCard),
    normal(C::Armor),
    normal(C::ChainGun),
    normal(C::HealthBonus),
    normal(C::ArmorBonus),
];
const STUDIO_3N3H: [TargetSpec; 6] = [
    normal(C::RedCard),
    normal(C::BlueCard),
    normal(C::Armor),
    hard(C::ChainGun),
    hard(C::HealthBonus),
    hard(C::ArmorBonus),
];
const STUDIO_8N: [TargetSpec; 8] = [
    normal(C::RedCard),
    normal(C::BlueCard),
    normal(C::Armor),
    normal(C::Skull),
    normal(C::HealthBonus),
    normal(C::ArmorBonus),
    normal(C::ShotGun),
    normal(C::ChainGun),
];

const TINY_2N: [TargetSpec; 2] = [normal(C::Card), normal(C::Armor)];

/// The paper's six maps, and `tiny-2n`, a small room any working learner masters quickly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MapName {
    /// 4 normal targets in the authors' V1 room.
    #[serde(rename = "studio")]
    Studio,
    /// 2 normal and 2 hard targets in the V1 room.
    #[serde(rename = "studio-2n2h")]
    Studio2N2H,
    /// 2 normal and 2 hard targets in a maze.
    #[serde(rename = "maze-2n2h")]
    Maze2N2H,
    /// 6 normal targets in a 1000×1000 room.
    #[serde(rename = "studio-6n")]
    Studio6N,
    /// 3 normal and 3 hard targets in a 1000×1000 room.
    #[serde(rename = "studio-3n3h")]
    Studio3N3H,
    /// 8 normal targets in a 1000×1000 room.
    #[serde(rename = "studio-8n")]
    Studio8N,
    /// Not the paper's: 2 normal targets in a 256×256 room with a 12-step limit. A learner
    /// that works must master it within a few thousand updates (`tests/learns.rs`).
    #[serde(rename = "tiny-2n")]
    Tiny2N,
}

impl MapName {
    /// All maps: the paper's, in its order, then `tiny-2n`.
    pub const ALL: [MapName; 7] = [
        MapName::Studio,
        MapName::Studio2N2H,
        MapName::Maze2N2H,
        MapName::Studio6N,
        MapName::Studio3N3H,
        MapName::Studio8N,
        MapName::Tiny2N,
    ];

    /// The command-line name, e.g. `studio-2n2h`.
    pub fn as_str(self) -> &'static str {
        match self {
            MapName::Studio => "studio",
            MapName::Studio2N2H => "studio-2n2h",
            MapName::Maze2N2H => "maze-2n2h",
            MapName::Studio6N => "studio-6n",
            MapName::Studio3N3H => "studio-3n3h",
            MapName::Studio8N => "studio-8n",
            MapName::Tiny2N => "tiny-2n",
        }
    }

    /// The targets, indexed by instruction.
    pub fn targets(self) -> &'static [TargetSpec] {
        match self {
            MapName::Studio => &STUDIO,
            MapName::Studio2N2H | MapName::Maze2N2H => &STUDIO_2N2H,
            MapName::Studio6N => &STUDIO_6N,
            MapName::Studio3N3H => &STUDIO_3N3H,
            MapName::Studio8N => &STUDIO_8N,
            MapName::Tiny2N => &TINY_2N,
        }
    }

    /// The time limit T, in agent steps (paper, appendix; `tiny-2n`'s is ours).
    pub fn max_steps(self) -> usize {
        match self {
            MapName::Studio => 25,
            MapName::Studio2N2H => 20,
            MapName::Maze2N2H => 30,
            MapName::Studio6N | MapName::Studio3N3H | MapName::Studio8N => 23,
            MapName::Tiny2N => 12,
        }
    }
}

impl fmt::Display for MapName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An unknown map name, with the list of known ones in its message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown map `{0}` (known maps: studio, studio-2n2h, maze-2n2h, studio-6n, studio-3n3h, studio-8n, tiny-2n)"
)]
pub struct UnknownMap(pub String);

impl FromStr for MapName {
    type Err = UnknownMap;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MapName::ALL
            .into_iter()
            .find(|m| m.as_str().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownMap(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{MAX_EPISODE_STEPS, MAX_TARGETS};

    #[test]
    fn names_round_trip_and_unknown_names_list_the_known_ones() {
        for map in MapName::ALL {
            assert_eq!(map.as_str().parse::<MapName>().unwrap(), map);
        }
        let err = "studio-9n".parse::<MapName>().unwrap_err().to_string();
        assert!(
            err.contains("studio-9n") && err.contains("maze-2n2h"),
            "{err}"
        );
    }

    #[test]
    fn limits_cover_every_map() {
        for map in MapName::ALL {
            assert!(map.targets().len() <= MAX_TARGETS);
            assert!(map.max_steps() <= MAX_EPISODE_STEPS);
        }
        assert_eq!(MapName::Studio8N.targets().len(), MAX_TARGETS);
        assert_eq!(MapName::Maze2N2H.max_steps(), MAX_EPISODE_STEPS);
    }

    #[test]
    fn hard_targets_are_where_the_paper_puts_them() {
        let hard = |m: MapName| {
            m.targets()
                .iter()
                .filter(|t| t.difficulty == Difficulty::Hard)
                .count()
        };
        assert_eq!(hard(MapName::Studio), 0);
        assert_eq!(hard(MapName::Studio2N2H), 2);
        assert_eq!(hard(MapName::Maze2N2H), 2);
        assert_eq!(hard(MapName::Studio6N), 0);
        assert_eq!(hard(MapName::Studio3N3H), 3);
        assert_eq!(hard(MapName::Studio8N), 0);
        assert_eq!(hard(MapName::Tiny2N), 0);
    }
}
