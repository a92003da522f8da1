//! Checkpoints at the library level: a random net and learner state round-trip bit for bit
//! through the run folder's files (laid out as PyTorch's safetensors loader reads them), a file
//! holding NaN or Inf is refused naming the tensor and the index, a non-finite net is never
//! written, truncated files and a run without a checkpoint give one clear bad-input line, and a
//! diverged run names only a checkpoint that loads back.

mod common;

use gridnav::agent::checkpoint::{self, CheckpointError};
use gridnav::agent::train::ResumePoint;
use gridnav::agent::{self, make_backend, AgentError, LearnerState, RunDir, TrainConfig, TrainTask};
use gridnav::map::pairs::PairTable;
use rand::{RngExt, SeedableRng};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    common::fresh_dir(&format!("ckpt-{name}"))
}

/// `n` random finite floats drawn from all bit patterns (subnormals, -0, the extremes).
fn random_finite(rng: &mut rand::rngs::StdRng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| loop {
            let v = f32::from_bits(rng.random::<u32>());
            if v.is_finite() {
                break v;
            }
        })
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn meta(iteration: u64) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("iteration".to_string(), iteration.to_string()),
        ("updates".to_string(), "7".to_string()),
        ("episodes".to_string(), "3".to_string()),
        ("wall_s".to_string(), "1.5".to_string()),
    ])
}

/// The file's JSON header and the offset its data starts at, parsed by hand.
fn header(bytes: &[u8]) -> (serde_json::Value, usize) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (serde_json::from_slice(&bytes[8..8 + n]).unwrap(), 8 + n)
}

/// Overwrite element `index` of tensor `key` in the safetensors file at `path` with `value`.
fn poke(path: &Path, key: &str, index: usize, value: f32) {
    let mut bytes = std::fs::read(path).unwrap();
    let (h, start) = header(&bytes);
    let at = start + h[key]["data_offsets"][0].as_u64().unwrap() as usize + 4 * index;
    bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(path, bytes).unwrap();
}

fn checkpoint_error(e: AgentError) -> CheckpointError {
    match e {
        AgentError::Checkpoint(c) => c,
        other => panic!("expected a checkpoint error, got {other:?}"),
    }
}

fn random_state(spec: &gridnav::nn::NetSpec, seed: u64) -> LearnerState {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let n = spec.num_params();
    LearnerState {
        main: random_finite(&mut rng, n),
        target: random_finite(&mut rng, n),
        adam_m: random_finite(&mut rng, n),
        adam_v: random_finite(&mut rng, n),
        opt_steps: 1234,
    }
}

#[test]
fn a_random_net_round_trips_bit_exact_in_the_pytorch_layout() {
    let spec = TrainConfig::default().net_spec();
    let run = RunDir::create(&tmp("roundtrip")).unwrap();
    let state = random_state(&spec, 11);
    run.write_net(&spec, &state.main, &meta(40)).unwrap();
    run.write_resume(&spec, &state, &meta(40)).unwrap();

    let (net, at) = run.read_net(&spec).unwrap().unwrap();
    assert_eq!(at, 40);
    assert_eq!(bits(&net), bits(&state.main));
    let back = run.read_resume(&spec).unwrap();
    assert_eq!((back.iteration, back.updates, back.episodes, back.wall_s), (40, 7, 3, 1.5));
    assert_eq!(back.learner.opt_steps, 1234);
    for (what, got, want) in [
        ("main", &back.learner.main, &state.main),
        ("target", &back.learner.target, &state.target),
        ("m", &back.learner.adam_m, &state.adam_m),
        ("v", &back.learner.adam_v, &state.adam_v),
    ] {
        assert_eq!(bits(got), bits(want), "{what}");
    }

    // checkpoint.safetensors read by hand: an 8-aligned JSON header with the state_dict keys
    // (F32, the net's shapes), the data of each tensor little-endian at its offsets, the
    // offsets covering the data exactly, the metadata with format = pt
    let bytes = std::fs::read(run.path("checkpoint.safetensors")).unwrap();
    let (h, start) = header(&bytes);
    assert_eq!(start % 8, 0);
    assert_eq!(h["__metadata__"]["format"], "pt");
    assert_eq!(h["__metadata__"]["iteration"], "40");
    let tensors = spec.tensors();
    assert_eq!(h.as_object().unwrap().len(), tensors.len() + 1);
    let mut covered = 0;
    for t in &tensors {
        let entry = &h[t.name.as_str()];
        assert_eq!(entry["dtype"], "F32", "{}", t.name);
        assert_eq!(entry["shape"], serde_json::json!(t.shape), "{}", t.name);
        let (a, b) = (entry["data_offsets"][0].as_u64().unwrap() as usize, entry["data_offsets"][1].as_u64().unwrap() as usize);
        assert_eq!(b - a, 4 * t.len(), "{}", t.name);
        let want: Vec<u8> = state.main[t.offset..t.offset + t.len()].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(bytes[start + a..start + b] == want[..], "{} data", t.name);
        covered += b - a;
    }
    assert_eq!(start + covered, bytes.len());
    assert_eq!(covered, 4 * spec.num_params());
}

