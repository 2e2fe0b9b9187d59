//! The contract between the processes of an L-SA run.
//!
//! Actors, the storage daemon and the learner agree on four things, all defined here and
//! nowhere else: the geometry of an observation ([`geometry`]), the targets and maps and what
//! an instruction index means on each map ([`maps`]), and the iceoryx2 channels that connect
//! them, one module per channel with its `#[repr(C)]` payload and the service settings every
//! process must use ([`rollout`], [`goal`], [`episode`], [`querying`], [`sampling`],
//! [`weights`]); and where a run directory keeps the learner's checkpoints ([`run_files`]).
//! Service names are derived from a run prefix ([`services`]), so two runs or two
//! tests on one machine never see each other. Every payload carries [`PROTOCOL_VERSION`], which
//! receivers check with [`Versioned::check_version`].
//!
//! This crate holds no behaviour beyond that: no simulator, no learning rule, no process logic.
#![warn(missing_docs)]

pub mod episode;
pub mod geometry;
pub mod goal;
pub mod gradients;
pub mod manifest;
pub mod maps;
pub mod methods;
pub mod packed;
pub mod querying;
pub mod rollout;
pub mod rows;
pub mod run_files;
pub mod sampling;
pub mod sampling_client;
pub mod services;
pub mod snapshot;
pub mod usage;
pub mod version;
pub mod weights;

pub use geometry::*;
pub use maps::{Difficulty, MapName, TargetClass, TargetSpec};
pub use services::{ServiceNames, run_config};
pub use version::{PROTOCOL_VERSION, ProtoError, Versioned};

#[cfg(test)]
mod tests {
    use std::mem::{align_of, size_of};

    use iceoryx2::prelude::*;

    use super::*;
    use crate::episode::EpisodeResult;
    use crate::goal::GoalState;
    use crate::querying::QueryingDistribution;
    use crate::rollout::Rollout;
    use crate::sampling::{MAX_SUPCON_BATCH, SamplingRequest, SamplingResponse};
    use crate::weights::WeightsHeader;

    #[test]
    fn observation_constants_match_the_spec() {
        assert_eq!(STACK_CHANNELS, 16);
        assert_eq!(STACK_BYTES, 16 * 42 * 42);
        assert_eq!(STACK_BYTES, 28_224);
        assert_eq!(FRAME_BYTES * FRAME_STACK, STACK_BYTES);
    }

    /// Each payload is its fields laid end to end with no hidden padding, so what one process
    /// writes another reads byte for byte. The sums are written out field by field.
    #[test]
    fn payload_sizes_and_alignment_are_what_the_fields_say() {
        // version, actor_id, run_id, episode_id, behaviour_version, instruction, steps,
        // rewards, intrinsic, actions, outcome, reserved, observations
        let rollout = 4 + 4 + 8 + 8 + 8 + 4 + 4 + 4 * 30 + 4 * 30 + 30 + 1 + 1 + 30 * 28_224;
        assert_eq!(size_of::<Rollout>(), rollout);
        assert_eq!(align_of::<Rollout>(), 8);
        // version, actor_id, run_id, episode_id, label, reserved, observation
        assert_eq!(size_of::<GoalState>(), 4 + 4 + 8 + 8 + 4 + 4 + 28_224);
        // version, actor_id, run_id, episode_id, behaviour_version, instruction, steps, outcome,
        // reserved[3], episode_return
        assert_eq!(
            size_of::<EpisodeResult>(),
            4 + 4 + 8 + 8 + 8 + 4 + 4 + 1 + 3 + 4
        );
        // version, n_targets, run_id, goal_states, warmup, updates, revision, probabilities, flag, pad
        assert_eq!(
            size_of::<QueryingDistribution>(),
            4 + 4 + 8 + 8 + 8 + 8 + 8 + 8 * 8 + 1 + 7
        );
        assert_eq!(size_of::<SamplingRequest>(), 4 + 4 + 8 + 8 + 8);
        assert_eq!(
            size_of::<SamplingResponse>(),
            4 + 4 + 8 + 8 + 4 + 4 + 4 * MAX_SUPCON_BATCH + MAX_SUPCON_BATCH * 28_224
        );
        assert_eq!(size_of::<WeightsHeader>(), 4 + 4 + 8 + 8 + 8 + 8);
        for align in [
            align_of::<GoalState>(),
            align_of::<EpisodeResult>(),
            align_of::<QueryingDistribution>(),
            align_of::<SamplingRequest>(),
            align_of::<SamplingResponse>(),
            align_of::<WeightsHeader>(),
        ] {
            assert_eq!(align, 8);
        }
    }

