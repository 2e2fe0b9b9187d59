//! What crosses zenoh: every payload sealed with the protocol version, the run id and the map;
//! the `#[repr(C)]` payloads as their bytes (a rollout only up to its last step), checked for
//! length on the way in; and the learner host's answer to a probe.

use proto::rollout::Rollout;
use proto::{MAX_EPISODE_STEPS, STACK_BYTES};
use serde::{Deserialize, Serialize};

/// What begins every sealed message.
const MAGIC: &[u8; 4] = b"LSAb";

/// What travels before every payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seal {
    /// The sender's [`PROTOCOL_VERSION`].
    pub version: u32,
    /// The sender's run.
    pub run_id: u64,
    /// The sender's map.
    pub map: String,
}

/// `payload` sealed: magic, version, run id, the map's name (one length byte), the payload.
pub fn seal(s: &Seal, payload: &[u8]) -> Vec<u8> {
    let map = s.map.as_bytes();
    let mut out = Vec::with_capacity(17 + map.len() + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&s.version.to_le_bytes());
    out.extend_from_slice(&s.run_id.to_le_bytes());
    out.push(map.len() as u8);
    out.extend_from_slice(map);
    out.extend_from_slice(payload);
    out
}

/// The seal and the payload of a message; the reason when it is not one of ours.
pub fn unseal(bytes: &[u8]) -> Result<(Seal, &[u8]), String> {
    if bytes.len() < 17 || &bytes[..4] != MAGIC {
        return Err(format!(
            "a message of {} bytes without the bridge's seal",
            bytes.len()
        ));
    }
    let version = u32::from_le_bytes(bytes[4..8].try_into().expect("4 bytes"));
    let run_id = u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let n = usize::from(bytes[16]);
    let map = bytes
        .get(17..17 + n)
        .and_then(|m| std::str::from_utf8(m).ok())
        .ok_or("a seal with a broken map name")?
        .to_string();
    Ok((
        Seal {
            version,
            run_id,
            map,
        },
        &bytes[17 + n..],
    ))
}

impl Seal {
    /// Why a message sealed with `self` does not belong to `ours`, in a few words.
    fn mismatch(&self, ours: &Seal) -> Option<String> {
        if self.version != ours.version {
            Some(format!(
                "protocol version {} (this build speaks {})",
                self.version, ours.version
            ))
        } else if self.map != ours.map {
            Some(format!("map {} (this run's is {})", self.map, ours.map))
        } else if self.run_id != ours.run_id {
            Some(format!(
                "run {:016x} (this one is {:016x})",
                self.run_id, ours.run_id
            ))
        } else {
            None
        }
    }
}

/// The learner host's answer to a probe: who it is, and the first actor id the asking host
/// may use (each probe reserves the ids it asks for).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Announce {
    /// Its protocol version.
    pub version: u32,
    /// Its run id, 16 hex digits.
    pub run_id: String,
    /// Its map.
    pub map: String,
    /// Its method (actors of NGU compute its bonus).
    pub method: String,
    /// Its seed (the actors' simulator streams).
    pub seed: u64,
    /// The first of the actor ids reserved for the asking host.
    pub first_actor_id: u32,
}

/// The bytes of a `#[repr(C)]` message.
pub(super) fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: `T` is one of proto's `#[repr(C)]` payloads: plain data with no padding (proto's
    // layout test), fully written by its sender.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// Bytes of a rollout before its observations.
const ROLLOUT_HEAD: usize = size_of::<Rollout>() - MAX_EPISODE_STEPS * STACK_BYTES;

/// The bytes the bridge carries for a rollout of `steps` steps: its head and their
/// observations.
pub fn rollout_wire_len(steps: usize) -> usize {
    ROLLOUT_HEAD + steps.min(MAX_EPISODE_STEPS) * STACK_BYTES
}

