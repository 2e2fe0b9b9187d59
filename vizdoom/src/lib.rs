//! ViZDoom, the engine the paper measured in, as a second backend beside the built-in
//! simulator.
//!
//! - [`scenario`] exports one of our maps as a WAD and a `.cfg` with the same geometry,
//!   targets and time limit, and turns an episode's layout (drawn by `sim` from its seed) into
//!   the console commands that place it, so that a seed means the same room in both engines.
//! - [`wad`], [`udmf`] and [`acs`] are the three formats that takes: the container, the map's
//!   text and the scripts' bytecode.
//! - [`process`] runs one ViZDoom game in a Python process of its own and speaks to it over a
//!   pipe; [`observe`] turns its frames into our 42×42 planes; [`env`] plays our episodes in it
//!   by `sim`'s rules.
#![warn(missing_docs)]

pub mod acs;
pub mod env;
pub mod observe;
pub mod process;
pub mod scenario;
pub mod udmf;
pub mod wad;

#[cfg(test)]
mod tests;