#[test]
fn a_nan_or_inf_weight_is_refused_naming_the_file_tensor_and_index() {
    let spec = TrainConfig::default().net_spec();
    let run = RunDir::create(&tmp("nan")).unwrap();
    let state = random_state(&spec, 5);
    run.write_net(&spec, &state.main, &meta(20)).unwrap();
    run.write_resume(&spec, &state, &meta(20)).unwrap();

    let net = run.path("checkpoint.safetensors");
    poke(&net, "fc1.weight", 17, f32::NAN);
    let e = checkpoint_error(run.read_net(&spec).unwrap_err());
    assert!(matches!(&e, CheckpointError::NotFinite { key, index: 17, .. } if key == "fc1.weight"), "{e:?}");
    assert!(e.is_bad_input());
    assert_eq!(e.to_string(), format!("{}: tensor `fc1.weight` holds NaN at index 17: the net is not usable", net.display()));
    // the path eval takes: read + flat
    let (tensors, _) = checkpoint::read(&net).unwrap();
    let e = checkpoint::flat(&spec, &tensors, "", "f").unwrap_err();
    assert_eq!(e.to_string(), "f: tensor `fc1.weight` holds NaN at index 17: the net is not usable");

    // resume.safetensors: an Inf in the target net (or in an Adam moment) refuses the resume
    let resume = run.path("resume.safetensors");
    poke(&resume, "target.fc2.bias", 3, f32::NEG_INFINITY);
    let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
    assert!(e.is_bad_input());
    assert_eq!(e.to_string(), format!("{}: tensor `target.fc2.bias` holds -inf at index 3: the net is not usable", resume.display()));
    run.write_resume(&spec, &state, &meta(20)).unwrap();
    poke(&resume, "adam_v.gru.weight_hh_l0", 0, f32::INFINITY);
    let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
    assert!(matches!(&e, CheckpointError::NotFinite { key, index: 0, .. } if key == "adam_v.gru.weight_hh_l0"), "{e:?}");
}

#[test]
fn a_non_finite_net_is_never_written() {
    let spec = TrainConfig::default().net_spec();
    let run = RunDir::create(&tmp("nowrite")).unwrap();
    let good = random_state(&spec, 8);
    run.write_net(&spec, &good.main, &meta(20)).unwrap();
    run.write_resume(&spec, &good, &meta(20)).unwrap();
    let (net_before, resume_before) =
        (std::fs::read(run.path("checkpoint.safetensors")).unwrap(), std::fs::read(run.path("resume.safetensors")).unwrap());

    let fc2 = spec.tensors().into_iter().find(|t| t.name == "fc2.weight").unwrap();
    let mut bad = good.clone();
    bad.main[fc2.offset + 5] = f32::NAN;
    let e = checkpoint_error(run.write_net(&spec, &bad.main, &meta(40)).unwrap_err());
    assert!(matches!(&e, CheckpointError::NotWritten { key, index: 5, .. } if key == "fc2.weight"), "{e:?}");
    assert_eq!(
        e.to_string(),
        format!("{}: not written: tensor `fc2.weight` holds NaN at index 5", run.path("checkpoint.safetensors").display())
    );
    let mut bad = good.clone();
    bad.adam_m[fc2.offset] = f32::INFINITY;
    let e = checkpoint_error(run.write_resume(&spec, &bad, &meta(40)).unwrap_err());
    assert!(matches!(&e, CheckpointError::NotWritten { key, index: 0, .. } if key == "adam_m.fc2.weight"), "{e:?}");
    // both files are as they were, and no temp file is left behind
    assert!(std::fs::read(run.path("checkpoint.safetensors")).unwrap() == net_before);
    assert!(std::fs::read(run.path("resume.safetensors")).unwrap() == resume_before);
    let files: Vec<_> = std::fs::read_dir(&run.dir).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n != ".lock").collect();
    assert_eq!(files.len(), 2, "{files:?}");
}

#[test]
fn a_truncated_file_is_refused_with_one_clear_bad_input_line() {
    let spec = TrainConfig::default().net_spec();
    let run = RunDir::create(&tmp("trunc")).unwrap();
    let state = random_state(&spec, 9);
    run.write_resume(&spec, &state, &meta(20)).unwrap();
    let resume = run.path("resume.safetensors");
    let full = std::fs::read(&resume).unwrap();
    let (_, start) = header(&full);
    // cut in the data, in the header, and within the 8-byte length
    for len in [full.len() - 100, start / 2, 5] {
        std::fs::write(&resume, &full[..len]).unwrap();
        let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
        assert!(matches!(e, CheckpointError::Format { .. }), "{len} bytes: {e:?}");
        assert!(e.is_bad_input());
        let line = format!("{:#}", anyhow::Error::from(e));
        let prefix = format!("{}: not a valid safetensors file (truncated or corrupt): ", resume.display());
        assert!(line.starts_with(&prefix) && line.len() > prefix.len() && line.lines().count() == 1, "{len} bytes: {line}");
    }
    // a valid file that lacks a counter is a mismatch naming the key
    checkpoint::write(&resume, &checkpoint::named(&spec, &state.main, ""), &BTreeMap::new()).unwrap();
    let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
    assert!(e.is_bad_input());
    assert!(e.to_string().contains("tensor `target.gru.weight_ih_l0` is missing"), "{e}");
}

