//! Helpers shared by the integration tests: the tolerance helper of the nn tests, the adapter of
//! the GPU tests, the shipped map and the CLI runner.
#![allow(dead_code)]

/// Assert `got` matches `want` element-wise: |got - want| <= rtol * max(|want|, floor) with
/// floor = 0.1 * max|want|: entries near zero are judged against a tenth of the tensor's scale
/// (a Q-value or gradient entry that is a sum cancelling to ~0 carries rounding noise of the
/// size of its terms, not of itself).
/// On failure, panics naming the worst index and both values.
pub fn assert_close<A: Into<f64> + Copy, B: Into<f64> + Copy>(what: &str, got: &[A], want: &[B], rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    let scale = want.iter().map(|w| (*w).into().abs()).fold(0.0f64, f64::max);
    let floor = (0.1 * scale).max(1e-30);
    let mut worst = (0usize, 0.0f64);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let (g, w): (f64, f64) = ((*g).into(), (*w).into());
        let err = (g - w).abs() / w.abs().max(floor);
        if err.is_nan() || err > worst.1 {
            worst = (i, if err.is_nan() { f64::INFINITY } else { err });
        }
    }
    let (i, err) = worst;
    assert!(
        err <= rtol,
        "{what}: worst index {i}: got {} want {} (relative error {err:.3e} > {rtol:.1e}; {} values, max |want| {scale:.3e})",
        got[i].into(),
        want[i].into(),
        got.len()
    );
}

