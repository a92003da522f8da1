// The mlp model in train mode on the per-sample tape (see gru_train.wgsl): tape
// [x (D) | pre1 (F) | a1 (F) | pre2 (F) | a2 (F) | q (A)], pre-activations overwritten by
// deltas. No recurrent steps: the head does the whole forward, head_backward the whole backward.
fn train_steps(bl: u32, bg: u32, t0: u32, t1: u32) {}

fn train_head(bl: u32, bg: u32) {
    let xb = (bg * N + N - 1u) * D;
    for (var j = 0u; j < D; j++) { hd_set(bl, IN0 + j, win[xb + j]); }
    dense_fwd(bl, DW0, DB0, D, F, IN0, DL0);
    relu_drop(bl, DL0, IN1, F, bg, 0u);
    dense_fwd(bl, DW1, DB1, F, F, IN1, DL1);
    relu_drop(bl, DL1, IN2, F, bg, F);
    dense_fwd(bl, DW2, DB2, F, A, IN2, DL2);
}

fn head_backward(bl: u32, bg: u32) {
    dense_relu_back(bl, DW2, F, A, DL2, IN2, DL1);
    dense_relu_back(bl, DW1, F, F, DL1, IN1, DL0);
}

fn backward_steps(bl: u32, bg: u32, t0: u32, t1: u32) {}
