//! SPEC §3's calibration, as a regression guard: a uniformly random agent on Studio-2N2H
//! succeeds 7–8 % of episodes for each normal instruction and 0.1–0.4 % for each hard one.
//! 400,000 episodes (≈ 0.5 s in release), a fixed seed; the rates are deterministic, so the
//! test fails only if the simulator's difficulty changes.

use actor::random_agent::{Report, play_parallel};
use proto::{Difficulty, MapName};

#[test]
fn a_random_agent_on_studio_2n2h_has_the_papers_success_rates() {
    let tally = play_parallel(MapName::Studio2N2H, 1, 400_000, 2);
    let report = Report::new(MapName::Studio2N2H, &tally);
    for t in &report.targets {
        let range = match t.difficulty {
            Difficulty::Normal => 0.07..=0.08,
            Difficulty::Hard => 0.001..=0.004,
        };
        assert!(
            range.contains(&t.success_rate),
            "{}: {:.4} outside {range:?}",
            t.name,
            t.success_rate
        );
    }
}
