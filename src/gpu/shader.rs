//! The WGSL source of every kernel, composed in one way ([`compose`]): the constants the host
//! generates (the workgroup size [`WORKGROUP_SIZE`] as `WG` first, then the kernel family's
//! own), `shaders/common.wgsl`, then the family's files of `shaders/` in the order given, then
//! any [`Generated`] WGSL (the declarations of a buffer split over several bindings, written by
//! the host because their number depends on the adapter's limits; [`compose_with`]).
//!
//! A file is one [`Module`]; a kernel family's shared part is a file of its own (env.wgsl,
//! replay.wgsl, nn_common.wgsl) and each kernel's bindings and entry point another. Every struct
//! and helper is declared once: the network kernels' `Pass` and `Update` in nn_common.wgsl,
//! every kernel's `linear_id` in common.wgsl. Each WGSL struct that mirrors a `#[repr(C)]` host
//! struct is checked against it by size in the tests below. The eval forward files (gru.wgsl,
//! mlp.wgsl) and the weight fetches (nn_fetch_plain.wgsl, nn_fetch_shuffle.wgsl) are templates,
//! instantiated once per weight buffer with [`Module::instance`].

/// Invocations per workgroup of every kernel unless its family picks another size from the
/// adapter's limits ([`compose_with`]): `const WG` in the WGSL, `@workgroup_size(WG)`, and the
/// dispatch grid of [`super::kernel::dispatch_grid`]. 64 fits every adapter (WebGPU guarantees
/// 256 invocations per workgroup).
pub const WORKGROUP_SIZE: u32 = 64;

/// The placeholder of a template file, replaced by the weight accessor of the instance.
const PLACEHOLDER: &str = "WGT";

/// One file of `shaders/`, embedded in the binary, possibly a template instance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Module {
    /// The file name without `.wgsl`.
    pub name: &'static str,
    pub text: &'static str,
    /// For a template: the accessor that replaces every `WGT`.
    accessor: Option<&'static str>,
}

impl Module {
    /// This template with every `WGT` replaced by `accessor` (`WM`: the main net's weights, `WT`:
    /// the target net's), so `fn qnet_WGT` becomes `fn qnet_WM` reading `WM(i)`.
    pub const fn instance(self, accessor: &'static str) -> Module {
        Module { accessor: Some(accessor), ..self }
    }

    fn source(&self) -> String {
        match self.accessor {
            Some(a) => self.text.replace(PLACEHOLDER, a),
            None => {
                assert!(!self.text.contains(PLACEHOLDER), "{}.wgsl is a template: compose an instance of it", self.name);
                self.text.to_string()
            }
        }
    }
}

macro_rules! wgsl {
    ($name:literal) => {
        Module { name: $name, text: include_str!(concat!("../../shaders/", $name, ".wgsl")), accessor: None }
    };
}

/// The prelude of every kernel (composed first, not listed by callers).
const COMMON: Module = wgsl!("common");
pub const HASH: Module = wgsl!("hash");
pub const SMOKE: Module = wgsl!("smoke");

pub const ENV: Module = wgsl!("env");
pub const ENV_MOVERS: Module = wgsl!("env_movers");
pub const ROUTE: Module = wgsl!("route");
pub const ENV_ACT: Module = wgsl!("env_act");
pub const ENV_STEP: Module = wgsl!("env_step");
pub const ENV_STATS_PARTIAL: Module = wgsl!("env_stats_partial");
pub const ENV_STATS_TOTAL: Module = wgsl!("env_stats_total");

pub const REPLAY: Module = wgsl!("replay");
pub const REPLAY_RING: Module = wgsl!("replay_ring");
pub const REPLAY_ACT_WINDOW: Module = wgsl!("replay_act_window");
pub const REPLAY_GATHER: Module = wgsl!("replay_gather");
pub const REPLAY_LOSS_ADD: Module = wgsl!("replay_loss_add");
pub const REPLAY_POLYAK: Module = wgsl!("replay_polyak");

pub const NN_COMMON: Module = wgsl!("nn_common");
pub const NN_FETCH_PLAIN: Module = wgsl!("nn_fetch_plain");
pub const NN_FETCH_SHUFFLE: Module = wgsl!("nn_fetch_shuffle");
pub const NN_WM_UNIFORM: Module = wgsl!("nn_wm_uniform");
pub const NN_WM_STORAGE: Module = wgsl!("nn_wm_storage");
pub const NN_WT_UNIFORM: Module = wgsl!("nn_wt_uniform");
pub const NN_WT_STORAGE: Module = wgsl!("nn_wt_storage");
pub const GRU: Module = wgsl!("gru");
pub const MLP: Module = wgsl!("mlp");
pub const GRU_TRAIN: Module = wgsl!("gru_train");
pub const MLP_TRAIN: Module = wgsl!("mlp_train");
pub const DENSE: Module = wgsl!("dense");
pub const NN_STATE: Module = wgsl!("nn_state");
pub const NN_FORWARD: Module = wgsl!("nn_forward");
pub const TD_TARGET: Module = wgsl!("td_target");
pub const TRAIN: Module = wgsl!("train");
pub const GRAD_PARTIAL: Module = wgsl!("grad_partial");
pub const NN_TAPE_STORAGE: Module = wgsl!("nn_tape_storage");
pub const NN_TAPE_TEXTURE: Module = wgsl!("nn_tape_texture");
pub const NN_GATES_STORAGE: Module = wgsl!("nn_gates_storage");
pub const NN_GATES_TEXTURE: Module = wgsl!("nn_gates_texture");
pub const GRAD_SUM: Module = wgsl!("grad_sum");
pub const OPTIM: Module = wgsl!("optim");