/// A rollout's bytes up to its last step's observation.
pub(super) fn rollout_bytes(r: &Rollout) -> &[u8] {
    &bytes_of(r)[..rollout_wire_len(r.steps as usize)]
}

/// Checks that `bytes` are a whole `T`, or for a rollout its head and whole steps.
fn check_len<T: 'static>(bytes: &[u8], what: &str) -> Result<(), String> {
    let fits = if std::any::TypeId::of::<T>() == std::any::TypeId::of::<Rollout>() {
        bytes.len() >= ROLLOUT_HEAD
            && (bytes.len() - ROLLOUT_HEAD).is_multiple_of(STACK_BYTES)
            && bytes.len() <= size_of::<T>()
    } else {
        bytes.len() == size_of::<T>()
    };
    if fits {
        Ok(())
    } else {
        Err(format!("a {what} of {} bytes", bytes.len()))
    }
}

/// The payload of a message sealed for this run (`ours`); the reason when it is not.
pub(super) fn ours_only<'a>(bytes: &'a [u8], ours: &Seal) -> Result<&'a [u8], String> {
    let (seal, payload) = unseal(bytes)?;
    match seal.mismatch(ours) {
        Some(why) => Err(why),
        None => Ok(payload),
    }
}

/// [`ours_only`], the payload checked by [`check_len`] as a `T`.
pub(super) fn payload_of<'a, T: 'static>(
    bytes: &'a [u8],
    ours: &Seal,
    what: &str,
) -> Result<&'a [u8], String> {
    let payload = ours_only(bytes, ours)?;
    check_len::<T>(payload, what)?;
    Ok(payload)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::PROTOCOL_VERSION;
    use proto::episode::EpisodeResult;

    /// A seal round-trips, and each mismatch is named: protocol first, then map, then run.
    #[test]
    fn a_seal_round_trips_and_names_what_differs() {
        let ours = Seal {
            version: PROTOCOL_VERSION,
            run_id: 0xab,
            map: "studio-2n2h".into(),
        };
        let sealed = seal(&ours, b"payload");
        let (got, payload) = unseal(&sealed).unwrap();
        assert_eq!((&got, payload), (&ours, &b"payload"[..]));
        assert_eq!(got.mismatch(&ours), None);
        let other_run = Seal {
            run_id: 0xcd,
            ..ours.clone()
        };
        assert_eq!(
            other_run.mismatch(&ours).unwrap(),
            "run 00000000000000cd (this one is 00000000000000ab)"
        );
        let other_map = Seal {
            map: "maze-2n2h".into(),
            ..other_run.clone()
        };
        assert!(
            other_map
                .mismatch(&ours)
                .unwrap()
                .starts_with("map maze-2n2h")
        );
        let other_build = Seal {
            version: PROTOCOL_VERSION + 1,
            ..other_map
        };
        assert!(
            other_build
                .mismatch(&ours)
                .unwrap()
                .starts_with("protocol version")
        );
        assert!(unseal(b"LSAx0000000000000").is_err());
        assert!(unseal(&sealed[..10]).is_err());
    }

    /// A rollout travels up to its last step: its head and 3 stacks for a 3-step episode.
    #[test]
    fn a_rollout_travels_up_to_its_last_step() {
        let mut r: Box<Rollout> = Box::new(unsafe { std::mem::zeroed() });
        r.steps = 3;
        let bytes = rollout_bytes(&r);
        assert_eq!(bytes.len(), ROLLOUT_HEAD + 3 * STACK_BYTES);
        assert_eq!(ROLLOUT_HEAD, 312);
        assert_eq!(rollout_wire_len(99), size_of::<Rollout>());
        assert!(check_len::<Rollout>(bytes, "rollout").is_ok());
        assert!(check_len::<Rollout>(&bytes[..bytes.len() - 1], "rollout").is_err());
        assert!(check_len::<EpisodeResult>(&[0; 3], "episode result").is_err());
    }
}
