//! Goal states as a run collects them, for the bench and the tests: the last stack of each
//! episode in which a random agent touched its instructed target in the built-in simulator
//! (what an actor sends the daemon), so that what is packed looks like a run's goal states.

use proto::rollout::Outcome;
use proto::{Action, MapName, NUM_ACTIONS};
use sim::{Env, seeded_rng, uniform_index};

/// `n` goal states of random play on `map`, with their labels, drawn from `seed`.
pub fn random_goal_states(map: MapName, n: usize, seed: u64) -> Vec<(u32, Vec<u8>)> {
    let mut env = Env::new(map, seed);
    let mut rng = seeded_rng(seed, 1);
    let targets = map.targets().len();
    let mut found = Vec::with_capacity(n);
    while found.len() < n {
        let instruction = uniform_index(&mut rng, targets);
        env.reset(instruction);
        loop {
            let last = env.observation().to_vec();
            let action = Action::from_index(uniform_index(&mut rng, NUM_ACTIONS))
                .expect("an action index in range");
            match env.step(action).outcome {
                None => continue,
                Some(Outcome::Success) => found.push((instruction as u32, last)),
                Some(_) => {}
            }
            break;
        }
    }
    found
}