/// Every file of `shaders/`.
pub const ALL: &[Module] = &[
    COMMON,
    HASH,
    SMOKE,
    ENV,
    ENV_MOVERS,
    ROUTE,
    ENV_ACT,
    ENV_STEP,
    ENV_STATS_PARTIAL,
    ENV_STATS_TOTAL,
    REPLAY,
    REPLAY_RING,
    REPLAY_ACT_WINDOW,
    REPLAY_GATHER,
    REPLAY_LOSS_ADD,
    REPLAY_POLYAK,
    NN_COMMON,
    NN_FETCH_PLAIN,
    NN_FETCH_SHUFFLE,
    NN_WM_UNIFORM,
    NN_WM_STORAGE,
    NN_WT_UNIFORM,
    NN_WT_STORAGE,
    GRU,
    MLP,
    GRU_TRAIN,
    MLP_TRAIN,
    DENSE,
    NN_STATE,
    NN_FORWARD,
    TD_TARGET,
    TRAIN,
    GRAD_PARTIAL,
    NN_TAPE_STORAGE,
    NN_TAPE_TEXTURE,
    NN_GATES_STORAGE,
    NN_GATES_TEXTURE,
    GRAD_SUM,
    OPTIM,
];

/// The value of a generated WGSL constant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    U32(u32),
    F32(f32),
}

/// A constant the host generates for a kernel: `const <name>: u32 = <value>u;` or
/// `const <name>: f32 = <value>;`.
#[derive(Clone, Debug, PartialEq)]
pub struct Const {
    pub name: String,
    pub value: Value,
}

impl Const {
    /// A `u32` constant. Panics above u32::MAX (sizes that large fail the buffer-limit checks first).
    pub fn u32(name: impl Into<String>, value: usize) -> Const {
        let name = name.into();
        let value = u32::try_from(value).unwrap_or_else(|_| panic!("WGSL constant {name} = {value} does not fit a u32"));
        Const { name, value: Value::U32(value) }
    }

    pub fn f32(name: impl Into<String>, value: f32) -> Const {
        Const { name: name.into(), value: Value::F32(value) }
    }

    fn declaration(&self) -> String {
        match self.value {
            Value::U32(v) => format!("const {}: u32 = {v}u;\n", self.name),
            // Debug prints the shortest decimal that reads back as the same f32
            Value::F32(v) => format!("const {}: f32 = {v:?};\n", self.name),
        }
    }
}

/// WGSL written by the host for one kernel, composed after the files (WGSL declarations may be
/// used before they appear). `name` says what it is in the composed source.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Generated {
    pub name: &'static str,
    pub text: String,
}

/// The WGSL source of kernel `label`: `const WG` and `consts`, common.wgsl, then `modules` in
/// order, each under a comment line naming its file.
pub fn compose(label: &str, modules: &[Module], consts: &[Const]) -> String {
    compose_with(label, WORKGROUP_SIZE, modules, consts, &[])
}

