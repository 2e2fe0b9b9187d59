//! The bridge's side of the run's iceoryx2 services on its own host: its node, and a payload
//! that came over zenoh published into a local service.

use std::time::Duration;

use anyhow::{Result, anyhow};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use proto::ServiceNames;
use proto::rollout::Rollout;

/// The iceoryx2 node of the run's prefix.
pub(super) fn node(prefix: &str) -> Result<(Node<ipc::Service>, ServiceNames)> {
    let names = ServiceNames::new(prefix)?;
    let node = NodeBuilder::new()
        .config(&proto::run_config(prefix)?)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create the bridge's iceoryx2 node: {e:?}"))?;
    Ok((node, names))
}

/// An iceoryx2 port that cannot be opened, as one line naming it.
pub(super) fn port_error<E: std::fmt::Debug>(what: &'static str) -> impl Fn(E) -> anyhow::Error {
    move |e| anyhow!("cannot open the {what} port: {e:?}")
}

/// A publisher into a local service, of payload `T` with user header `H`.
pub(super) type Pub<T, H = ()> = iceoryx2::port::publisher::Publisher<ipc::Service, T, H>;
/// A local publish-subscribe service.
pub(super) type Factory<T, H = ()> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, H>;

/// Publishes `bytes` (checked by [`check_len`]) as a `T` into a local service once it has a
/// reader, the rest of the `T` zeroed; `false` on a signal while waiting.
pub(super) fn publish_bytes<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &Factory<T>,
    publisher: &Pub<T>,
    bytes: &[u8],
) -> Result<bool> {
    while service.dynamic_config().number_of_subscribers() == 0 {
        if node.wait(Duration::from_millis(20)).is_err() {
            return Ok(false);
        }
        let _ = publisher.update_connections();
    }
    let mut sample = publisher
        .loan_uninit()
        .map_err(|e| anyhow!("cannot loan a sample: {e:?}"))?;
    let out = sample.payload_mut().as_mut_ptr().cast::<u8>();
    // SAFETY: `bytes` is at most one `T` long (check_len); the rest of the sample is zeroed, so
    // every byte of the `T` is written before it is taken as initialised.
    let sample = unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), out, bytes.len());
        std::ptr::write_bytes(out.add(bytes.len()), 0, size_of::<T>() - bytes.len());
        sample.assume_init()
    };
    sample
        .send()
        .map_err(|e| anyhow!("cannot publish locally: {e:?}"))?;
    Ok(true)
}

/// A rollout lent by an actor's queue.
pub(super) type RolloutSample = iceoryx2::sample::Sample<ipc::Service, Rollout, ()>;