#[test]
fn read_resume_before_the_first_log_says_there_is_no_checkpoint_yet() {
    let dir = tmp("empty");
    let run = RunDir::create(&dir).unwrap();
    let spec = TrainConfig::default().net_spec();
    let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
    assert!(e.is_bad_input());
    let want =
        format!("{}: the run has no checkpoint yet (resume.safetensors is written at the first log): nothing to resume", dir.display());
    assert_eq!(format!("{:#}", anyhow::Error::from(e)), want);
    // with the run's config.toml beside it, the message names the first log's iteration
    let cfg = TrainConfig { log_every: 250, iterations: 1000, ..TrainConfig::default() };
    std::fs::write(dir.join("config.toml"), cfg.to_toml()).unwrap();
    let e = checkpoint_error(run.read_resume(&spec).err().unwrap());
    let want = format!(
        "{}: the run has no checkpoint yet (resume.safetensors is written at the first log, iteration 250): nothing to resume",
        dir.display()
    );
    assert_eq!(e.to_string(), want);
}

#[test]
fn an_io_error_prints_its_cause_once() {
    let missing = tmp("io").join("nothing.safetensors");
    let e = checkpoint::read(&missing).unwrap_err();
    assert!(!e.is_bad_input());
    let line = format!("{:#}", anyhow::Error::from(e));
    assert!(line.starts_with(&format!("{}: ", missing.display())), "{line}");
    assert_eq!(line.matches("os error 2").count(), 1, "{line}");
}

fn small_task() -> TrainTask {
    let grid = gridnav::map::read_map(&Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/paper-10x10-20.map")).unwrap();
    let table = PairTable::random(&grid, 32, 3, 1).unwrap();
    let (start, goal) = (table.pairs[0].start, table.pairs[0].goal);
    TrainTask { maps: vec![("paper-10x10-20".into(), grid, table)], eval_map: 0, eval_start: start, eval_goal: goal, movers: Vec::new() }
}

/// SGD with an absurd learning rate blows the parameters up once learning starts (after the
/// first log at iteration 20).
fn diverging_config() -> TrainConfig {
    TrainConfig {
        iterations: 400,
        log_every: 20,
        learning_starts: 30,
        envs: 8,
        batch: 16,
        optimizer: gridnav::nn::OptimKind::Sgd,
        lr: 1e30,
        clip: 0.0,
        ..TrainConfig::default()
    }
}

#[test]
fn a_diverged_run_names_a_checkpoint_that_loads_back() {
    let cfg = diverging_config();
    let task = small_task();
    let run = RunDir::create(&tmp("diverge")).unwrap();
    let mut b = make_backend(gridnav::gpu::Selected::Cpu, &cfg, &task).unwrap();
    let e = agent::train(&cfg, &task, b.as_mut(), Some(&run), None, &mut |_| {}).unwrap_err();
    let AgentError::Diverged { iteration, kept, .. } = &e else { panic!("{e:?}") };
    assert!(*iteration > 20, "{e}");
    let resume = run.path("resume.safetensors");
    assert!(kept.contains(&format!("the last good checkpoint (iteration 20) is kept in {}", resume.display())), "{e}");
    let back = run.read_resume(&cfg.net_spec()).unwrap();
    assert_eq!(back.iteration, 20);
    let (_, at) = run.read_net(&cfg.net_spec()).unwrap().unwrap();
    assert!(kept.contains(&format!("the result net (iteration {at}) in {}", run.path("checkpoint.safetensors").display())), "{e}");
}

#[test]
fn a_resume_point_holding_nan_is_refused_before_training() {
    let cfg = diverging_config();
    let task = small_task();
    let run = RunDir::create(&tmp("resume-nan")).unwrap();
    let mut state = random_state(&cfg.net_spec(), 3);
    state.target[7] = f32::NAN;
    let point = ResumePoint { learner: state, iteration: 20, updates: 0, episodes: 0, wall_s: 0.0 };
    let mut b = make_backend(gridnav::gpu::Selected::Cpu, &cfg, &task).unwrap();
    let e = agent::train(&cfg, &task, b.as_mut(), Some(&run), Some(point), &mut |_| {}).unwrap_err();
    assert_eq!(e.to_string(), "the resume point is not usable: target-net parameter 7 is NaN");
    assert!(!run.path("resume.safetensors").exists() && !run.path("metrics.csv").exists());
}
