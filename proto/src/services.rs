//! Service names and the iceoryx2 configuration of a run, both derived from its prefix.
//!
//! A run prefix (e.g. `run-20261212-a` or a test's unique name) isolates a run twice over: it
//! becomes iceoryx2's `global.prefix`, so the run's shared-memory files carry it, and it starts
//! every service name. Two runs with different prefixes never open each other's services.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

use crate::version::ProtoError;

/// Longest accepted run prefix.
const MAX_PREFIX_LEN: usize = 48;

fn validate_prefix(prefix: &str) -> Result<(), ProtoError> {
    let ok = !prefix.is_empty()
        && prefix.len() <= MAX_PREFIX_LEN
        && prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(ProtoError::InvalidPrefix(prefix.to_string()))
    }
}

/// How the shared-memory and iceoryx2 files of the run `prefix` begin: `lsa_<prefix>_`.
pub fn file_stem(prefix: &str) -> String {
    format!("lsa_{prefix}_")
}

/// The iceoryx2 configuration for a run: the built-in defaults (no config file is read) with
/// `global.prefix` set to `lsa_<prefix>_`.
pub fn run_config(prefix: &str) -> Result<Config, ProtoError> {
    validate_prefix(prefix)?;
    let mut config = Config::default();
    let file_prefix = file_stem(prefix);
    config.global.prefix = FileName::new(file_prefix.as_bytes())
        .map_err(|_| ProtoError::InvalidPrefix(prefix.to_string()))?;
    Ok(config)
}

/// The service names of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Names for the run with this prefix; fails on characters iceoryx2 cannot carry.
    pub fn new(prefix: &str) -> Result<Self, ProtoError> {
        validate_prefix(prefix)?;
        Ok(Self {
            prefix: prefix.to_string(),
        })
    }

    /// The run prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn name(&self, channel: &str) -> String {
        format!("lsa/{}/{channel}", self.prefix)
    }

    /// Whole episodes, actors → learner.
    pub fn rollouts(&self) -> String {
        self.name("rollouts")
    }

    /// Goal states on success, actors → storage daemon.
    pub fn goal_states(&self) -> String {
        self.name("goal-states")
    }

    /// Episode results, actors → storage daemon.
    pub fn episode_results(&self) -> String {
        self.name("episode-results")
    }

    /// The querying distribution, storage daemon → actors.
    pub fn querying(&self) -> String {
        self.name("querying")
    }

    /// SupCon batch requests and responses, learner ↔ storage daemon.
    pub fn sampling(&self) -> String {
        self.name("sampling")
    }

    /// Policy weights, learner → actors.
    pub fn weights(&self) -> String {
        self.name("weights")
    }
}

/// Nodes a service admits: every actor plus the daemon, the learner and a few observers
/// (benchmarks, `inspect`, tests).
pub const MAX_NODES: usize = crate::geometry::MAX_ACTORS + 8;
/// Observers a one-to-many service admits besides the actors.
pub const EXTRA_SUBSCRIBERS: usize = 4;

pub(crate) fn service_name(channel: &'static str, name: &str) -> Result<ServiceName, ProtoError> {
    ServiceName::new(name).map_err(|e| ProtoError::Service {
        channel,
        service: name.to_string(),
        reason: format!("{e:?}"),
    })
}

pub(crate) fn service_error(
    channel: &'static str,
    name: &str,
    e: impl std::fmt::Debug,
) -> ProtoError {
    ProtoError::Service {
        channel,
        service: name.to_string(),
        reason: format!("{e:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_differ_per_prefix_and_per_channel() {
        let a = ServiceNames::new("run-a").unwrap();
        let b = ServiceNames::new("run-b").unwrap();
        let all = |n: &ServiceNames| {
            vec![
                n.rollouts(),
                n.goal_states(),
                n.episode_results(),
                n.querying(),
                n.sampling(),
                n.weights(),
            ]
        };
        let (na, nb) = (all(&a), all(&b));
        for x in &na {
            assert!(!nb.contains(x), "{x} is shared by two prefixes");
            assert_eq!(
                na.iter().filter(|y| *y == x).count(),
                1,
                "{x} names two channels"
            );
        }
        assert_eq!(a.rollouts(), "lsa/run-a/rollouts");
    }

    #[test]
    fn bad_prefixes_are_rejected_with_their_text() {
        for bad in ["", "a/b", "has space", &"x".repeat(49)] {
            let err = ServiceNames::new(bad).unwrap_err();
            assert_eq!(err, ProtoError::InvalidPrefix(bad.to_string()));
            assert!(run_config(bad).is_err());
        }
        assert!(err_text("a/b").contains("`a/b`"));
    }

    fn err_text(prefix: &str) -> String {
        ServiceNames::new(prefix).unwrap_err().to_string()
    }

    #[test]
    fn run_config_sets_the_file_prefix() {
        let config = run_config("t1").unwrap();
        assert_eq!(config.global.prefix.to_string(), "lsa_t1_");
    }
}

/// How a publish-subscribe service is shaped. Every process opens a channel through its
/// module's `open_service`, so all of them agree on these numbers (iceoryx2 fixes them when
/// the service is created and refuses to open it with others).
#[derive(Debug, Clone, Copy)]
pub(crate) struct PubSubShape {
    pub publishers: usize,
    pub subscribers: usize,
    pub buffer: usize,
    pub history: usize,
    /// `true`: a slow subscriber loses its oldest samples (weights, querying).
    /// `false`: the publisher waits (rollouts, goal states, results: nothing is dropped).
    pub safe_overflow: bool,
}

pub(crate) type PubSubFactory<S, T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>;

pub(crate) fn open_pub_sub<S, T>(
    node: &Node<S>,
    channel: &'static str,
    name: &str,
    shape: PubSubShape,
) -> Result<PubSubFactory<S, T>, ProtoError>
where
    S: iceoryx2::service::Service,
    T: std::fmt::Debug + ZeroCopySend + 'static,
{
    node.service_builder(&service_name(channel, name)?)
        .publish_subscribe::<T>()
        .max_nodes(MAX_NODES)
        .max_publishers(shape.publishers)
        .max_subscribers(shape.subscribers)
        .subscriber_max_buffer_size(shape.buffer)
        .history_size(shape.history)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(shape.safe_overflow)
        .open_or_create()
        .map_err(|e| service_error(channel, name, e))
}

/// Removes the files iceoryx2 left for the run `prefix` in `/dev/shm` and under
/// `/tmp/iceoryx2` (a few stay behind after the run's last node is gone, or after a kill -9).
/// Call it only when no process of the run is alive. Returns how many entries it removed.
pub fn remove_stale_files(prefix: &str) -> std::io::Result<usize> {
    validate_prefix(prefix)
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    let stem = file_stem(prefix);
    let mut removed = 0;
    let mut pending = vec![
        std::path::PathBuf::from("/dev/shm"),
        std::path::PathBuf::from("/tmp/iceoryx2"),
    ];
    while let Some(dir) = pending.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let ours = entry.file_name().to_string_lossy().starts_with(&stem);
            if entry.file_type()?.is_dir() {
                if ours {
                    std::fs::remove_dir_all(&path)?;
                    removed += 1;
                } else {
                    pending.push(path);
                }
            } else if ours {
                std::fs::remove_file(&path)?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}
