// Ring helpers of the kernels that read the ring (replay_act_window, replay_gather.wgsl: they
// declare `rp` and `ring`).
// The first word of o_t (field T_OBS) or of the true o_{t+1} (field T_NEXT) of ring slot `slot`.
fn obs_at(slot: u32, field: u32) -> u32 {
    return slot * TW + field;
}

// The slot i steps earlier of the same env as `slot`, wrapping (Ring::sample_windows).
fn back(slot: u32, i: u32) -> u32 {
    let cap = rp.rows * rp.envs;
    return (slot + cap - (i % rp.rows) * rp.envs) % cap;
}
