// Replay-ring windows on the device (the WGSL twin of src/agent/replay.rs, same functions and
// shapes), the loss accumulator of the log interval and the Polyak target update: the struct of
// the replay kernels (replay_act_window, replay_gather, replay_loss_add, replay_polyak.wgsl;
// the first two also get replay_ring.wgsl). The host generates the layout constants
// (src/gpu/replay.rs, `consts`):
//   D (floats per window row: OBS + PATCH_FLOATS + VISIT_FLOATS + ROUTE_FLOATS), OBS
//   (observation floats, 11), PATCH_FLOATS (k^2 of a k x k occupancy patch, 0 = off; PATCH_SIDE
//   = k), VISIT_FLOATS (v^2 of a v x v window of visit marks, 0 = off; their words follow the
//   PATCH_WORDS patch words), ROUTE_FLOATS (8 with the route, else 0; its word is occupancy word
//   ROUTE_WORD), TW (words per
//   Transition), T_OBS, T_NEXT, T_OCC,
//   T_NEXT_OCC, T_ACTION, T_REWARD, T_GAMMA, T_TERMINAL, T_TRUNCATED, T_STEP, T_POS, T_NEXT_POS
//   (word offsets in a Transition), SW (words per EnvState), S_STEP, S_ITER, GOAL_OBS (the goal
//   features' offset in an observation) and NO_RELABEL (the relabel word of a sample that keeps
//   its goal).
// The ring and the env state are read as raw u32 words (floats through bitcast), so the layout
// follows the Rust structs without a second struct definition to keep in step.
//
// Ring geometry (src/env/mod.rs): step k of env e lives at slot (k mod rows) * envs + e.

struct Replay {
    envs: u32,
    rows: u32,
    window: u32,
    // samples of the gather (B), or parameters of the Polyak update (P)
    count: u32,
    reward_scale: f32,
    tau: f32,
    // most transitions of one n-step target (the gather)
    n_step: u32,
    // 1.0 at run time (replay_gather.wgsl: keeps a multiply-add from fusing)
    one: f32,
}

// Float c of a field of bits (src/agent/replay.rs `patch_floats`) from `word`, the field's word
// c / 32 that holds bit c: 0.0 or 1.0.
fn bit_float(word: u32, c: u32) -> f32 {
    return f32((word >> (c % 32u)) & 1u);
}

// Route float a of a route word (src/env/route.rs `route_floats`): nibble a / 15.
fn route_float(word: u32, a: u32) -> f32 {
    return f32((word >> (4u * a)) & 15u) * (1.0 / 15.0);
}