/// Run the `gridnav` binary in the crate root with `args` (GRIDNAV_DEVICE of the caller's
/// environment removed): (exit code, stdout, stderr).
pub fn gridnav(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gridnav"))
        .args(args)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .env_remove("GRIDNAV_DEVICE")
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

/// Run the `gridnav` binary in the folder `dir` (for commands that write relative paths, such
/// as the default run folder `runs/...`): (exit code, stdout, stderr).
pub fn gridnav_in(dir: &std::path::Path, args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_gridnav"))
        .args(args)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .env_remove("GRIDNAV_DEVICE")
        .current_dir(dir)
        .output()
        .unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

/// A path for one test's files that does not exist yet: `target/tmp/gridnav-<name>` (cargo's
/// scratch folder for integration tests, so test runs leave nothing in the system's temp folder
/// and a rerun replaces the last run's files; what a failed test wrote stays there to look at).
pub fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("gridnav-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A fresh, empty folder for one test ([`scratch`], created).
pub fn fresh_dir(name: &str) -> std::path::PathBuf {
    let d = scratch(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The adapter the GPU tests run on: the software one, or the hardware GPU when
/// `GRIDNAV_TEST_ADAPTER=gpu` (scripts/gpu-check.sh on a machine with one).
pub fn test_adapter() -> gridnav::gpu::DeviceKind {
    match std::env::var("GRIDNAV_TEST_ADAPTER").as_deref() {
        Ok("gpu") => gridnav::gpu::DeviceKind::Gpu,
        _ => gridnav::gpu::DeviceKind::Software,
    }
}

/// A context on [`test_adapter`].
pub fn software() -> gridnav::gpu::GpuContext {
    gridnav::gpu::open(test_adapter()).expect("software adapter (run scripts/setup.sh)")
}

/// The shipped maps/paper-20x20-20.map.
pub fn shipped_map() -> gridnav::map::Grid {
    gridnav::map::read_map(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("maps/paper-20x20-20.map")).unwrap()
}

/// The bit patterns of `v` (compares floats bit for bit, NaN included).
pub fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The learning batches are equal bit for bit (NaN-safe: compares the bit patterns).
pub fn assert_same_batch(what: &str, got: &gridnav::nn::Batch, want: &gridnav::nn::Batch) {
    assert_eq!(bits(&got.s), bits(&want.s), "{what}: s");
    assert_eq!(bits(&got.s2), bits(&want.s2), "{what}: s'");
    assert_eq!(got.a, want.a, "{what}: actions");
    assert_eq!(bits(&got.r), bits(&want.r), "{what}: r");
    assert_eq!(bits(&got.gamma), bits(&want.gamma), "{what}: gamma");
    assert_eq!(bits(&got.done), bits(&want.done), "{what}: done");
}

/// A replay ring of `rows` steps per env filled from per-env histories (`hist[e][k]` = step k of
/// env e, every env the same length): step k of env e at slot (k mod rows) * envs + e, so the
/// ring holds the last `rows` steps (`tr` takes a history entry's transition).
pub fn ring_of<S>(hist: &[Vec<S>], rows: usize, tr: impl Fn(&S) -> gridnav::env::Transition) -> Vec<gridnav::env::Transition> {
    let envs = hist.len();
    let mut ring = vec![gridnav::env::Transition::default(); rows * envs];
    for (e, steps) in hist.iter().enumerate() {
        for (k, s) in steps.iter().enumerate() {
            ring[(k % rows) * envs + e] = tr(s);
        }
    }
    ring
}

/// The window [window, D] of the observation rows `obs` (D floats each, e.g. the 11 of an
/// observation; oldest first, at most `window` of them kept, the newest last), zero-padded in front.
pub fn window_of<const D: usize>(obs: &[[f32; D]], window: usize) -> Vec<f32> {
    let kept = &obs[obs.len().saturating_sub(window)..];
    let mut w = vec![0.0; (window - kept.len()) * D];
    for o in kept {
        w.extend_from_slice(o);
    }
    w
}

/// A backend that passes every call to `inner` and records the iteration of each bank swap with
/// the bank, and the slots and importance weights of each update.
pub struct Recorder {
    pub inner: Box<dyn gridnav::agent::Backend>,
    pub steps: u64,
    pub swaps: Vec<(u64, gridnav::env::MapBank)>,
    pub learns: Vec<(Vec<u32>, Vec<f32>)>,
}

impl Recorder {
    pub fn new(inner: Box<dyn gridnav::agent::Backend>) -> Self {
        Recorder { inner, steps: 0, swaps: Vec::new(), learns: Vec::new() }
    }
}

impl gridnav::agent::Backend for Recorder {
    fn act(&mut self, epsilon: f32) -> Result<(), gridnav::agent::AgentError> {
        self.inner.act(epsilon)
    }
    fn step(&mut self) -> Result<(), gridnav::agent::AgentError> {
        self.steps += 1;
        self.inner.step()
    }
    fn learn(&mut self, slots: &[u32], relabel: &[u32], weight: &[f32]) -> Result<(), gridnav::agent::AgentError> {
        self.learns.push((slots.to_vec(), weight.to_vec()));
        self.inner.learn(slots, relabel, weight)
    }
    fn previous_losses(&mut self) -> Result<Option<Vec<f32>>, gridnav::agent::AgentError> {
        self.inner.previous_losses()
    }
    fn set_lr(&mut self, lr: f32) {
        self.inner.set_lr(lr)
    }
    fn sync_target(&mut self, tau: Option<f32>) -> Result<(), gridnav::agent::AgentError> {
        self.inner.sync_target(tau)
    }
    fn read_log(&mut self) -> Result<gridnav::agent::LogCounters, gridnav::agent::AgentError> {
        self.inner.read_log()
    }
    fn learner_state(&mut self) -> Result<gridnav::agent::LearnerState, gridnav::agent::AgentError> {
        self.inner.learner_state()
    }
    fn load_learner_state(&mut self, s: &gridnav::agent::LearnerState) -> Result<(), gridnav::agent::AgentError> {
        self.inner.load_learner_state(s)
    }
    fn device(&self) -> (String, String) {
        self.inner.device()
    }
    fn replace_bank(&mut self, bank: gridnav::env::MapBank) -> Result<(), gridnav::agent::AgentError> {
        self.swaps.push((self.steps, bank.clone()));
        self.inner.replace_bank(bank)
    }
    fn set_exact_targets(&mut self, targets: gridnav::agent::ExactTargets) -> Result<(), gridnav::agent::AgentError> {
        self.inner.set_exact_targets(targets)
    }
}
