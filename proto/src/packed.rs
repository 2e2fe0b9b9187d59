//! A goal state's stack as the goal storage keeps it: one zstd frame per stack.
//!
//! A stack is four 42×42 RGB-D frames, 28,224 bytes, and most of it is wall, floor and
//! ceiling in a few flat colours, with four frames that differ little; zstd packs a goal state
//! of a real run about tenfold. The storage daemon packs each goal state as it arrives, holds
//! it packed in memory and writes it packed to its snapshot (format 2 of `snapshot`), and
//! unpacks the stacks of a SupCon batch straight into the shared-memory response. Each stack is
//! its own frame, so any one of them is unpacked alone and an eviction frees exactly its bytes.
//!
//! The level is the daemon's `--compression-level`; [`DEFAULT_LEVEL`] was picked with the
//! codec table of `storage-daemon bench` (the numbers are in the README's reliability
//! section).

use crate::STACK_BYTES;

/// The level the daemon packs with unless told otherwise.
pub const DEFAULT_LEVEL: i32 = 3;

/// The largest packed stack zstd can produce (its bound for an incompressible input); a
/// snapshot that claims a longer one is corrupt.
pub fn max_packed_bytes() -> usize {
    zstd::zstd_safe::compress_bound(STACK_BYTES)
}

/// A level zstd accepts, or one line naming it and the range.
pub fn check_level(level: i32) -> Result<(), String> {
    let range = zstd::compression_level_range();
    if range.contains(&level) {
        Ok(())
    } else {
        Err(format!(
            "compression level {level} is outside zstd's {}..={}",
            range.start(),
            range.end()
        ))
    }
}

/// Packs stacks at one level, reusing its zstd context.
pub struct Packer {
    level: i32,
    compressor: zstd::bulk::Compressor<'static>,
}

impl Packer {
    /// A packer at `level`; a level zstd does not accept is one line naming it and the range.
    pub fn new(level: i32) -> Result<Packer, String> {
        check_level(level)?;
        let compressor = zstd::bulk::Compressor::new(level)
            .map_err(|e| format!("cannot make a zstd compressor at level {level}: {e}"))?;
        Ok(Packer { level, compressor })
    }

    /// The level it packs at.
    pub fn level(&self) -> i32 {
        self.level
    }

    /// `stack` packed into a buffer of exactly its packed length.
    pub fn pack(&mut self, stack: &[u8]) -> Box<[u8]> {
        assert_eq!(stack.len(), STACK_BYTES, "one stack");
        // A buffer of zstd's bound always suffices, so compression cannot fail for want of
        // room, and an in-memory frame has no other way to fail.
        self.compressor
            .compress(stack)
            .expect("a stack packs into zstd's bound")
            .into_boxed_slice()
    }
}

/// Unpacks stacks, reusing one zstd context.
pub struct Unpacker {
    decompressor: zstd::bulk::Decompressor<'static>,
}

impl Default for Unpacker {
    fn default() -> Self {
        Unpacker::new()
    }
}

impl Unpacker {
    /// A fresh context.
    pub fn new() -> Unpacker {
        Unpacker {
            decompressor: zstd::bulk::Decompressor::new()
                .expect("zstd allocates a decompression context"),
        }
    }

    /// Unpacks `packed` into `out` (one stack); bytes that are not one zstd frame of exactly
    /// one stack are an error saying what was found.
    pub fn unpack(&mut self, packed: &[u8], out: &mut [u8]) -> Result<(), String> {
        assert_eq!(out.len(), STACK_BYTES, "room for one stack");
        let n = self
            .decompressor
            .decompress_to_buffer(packed, out)
            .map_err(|e| {
                format!(
                    "a packed stack of {} bytes does not unpack: {e}",
                    packed.len()
                )
            })?;
        if n != STACK_BYTES {
            return Err(format!(
                "a packed stack unpacks to {n} bytes, not one stack of {STACK_BYTES}"
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four frames of a made-up room: a flat wall above a flat floor, a 6×6 target whose
    /// column moves one pixel per frame, depth rising towards the horizon.
    fn room_stack() -> Vec<u8> {
        let mut s = vec![0u8; STACK_BYTES];
        let plane = 42 * 42;
        for f in 0..4 {
            for y in 0..42 {
                for x in 0..42 {
                    let at = f * 4 * plane + y * 42 + x;
                    let target = (18..24).contains(&y) && (10 + f..16 + f).contains(&x);
                    let (r, g, b) = match (target, y < 20) {
                        (true, _) => (200, 30, 30),
                        (false, true) => (90, 90, 100),
                        (false, false) => (60, 50, 40),
                    };
                    s[at] = r;
                    s[at + plane] = g;
                    s[at + 2 * plane] = b;
                    s[at + 3 * plane] = (y * 6) as u8;
                }
            }
        }
        s
    }

    #[test]
    fn a_stack_round_trips_and_packs_small() {
        let stack = room_stack();
        let mut packer = Packer::new(DEFAULT_LEVEL).unwrap();
        let packed = packer.pack(&stack);
        assert!(
            packed.len() * 10 < STACK_BYTES,
            "{} bytes packed",
            packed.len()
        );
        let mut out = vec![0u8; STACK_BYTES];
        Unpacker::new().unpack(&packed, &mut out).unwrap();
        assert_eq!(out, stack);
    }

    /// Noise does not compress, and still round-trips within zstd's bound.
    #[test]
    fn an_incompressible_stack_stays_within_the_bound() {
        let mut x = 0x9e37_79b9_u32;
        let noise: Vec<u8> = (0..STACK_BYTES)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                x as u8
            })
            .collect();
        let packed = Packer::new(19).unwrap().pack(&noise);
        assert!(packed.len() <= max_packed_bytes());
        let mut out = vec![0u8; STACK_BYTES];
        Unpacker::new().unpack(&packed, &mut out).unwrap();
        assert_eq!(out, noise);
    }

    #[test]
    fn bad_packed_bytes_and_bad_levels_are_one_line_each() {
        let mut out = vec![0u8; STACK_BYTES];
        let mut unpacker = Unpacker::new();
        let err = unpacker.unpack(b"not zstd at all", &mut out).unwrap_err();
        assert!(
            err.contains("15 bytes does not unpack") && !err.contains('\n'),
            "{err}"
        );
        let half = zstd::bulk::compress(&room_stack()[..STACK_BYTES / 2], 3).unwrap();
        let err = unpacker.unpack(&half, &mut out).unwrap_err();
        assert!(err.contains("unpacks to 14112 bytes"), "{err}");
        let err = Packer::new(99).err().unwrap();
        assert!(err.contains("level 99 is outside zstd's"), "{err}");
    }
}
