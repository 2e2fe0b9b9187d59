//! Observation geometry and episode limits shared by every process.

/// Width of one rendered frame, in pixels.
pub const OBS_WIDTH: usize = 42;
/// Height of one rendered frame, in pixels.
pub const OBS_HEIGHT: usize = 42;
/// Channels of one frame: red, green, blue, depth (all `u8`).
pub const FRAME_CHANNELS: usize = 4;
/// Frames in one observation stack: the frames rendered during the last action's tics.
pub const FRAME_STACK: usize = 4;
/// Channels of the policy input: `FRAME_STACK × FRAME_CHANNELS` (oldest frame first, each
/// frame as R, G, B, D planes).
pub const STACK_CHANNELS: usize = FRAME_STACK * FRAME_CHANNELS;
/// Bytes in one frame plane (`OBS_HEIGHT × OBS_WIDTH`).
pub const PLANE_BYTES: usize = OBS_WIDTH * OBS_HEIGHT;
/// Bytes in one frame (all four planes).
pub const FRAME_BYTES: usize = FRAME_CHANNELS * PLANE_BYTES;
/// Bytes in one observation stack, laid out `[STACK_CHANNELS][OBS_HEIGHT][OBS_WIDTH]`.
pub const STACK_BYTES: usize = STACK_CHANNELS * PLANE_BYTES;
/// Simulator tics each action is repeated for.
pub const TICS_PER_ACTION: usize = 4;
/// Longest episode of any map, in agent steps (Maze-2N2H).
pub const MAX_EPISODE_STEPS: usize = 30;
/// Most targets any map has (Studio-8N).
pub const MAX_TARGETS: usize = 8;
/// Number of discrete actions: turn left, turn right, move forward.
pub const NUM_ACTIONS: usize = 3;
/// Most actor processes one run is sized for; every service is created with room for them.
pub const MAX_ACTORS: usize = 64;

/// One discrete action of the agent, repeated for [`TICS_PER_ACTION`] tics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Action {
    /// Turn counter-clockwise (Doom's angle grows).
    TurnLeft = 0,
    /// Turn clockwise.
    TurnRight = 1,
    /// Thrust forward along the current heading.
    MoveForward = 2,
}

impl Action {
    /// All actions, in index order.
    pub const ALL: [Action; NUM_ACTIONS] =
        [Action::TurnLeft, Action::TurnRight, Action::MoveForward];

    /// The action with the given index, if there is one.
    pub fn from_index(index: usize) -> Option<Action> {
        Self::ALL.get(index).copied()
    }
}
