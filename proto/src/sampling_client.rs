//! How another process asks the daemon for a SupCon batch (the learner, the benchmark, tests).

use std::time::{Duration, Instant};

use crate::sampling::{MAX_SUPCON_BATCH, SamplingRequest, SamplingResponse};
use crate::{PROTOCOL_VERSION, ServiceNames, Versioned, run_config};
use iceoryx2::port::client::Client;
use iceoryx2::prelude::*;
use iceoryx2::response::Response;

/// A SupCon batch in shared memory, as the daemon wrote it.
pub type Batch = Response<ipc::Service, SamplingResponse, ()>;

/// A client of one run's sampling service.
pub struct DaemonClient {
    // The port before the node it was made from.
    client: Client<ipc::Service, SamplingRequest, (), SamplingResponse, ()>,
    _node: Node<ipc::Service>,
    next_id: u64,
    run_id: u64,
}

impl DaemonClient {
    /// Opens the sampling service of the run `prefix` with the id `run_id` (the daemon need not
    /// be up yet).
    pub fn open(prefix: &str, run_id: u64) -> Result<DaemonClient, String> {
        let config = run_config(prefix).map_err(|e| e.to_string())?;
        let names = ServiceNames::new(prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| format!("cannot create an iceoryx2 node for run {prefix}: {e:?}"))?;
        let service = crate::sampling::open_service(&node, &names).map_err(|e| e.to_string())?;
        let client = service
            .client_builder()
            .create()
            .map_err(|e| format!("cannot create a sampling client: {e:?}"))?;
        Ok(DaemonClient {
            client,
            _node: node,
            next_id: 1,
            run_id,
        })
    }

    /// Asks for `batch` stacks, saying the learner has made `learner_updates` updates. A
    /// request that reached no daemon (not up yet, or restarting) is sent again until
    /// `timeout`; `Ok(None)` when none answered by then.
    pub fn request(
        &mut self,
        batch: usize,
        learner_updates: u64,
        timeout: Duration,
    ) -> Result<Option<Batch>, String> {
        assert!(
            batch <= MAX_SUPCON_BATCH,
            "batch of {batch} above {MAX_SUPCON_BATCH}"
        );
        let deadline = Instant::now() + timeout;
        let request_id = self.next_id;
        self.next_id += 1;
        let request = SamplingRequest {
            version: PROTOCOL_VERSION,
            batch_size: batch as u32,
            run_id: self.run_id,
            request_id,
            learner_updates,
        };
        while Instant::now() < deadline {
            let pending = self
                .client
                .send_copy(request)
                .map_err(|e| format!("cannot send a sampling request: {e:?}"))?;
            if pending.number_of_server_connections() == 0 {
                drop(pending);
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
            let mut spins = 0u32;
            while Instant::now() < deadline {
                if let Some(response) = pending
                    .receive()
                    .map_err(|e| format!("cannot receive a SupCon batch: {e:?}"))?
                {
                    response.check(self.run_id).map_err(|e| e.to_string())?;
                    if response.request_id != request_id {
                        return Err(format!(
                            "the daemon answered request {} to request {request_id}",
                            response.request_id
                        ));
                    }
                    return Ok(Some(response));
                }
                if !pending.is_connected() {
                    break;
                }
                // Spin briefly (a batch takes ~0.3 ms), then sleep in short steps.
                spins += 1;
                if spins < 200 {
                    std::hint::spin_loop();
                } else {
                    std::thread::sleep(Duration::from_micros(50));
                }
            }
        }
        Ok(None)
    }
}
