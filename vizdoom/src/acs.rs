//! A tiny assembler for ACS, the bytecode of Doom maps' scripts, in its first ("ACS\0") format,
//! which ZDoom and so ViZDoom still load: the lump starts with `ACS\0` and the offset of the
//! script directory; the code follows, every p-code and every argument a little-endian 32-bit
//! word; the directory is a script count, then (number, code offset, argument count) per
//! script, then a string count (always 0 here).
//!
//! We need no compiler for it: our scripts only move things. A script's arguments are its first
//! local variables, and ZDoom's console command `puke N a b` starts script `N` with them, which
//! is how an episode's layout reaches the engine (see [`crate::scenario`]).

/// The p-codes used here, numbered as in ZDoom's `p_acs.h` (the `PCD_` enum; the same numbers
/// in ViZDoom 1.3's copy of it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Op {
    /// `PCD_TERMINATE` (1): end the script.
    Terminate,
    /// `PCD_PUSHNUMBER` (3): push a constant.
    PushNumber(i32),
    /// `PCD_PUSHSCRIPTVAR` (28): push a local variable (the first ones are the arguments).
    PushScriptVar(u8),
    /// `PCD_DROP` (54): pop and forget.
    Drop,
    /// `PCD_SETACTORANGLE` (276): pops (tid, angle in 1/65536 turns); tid 0 is the activator.
    SetActorAngle,
    /// `PCD_SETACTORPOSITION` (283): pops (tid, x, y, z in 16.16 fixed point, fog); pushes
    /// whether the thing fits there.
    SetActorPosition,
}

impl Op {
    /// The p-code number.
    pub fn code(self) -> u32 {
        match self {
            Op::Terminate => 1,
            Op::PushNumber(_) => 3,
            Op::PushScriptVar(_) => 28,
            Op::Drop => 54,
            Op::SetActorAngle => 276,
            Op::SetActorPosition => 283,
        }
    }

    fn write(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.code().to_le_bytes());
        match self {
            Op::PushNumber(n) => out.extend_from_slice(&n.to_le_bytes()),
            Op::PushScriptVar(v) => out.extend_from_slice(&u32::from(v).to_le_bytes()),
            _ => {}
        }
    }
}

/// One closed script (started only by `puke` or a line special).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Script {
    /// Its number, 1 to 999 (0 is reserved; the format keeps the type in the thousands).
    pub number: u16,
    /// How many arguments it takes (at most 4, what `puke` passes).
    pub args: u8,
    /// Its code; it should end with [`Op::Terminate`].
    pub code: Vec<Op>,
}

/// The `BEHAVIOR` lump holding `scripts`.
pub fn behavior(scripts: &[Script]) -> Vec<u8> {
    let mut code = Vec::new();
    let mut offsets = Vec::with_capacity(scripts.len());
    for script in scripts {
        assert!(
            (1..1000).contains(&script.number),
            "script numbers are 1 to 999"
        );
        assert!(script.args <= 4, "puke passes at most 4 arguments");
        offsets.push(8 + code.len() as u32);
        for &op in &script.code {
            op.write(&mut code);
        }
    }
    let mut out = Vec::with_capacity(8 + code.len() + 8 + 12 * scripts.len());
    out.extend_from_slice(b"ACS\0");
    out.extend_from_slice(&(8 + code.len() as u32).to_le_bytes());
    out.extend_from_slice(&code);
    out.extend_from_slice(&(scripts.len() as u32).to_le_bytes());
    for (script, offset) in scripts.iter().zip(offsets) {
        out.extend_from_slice(&u32::from(script.number).to_le_bytes());
        out.extend_from_slice(&offset.to_le_bytes());
        out.extend_from_slice(&u32::from(script.args).to_le_bytes());
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    out
}

/// `script number (x, y) { SetActorPosition(tid, x, y, 0, false); }`: moves thing `tid` (0: the
/// player who pukes it) to `(x, y)` on the floor, both given in 16.16 fixed point.
pub fn move_thing(number: u16, tid: i32) -> Script {
    Script {
        number,
        args: 2,
        code: vec![
            Op::PushNumber(tid),
            Op::PushScriptVar(0),
            Op::PushScriptVar(1),
            Op::PushNumber(0),
            Op::PushNumber(0),
            Op::SetActorPosition,
            Op::Drop,
            Op::Terminate,
        ],
    }
}

/// `script number (angle) { SetActorAngle(0, angle); }`: turns the player who pukes it to
/// `angle`, in 1/65536 of a turn.
pub fn turn_player(number: u16) -> Script {
    Script {
        number,
        args: 1,
        code: vec![
            Op::PushNumber(0),
            Op::PushScriptVar(0),
            Op::SetActorAngle,
            Op::Terminate,
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(bytes: &[u8]) -> Vec<u32> {
        bytes
            .chunks_exact(4)
            .map(|w| u32::from_le_bytes(w.try_into().unwrap()))
            .collect()
    }

    #[test]
    fn the_lump_is_laid_out_word_by_word() {
        let lump = behavior(&[turn_player(900), move_thing(3, 7)]);
        assert_eq!(&lump[..4], b"ACS\0");
        let w = words(&lump[4..]);
        // Worked by hand: turn_player is 6 words (two pushes of two words each, then two
        // p-codes), move_thing 13 (five pushes, three p-codes); the directory follows them.
        let turn = [3, 0, 28, 0, 276, 1];
        let mov = [3, 7, 28, 0, 28, 1, 3, 0, 3, 0, 283, 54, 1];
        let code_len = 4 * (turn.len() + mov.len()) as u32;
        assert_eq!(w[0], 8 + code_len, "the directory's offset");
        assert_eq!(&w[1..7], &turn);
        assert_eq!(&w[7..20], &mov);
        // Directory: 2 scripts, (900, 8, 1 argument), (3, 8 + 24, 2), then 0 strings.
        assert_eq!(&w[20..], &[2, 900, 8, 1, 3, 8 + 24, 2, 0]);
    }
}
