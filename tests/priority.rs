//! Prioritised replay through the training loop (`agent::train` on the CPU backend): every
//! update gets B importance weights in (0, 1] with the batch's largest exactly 1, the weights
//! spread once the priorities have been set from the losses (so the per-sample losses do come
//! back one update late), a run is reproducible from its seed, and it draws other slots than
//! uniform replay. The GPU backend against the CPU one with the same draws is
//! tests/train_parity.rs (lockstep with prioritised replay); the sum tree itself is unit-tested
//! in src/agent/priority.rs.

mod common;
use common::{bits, shipped_map, Recorder};
use gridnav::agent::{self, TrainConfig, TrainTask};
use gridnav::gpu::Selected;
use gridnav::map::pairs::PairTable;

fn task() -> TrainTask {
    let grid = shipped_map();
    let table = PairTable::random(&grid, 64, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-20x20-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal, movers: Vec::new() }
}

fn config(priority_alpha: f32) -> TrainConfig {
    TrainConfig {
        envs: 32,
        batch: 64,
        iterations: 300,
        learning_starts: 20,
        replay_steps: 100,
        log_every: 150,
        stop_after_optimal: 0,
        seed: 11,
        priority_alpha,
        ..TrainConfig::default()
    }
}

fn run(cfg: &TrainConfig) -> (Recorder, agent::LearnerState) {
    let task = task();
    let mut b = Recorder::new(agent::make_backend(Selected::Cpu, cfg, &task).unwrap());
    agent::train(cfg, &task, &mut b, None, None, &mut |_| {}).unwrap();
    let state = gridnav::agent::Backend::learner_state(&mut b).unwrap();
    (b, state)
}

#[test]
fn prioritised_replay_weights_every_update_and_is_reproducible() {
    let cfg = config(0.6);
    let (rec, state) = run(&cfg);
    assert_eq!(rec.learns.len(), 281);
    let mut smallest = f32::INFINITY;
    for (i, (slots, weight)) in rec.learns.iter().enumerate() {
        assert_eq!((slots.len(), weight.len()), (64, 64), "update {i}");
        assert!(weight.iter().all(|w| *w > 0.0 && *w <= 1.0), "update {i}: {weight:?}");
        assert_eq!(weight.iter().cloned().fold(0.0f32, f32::max), 1.0, "update {i}: the largest weight is not 1");
        smallest = smallest.min(weight.iter().cloned().fold(f32::INFINITY, f32::min));
    }
    // before the losses come back every drawable slot has the same priority: weights of 1
    assert!(rec.learns[0].1.iter().all(|w| *w == 1.0));
    assert!(smallest < 0.5, "the weights never spread (smallest {smallest}): the priorities were not updated");
    let (again, state2) = run(&cfg);
    assert_eq!(again.learns, rec.learns, "the same seed drew other slots or weights");
    assert_eq!(bits(&state.main), bits(&state2.main));
    let (uniform, _) = run(&config(0.0));
    assert!(uniform.learns.iter().all(|(_, w)| w.is_empty()), "uniform replay passed weights");
    let same = rec.learns.iter().zip(&uniform.learns).filter(|(a, b)| a.0 == b.0).count();
    assert!(same < 5, "{same} of 281 updates drew the uniform run's slots");
}
