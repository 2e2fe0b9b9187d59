//! What the evaluator reads of a goal-storage snapshot written by the storage daemon: the two
//! processes share only the format in `proto::snapshot`, so this is checked across the crates.

use actor::eval::goal_state_values;
use candle_core::{Device, Tensor};
use model::{LstmState, ModelConfig, Policy, SeededInit};
use proto::{MapName, STACK_BYTES};
use storage_daemon::{config::DaemonConfig, state::State, storage::Entry};

/// A snapshot holding 12 goal states of Card (the two oldest black, the ten newest
/// grey) and one of Skull: Card's value is the mean of the ten newest, each valued alone
/// with Card as the instruction and a zero LSTM state; Armor and Bonus have none; without
/// a snapshot nothing is valued.
#[test]
fn goal_state_values_are_of_the_newest_ten_per_target() {
    let dir = std::env::temp_dir().join(format!("lsa-values-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let map = MapName::Studio2N2H;
    let policy = Policy::new(
        &ModelConfig::paper(4),
        SeededInit::inference_builder(9, &Device::Cpu),
    )
    .unwrap();
    assert_eq!(
        goal_state_values(&policy, &dir, map, 10).unwrap(),
        vec![None; 4]
    );
    let mut state = State::new(DaemonConfig::new(map, "lsa").unwrap());
    let stack = |i: usize| -> Vec<u8> {
        let base = if i < 2 { 0 } else { 60 + 13 * i };
        (0..STACK_BYTES).map(|p| (base + p % 7) as u8).collect()
    };
    let entry = |label| Entry {
        label,
        actor_id: 0,
        episode_id: 0,
        arrival_update: 0,
    };
    for i in 0..12 {
        state.add_goal(entry(0), &stack(i)).unwrap();
    }
    state.add_goal(entry(2), &stack(20)).unwrap();
    storage_daemon::snapshot::write(&state, &dir).unwrap();
    let alone = |s: Vec<u8>, x: u32| -> f64 {
        let zero = Tensor::zeros((1, 256), candle_core::DType::F32, &Device::Cpu).unwrap();
        let out = policy
            .step(
                &Tensor::from_vec(s, (1, 16, 42, 42), &Device::Cpu).unwrap(),
                &Tensor::from_vec(vec![x], 1, &Device::Cpu).unwrap(),
                &LstmState {
                    h: zero.clone(),
                    c: zero,
                },
            )
            .unwrap();
        f64::from(out.value.to_vec1::<f32>().unwrap()[0])
    };
    let card = (2..12).map(|i| alone(stack(i), 0)).sum::<f64>() / 10.0;
    let values = goal_state_values(&policy, &dir, map, 10).unwrap();
    assert!(
        (values[0].unwrap() - card).abs() < 1e-5,
        "{values:?} vs {card}"
    );
    assert!((values[2].unwrap() - alone(stack(20), 2)).abs() < 1e-5);
    assert_eq!((values[1], values[3]), (None, None));
    std::fs::remove_dir_all(dir).unwrap();
}
