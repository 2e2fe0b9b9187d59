//! The protocol version every payload carries, and the check receivers make.

/// Version of the payload layouts in this crate. Bump it whenever a payload changes.
/// 2: every payload carries the run id. 3: a rollout carries each step's intrinsic reward.
pub const PROTOCOL_VERSION: u32 = 3;

/// Errors of the inter-process contract.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtoError {
    /// A payload was written by a process built against another protocol version.
    #[error(
        "protocol version mismatch on the {channel} channel: received version {found}, this \
         process speaks version {expected} (rebuild all binaries from one checkout)"
    )]
    VersionMismatch {
        /// The channel the payload arrived on.
        channel: &'static str,
        /// The version this process speaks.
        expected: u32,
        /// The version in the payload.
        found: u32,
    },
    /// A payload of another run arrived on this run's channel (two runs given one prefix).
    #[error(
        "a message on the {channel} channel from run {found:016x} arrived in run {expected:016x}: \
         another run uses this prefix"
    )]
    OtherRun {
        /// The channel the payload arrived on.
        channel: &'static str,
        /// This process's run.
        expected: u64,
        /// The run in the payload.
        found: u64,
    },
    /// The run prefix cannot be used in iceoryx2 file and service names.
    #[error("invalid run prefix `{0}`: use 1 to 48 characters from A-Z, a-z, 0-9, '-' and '_'")]
    InvalidPrefix(String),
    /// iceoryx2 could not open or create a service.
    #[error("cannot open the {channel} service `{service}`: {reason}")]
    Service {
        /// The channel.
        channel: &'static str,
        /// The full service name.
        service: String,
        /// What iceoryx2 reported.
        reason: String,
    },
}

/// A payload that carries a protocol version.
pub trait Versioned {
    /// The channel's name, used in error messages.
    const CHANNEL: &'static str;

    /// The version the sender wrote.
    fn version(&self) -> u32;

    /// The run the sender belongs to.
    fn run_id(&self) -> u64;

    /// `Ok` if the payload was written with this build's [`PROTOCOL_VERSION`].
    fn check_version(&self) -> Result<(), ProtoError> {
        let found = self.version();
        if found == PROTOCOL_VERSION {
            Ok(())
        } else {
            Err(ProtoError::VersionMismatch {
                channel: Self::CHANNEL,
                expected: PROTOCOL_VERSION,
                found,
            })
        }
    }

    /// `Ok` if the payload was written with this build's [`PROTOCOL_VERSION`] by a process of
    /// the run `run_id`.
    fn check(&self, run_id: u64) -> Result<(), ProtoError> {
        self.check_version()?;
        let found = self.run_id();
        if found == run_id {
            Ok(())
        } else {
            Err(ProtoError::OtherRun {
                channel: Self::CHANNEL,
                expected: run_id,
                found,
            })
        }
    }
}

/// Implements [`Versioned`] for payloads with the fields `version: u32` and `run_id: u64`.
macro_rules! versioned {
    ($ty:ty, $channel:literal) => {
        impl $crate::version::Versioned for $ty {
            const CHANNEL: &'static str = $channel;
            fn version(&self) -> u32 {
                self.version
            }
            fn run_id(&self) -> u64 {
                self.run_id
            }
        }
    };
}
pub(crate) use versioned;
