//! What each target class looks like: a few flat-coloured rectangles of a billboard sprite,
//! sized like the Doom sprites they stand for (units: map units, bottom at the floor).
//!
//! Classes with two variants on the 4-class maps (SPEC §3: Card red or blue, Skull yellow or
//! blue, Bonus health or armor bonus) draw one of them per episode; Armor is always the green
//! armor, as in V1. Variants share their class's shape, so the shape names the class.

use proto::TargetClass;

/// One rectangle of a sprite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    /// Horizontal offset of the rectangle's centre from the sprite's centre.
    pub dx: f32,
    /// Half of the rectangle's width.
    pub half_width: f32,
    /// Height of the rectangle's bottom above the floor.
    pub bottom: f32,
    /// Height of the rectangle's top above the floor.
    pub top: f32,
    /// Colour.
    pub rgb: [u8; 3],
}

const fn part(dx: f32, half_width: f32, bottom: f32, top: f32, rgb: [u8; 3]) -> Part {
    Part {
        dx,
        half_width,
        bottom,
        top,
        rgb,
    }
}

/// A sprite: its parts, drawn in order (later parts over earlier ones).
pub type Look = &'static [Part];

const RED_CARD: [Part; 2] = [
    part(0.0, 7.0, 0.0, 16.0, [215, 30, 30]),
    part(0.0, 7.0, 12.0, 16.0, [235, 235, 235]),
];
const BLUE_CARD: [Part; 2] = [
    part(0.0, 7.0, 0.0, 16.0, [35, 60, 225]),
    part(0.0, 7.0, 12.0, 16.0, [235, 235, 235]),
];
const GREEN_ARMOR: [Part; 2] = [
    part(0.0, 15.0, 0.0, 17.0, [45, 175, 50]),
    part(0.0, 5.0, 4.0, 14.0, [20, 95, 25]),
];
const YELLOW_SKULL: [Part; 2] = [
    part(0.0, 8.0, 0.0, 16.0, [235, 205, 40]),
    part(0.0, 6.0, 9.0, 12.0, [45, 30, 20]),
];
const BLUE_SKULL: [Part; 2] = [
    part(0.0, 8.0, 0.0, 16.0, [60, 105, 240]),
    part(0.0, 6.0, 9.0, 12.0, [45, 30, 20]),
];
const HEALTH_BONUS: [Part; 2] = [
    part(0.0, 5.0, 0.0, 14.0, [70, 130, 255]),
    part(0.0, 3.0, 14.0, 18.0, [215, 215, 230]),
];
const ARMOR_BONUS: [Part; 2] = [
    part(0.0, 8.0, 0.0, 12.0, [130, 205, 85]),
    part(0.0, 5.0, 12.0, 15.0, [95, 160, 60]),
];
const CHAINGUN: [Part; 2] = [
    part(0.0, 24.0, 0.0, 10.0, [115, 115, 125]),
    part(-6.0, 12.0, 10.0, 14.0, [70, 70, 80]),
];
const SHOTGUN: [Part; 2] = [
    part(0.0, 20.0, 0.0, 7.0, [140, 95, 50]),
    part(4.0, 18.0, 7.0, 10.0, [95, 95, 105]),
];

/// The looks a class can take; one is drawn per episode.
pub fn variants(class: TargetClass) -> &'static [Look] {
    match class {
        TargetClass::Card => &[&RED_CARD, &BLUE_CARD],
        TargetClass::Armor => &[&GREEN_ARMOR],
        TargetClass::Skull => &[&YELLOW_SKULL, &BLUE_SKULL],
        TargetClass::Bonus => &[&HEALTH_BONUS, &ARMOR_BONUS],
        TargetClass::RedCard => &[&RED_CARD],
        TargetClass::BlueCard => &[&BLUE_CARD],
        TargetClass::ChainGun => &[&CHAINGUN],
        TargetClass::HealthBonus => &[&HEALTH_BONUS],
        TargetClass::ArmorBonus => &[&ARMOR_BONUS],
        TargetClass::ShotGun => &[&SHOTGUN],
    }
}

/// The colour that dominates a look (its first part): the class colour a test looks for.
pub fn main_colour(look: Look) -> [u8; 3] {
    look[0].rgb
}