/// [`compose`] with workgroup size `wg` (`const WG`) and `generated` WGSL after the files.
pub fn compose_with(label: &str, wg: u32, modules: &[Module], consts: &[Const], generated: &[Generated]) -> String {
    let mut s = format!("// kernel {label}, composed by gpu::shader::compose\n");
    s.push_str(&Const::u32("WG", wg as usize).declaration());
    for c in consts {
        s.push_str(&c.declaration());
    }
    for m in std::iter::once(&COMMON).chain(modules) {
        match m.accessor {
            Some(a) => s.push_str(&format!("\n// ---- {}.wgsl for {a} ----\n", m.name)),
            None => s.push_str(&format!("\n// ---- {}.wgsl ----\n", m.name)),
        }
        s.push_str(&m.source());
    }
    for g in generated {
        s.push_str(&format!("\n// ---- generated: {} ----\n", g.name));
        s.push_str(&g.text);
    }
    s
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use wgpu::naga;

    /// Parse and validate `src` as naga does when wgpu builds a pipeline; panics with naga's
    /// message, which quotes the offending line.
    pub(crate) fn validate(label: &str, src: &str) -> naga::Module {
        validate_with(label, src, naga::valid::Capabilities::default())
    }

    /// [`validate`] with the optional `capabilities` (subgroup operations) allowed.
    pub(crate) fn validate_with(label: &str, src: &str, capabilities: naga::valid::Capabilities) -> naga::Module {
        let module = naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(src)));
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), capabilities);
        if let Err(e) = v.validate(&module) {
            panic!("{label}: {}", e.emit_to_string(src));
        }
        module
    }

    /// The size in bytes of WGSL struct `name` in `module` (naga's layout, as the GPU sees it).
    pub(crate) fn struct_size(module: &naga::Module, name: &str) -> usize {
        module
            .types
            .iter()
            .find_map(|(_, t)| match &t.inner {
                naga::TypeInner::Struct { span, .. } if t.name.as_deref() == Some(name) => Some(*span as usize),
                _ => None,
            })
            .unwrap_or_else(|| panic!("no struct {name} in the module"))
    }

    #[test]
    fn every_shader_file_is_a_module() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
        let mut files: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|n| n.ends_with(".wgsl"))
            .collect();
        files.sort();
        let mut names: Vec<String> = ALL.iter().map(|m| format!("{}.wgsl", m.name)).collect();
        names.sort();
        assert_eq!(names, files);
    }

    #[test]
    fn every_file_uses_the_generated_workgroup_size() {
        for m in ALL {
            for (i, line) in m.text.lines().enumerate() {
                if line.contains("@workgroup_size") {
                    assert!(line.contains("@workgroup_size(WG)"), "{}.wgsl:{}: {line}", m.name, i + 1);
                }
            }
        }
    }

    #[test]
    fn compose_emits_the_constants_then_the_files_in_order() {
        let s = compose("t", &[HASH, GRU.instance("WT")], &[Const::u32("D", 11), Const::f32("P_DROP", 0.1)]);
        let wg = s.find("const WG: u32 = 64u;").unwrap();
        let d = s.find("const D: u32 = 11u;").unwrap();
        let p = s.find("const P_DROP: f32 = 0.1;").unwrap();
        let common = s.find("fn linear_id(").unwrap();
        let hash = s.find("fn hash4(").unwrap();
        let gru = s.find("fn eval_head_WT(").unwrap();
        assert!(wg < d && d < p && p < common && common < hash && hash < gru, "{s}");
        assert!(!s.contains("WGT") && s.contains("WT(ri + j)") && s.contains("NET_WT"));
    }

    #[test]
    #[should_panic(expected = "gru.wgsl is a template")]
    fn a_template_needs_an_accessor() {
        compose("t", &[GRU], &[]);
    }

    #[test]
    fn the_smoke_kernel_parses() {
        validate("smoke", &compose("smoke", &[SMOKE], &[]));
    }

    /// Each #[repr(C)] host struct uploaded to a kernel has the size of the WGSL struct it
    /// mirrors, in the composed source of a kernel that declares it.
    #[test]
    fn host_structs_match_their_wgsl_structs() {
        use crate::env::{ActParams, Cell, EnvState, EnvStats, MapInfo, PairRec, StepParams, Transition};
        use crate::gpu::nn::{GradDesc, PassParams, UpdateParams};
        use crate::gpu::replay::ReplayParams;
        use std::mem::size_of;
        let ring = crate::gpu::split::SplitLayout::new(8, 8);
        let env = validate("env", &crate::gpu::env::kernel_source("env.step_one", ENV_STEP, Some(&ring)));
        for (name, host) in [
            ("StepParams", size_of::<StepParams>()),
            ("ActParams", size_of::<ActParams>()),
            ("MapInfo", size_of::<MapInfo>()),
            ("Cell", size_of::<Cell>()),
            ("PairRec", size_of::<PairRec>()),
            ("EnvState", size_of::<EnvState>()),
            ("EnvStats", size_of::<EnvStats>()),
            ("Transition", size_of::<Transition>()),
        ] {
            assert_eq!(struct_size(&env, name), host, "{name}");
        }
        let replay = validate("replay", &crate::gpu::replay::kernel_source("replay.polyak", &[REPLAY_POLYAK], None, 0, 0, false));
        assert_eq!(struct_size(&replay, "Replay"), size_of::<ReplayParams>(), "Replay");
        let src = crate::gpu::nn::KernelSources::new(
            &crate::nn::NetSpec::paper(),
            crate::gpu::nn::WeightAccess::Uniform,
            64,
            crate::gpu::nn::WeightFetch::Plain,
            crate::gpu::nn::TapeRead::Storage,
        );
        let partial = validate("grad_partial", &src.grad_partial);
        assert_eq!(struct_size(&partial, "Pass"), size_of::<PassParams>(), "Pass");
        assert_eq!(struct_size(&partial, "Desc"), size_of::<GradDesc>(), "Desc");
        assert_eq!(struct_size(&partial, "Update"), size_of::<UpdateParams>(), "Update");
    }
}