    /// The fills write every field: what a sender gives, this build's version, the stacks,
    /// and zeros after them (the uninitialised memory is poisoned with 0xAB first).
    #[test]
    fn the_fills_write_every_field_of_their_payload() {
        use crate::goal::GoalState;
        use crate::rollout::RolloutHeader;
        use crate::sampling::SamplingResponse;
        let mut rollout = Box::<Rollout>::new_uninit();
        // SAFETY: the box holds one `Rollout` of plain bytes; 0xAB poisons it first.
        let rollout = unsafe {
            std::ptr::write_bytes(rollout.as_mut_ptr() as *mut u8, 0xab, size_of::<Rollout>());
            let header = RolloutHeader {
                actor_id: 3,
                run_id: 0x77,
                episode_id: 9,
                behaviour_version: 4,
                instruction: 1,
                steps: 2,
                rewards: [0.5; 30],
                intrinsic: [0.25; 30],
                actions: [2; 30],
                outcome: 1,
            };
            Rollout::fill(rollout.as_mut_ptr(), &header, &[7u8; 2 * 28_224]);
            rollout.assume_init()
        };
        assert_eq!(
            (rollout.version, rollout.run_id, rollout.reserved),
            (PROTOCOL_VERSION, 0x77, 0)
        );
        assert_eq!(
            (rollout.actor_id, rollout.episode_id, rollout.steps),
            (3, 9, 2)
        );
        assert!(rollout.observations[..2 * 28_224].iter().all(|&b| b == 7));
        assert_eq!(rollout.intrinsic, [0.25; 30]);
        assert!(rollout.observations[2 * 28_224..].iter().all(|&b| b == 0));

        let mut goal = Box::<GoalState>::new_uninit();
        // SAFETY: as above, for one `GoalState`.
        let goal = unsafe {
            std::ptr::write_bytes(goal.as_mut_ptr() as *mut u8, 0xab, size_of::<GoalState>());
            GoalState::fill(goal.as_mut_ptr(), (3, 0x77, 9), 2, &[5u8; 28_224]);
            goal.assume_init()
        };
        assert_eq!(
            (goal.version, goal.run_id, goal.label, goal.reserved),
            (PROTOCOL_VERSION, 0x77, 2, 0)
        );
        assert!(goal.observation.iter().all(|&b| b == 5));

        let mut response = Box::<SamplingResponse>::new_uninit();
        let stack = [9u8; 28_224];
        // SAFETY: as above, for one `SamplingResponse`.
        let response = unsafe {
            std::ptr::write_bytes(
                response.as_mut_ptr() as *mut u8,
                0xab,
                size_of::<SamplingResponse>(),
            );
            let filled = SamplingResponse::fill(
                response.as_mut_ptr(),
                (0x77, 5, -1),
                &[1, 3],
                |_, room: &mut [u8]| -> Result<(), ()> {
                    room.copy_from_slice(&stack);
                    Ok(())
                },
            );
            assert_eq!(filled, Ok(()));
            response.assume_init()
        };
        assert_eq!(
            (response.count, response.run_id, response.request_id),
            (2, 0x77, 5)
        );
        assert_eq!((response.focused_target, response.reserved), (-1, 0));
        assert_eq!(&response.labels[..3], &[1, 3, 0]);
        assert!(response.observations[..2 * 28_224].iter().all(|&b| b == 9));
        assert!(response.observations[2 * 28_224..].iter().all(|&b| b == 0));
    }

    #[test]
    fn a_version_mismatch_is_reported_with_both_versions_and_the_channel() {
        let mut result = EpisodeResult {
            version: PROTOCOL_VERSION,
            actor_id: 3,
            run_id: 7,
            episode_id: 9,
            behaviour_version: 0,
            instruction: 1,
            steps: 20,
            outcome: 0,
            reserved: [0; 3],
            episode_return: -0.3,
        };
        assert_eq!(result.check_version(), Ok(()));
        result.version = PROTOCOL_VERSION + 1;
        let err = result.check_version().unwrap_err();
        assert_eq!(
            err,
            ProtoError::VersionMismatch {
                channel: "episode-result",
                expected: PROTOCOL_VERSION,
                found: PROTOCOL_VERSION + 1
            }
        );
        let text = err.to_string();
        assert!(
            text.contains("episode-result") && text.contains(&format!("{}", PROTOCOL_VERSION + 1)),
            "{text}"
        );
        // The version is checked first, then the run.
        assert_eq!(result.check(7), Err(err));
        result.version = PROTOCOL_VERSION;
        assert_eq!(result.check(7), Ok(()));
        let other = result.check(0x2a).unwrap_err();
        assert_eq!(
            other,
            ProtoError::OtherRun {
                channel: "episode-result",
                expected: 0x2a,
                found: 7
            }
        );
        assert_eq!(
            other.to_string(),
            "a message on the episode-result channel from run 0000000000000007 arrived in run \
             000000000000002a: another run uses this prefix"
        );
    }

    /// Every channel opens under a test-unique prefix with room for 64 actors, and a second
    /// open (as a second process would) gets the same settings back.
    #[test]
    fn services_open_with_room_for_64_actors() {
        let prefix = format!("proto-test-{}", std::process::id());
        let config = run_config(&prefix).unwrap();
        let names = ServiceNames::new(&prefix).unwrap();
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .unwrap();

        let rollouts = rollout::open_service(&node, &names).unwrap();
        assert!(rollouts.static_config().max_publishers() >= MAX_ACTORS);
        assert!(rollouts.static_config().max_nodes() >= MAX_ACTORS + 2);
        let goals = goal::open_service(&node, &names).unwrap();
        assert!(goals.static_config().max_publishers() >= MAX_ACTORS);
        let results = episode::open_service(&node, &names).unwrap();
        assert!(results.static_config().max_publishers() >= MAX_ACTORS);
        let querying = querying::open_service(&node, &names).unwrap();
        assert!(querying.static_config().max_subscribers() >= MAX_ACTORS);
        assert_eq!(querying.static_config().history_size(), 1);
        let weights = weights::open_service(&node, &names).unwrap();
        assert!(weights.static_config().max_subscribers() >= MAX_ACTORS);
        let sampling = sampling::open_service(&node, &names).unwrap();
        assert!(sampling.static_config().max_clients() >= 1);

        let again = rollout::open_service(&node, &names).unwrap();
        assert_eq!(
            again.static_config().max_publishers(),
            rollouts.static_config().max_publishers()
        );

        drop((
            rollouts, goals, results, querying, weights, sampling, again, node,
        ));
        services::remove_stale_files(&prefix).unwrap();
        let ours = |e: &std::fs::DirEntry| e.file_name().to_string_lossy().contains(&prefix);
        let left = std::fs::read_dir("/dev/shm")
            .map(|d| d.flatten().filter(ours).count())
            .unwrap_or(0);
        assert_eq!(left, 0, "shared memory of {prefix} left behind");
    }
}
