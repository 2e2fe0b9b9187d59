//! The protocol version every payload carries, and the check receivers make.

/// Version of the payload layouts in this crate. Bump it whenever a payload changes.
pub const PROTOCOL_VERSION: u32 = 1;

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
}

/// Implements [`Versioned`] for payloads whose first field is `version: u32`.
macro_rules! versioned {
    ($ty:ty, $channel:literal) => {
        impl $crate::version::Versioned for $ty {
            const CHANNEL: &'static str = $channel;
            fn version(&self) -> u32 {
                self.version
            }
        }
    };
}
pub(crate) use versioned;
